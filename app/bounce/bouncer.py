"""The bouncing controller: the blocks of ``app.bounce`` wired in one place, as in the
thesis's block diagrams (figure 3.4 for 1D, figure 4.3 sideways).

1D (figure 3.4)::

                      Δt[i] (contact start)             Δp[i] (contact end, padded)
   F = -Fz ──> [ImpactDetector] ──┬──────────────┐   ┌───────────────────┐
                                  v              │   │                   v
              v̂_i[i] ────> [BE backward] ── v_i[i] ──┴──> [FE forward] ──┬── v̂_i[i+1] ──┐
                ^          (fused by variance)              │             └── Δt̂[i+1] ─┐ │
                └──────────────── (next bounce) ────────────┘                          │ │
                                              v_i, v_o, v_p ──> [COR filter] ── e ──┐  │ │
   z_ref ──> [CRV reference] ── v_ref ───────────────────────────────────────> [C law] <┘ │
                                                                                 │ v_p    │
                                            platform state ──> [GT trajectory] <─┴────────┘
                                                                     │ checked, saturated
                                                                     v
                                                           SetpointHorizon (z_p plan)

Sideways (figure 4.3, modes ``2d`` and ``3d``): the same loop on vectors, each stage a
method of :class:`~app.bounce.sideways.Sideways`, all run at the contact end::

   Impact ──> [locate] ── x_b[i], n (moments, force-weighted tilt)
                 │
      v̂_i[i] ──> [BE backward] ── v_i[i] ──> [FE forward] ── v_o, x_o ──┬──> [COR along n] ── e ─┐
        ^        (z: flight time; x, y: distance flown)                  │                        │
        │                                    [learn compliance C] <──────┤                        │
        │                                                                v                        │
        └──────── v̂_i[i+1] ───────────────────────────── [aim] ── x̂_b[i+1], x_ref ──┐           │
                                                                                     v           v
                                                      z_ref, x_ref ──> [CRV] ── v_ref ──> [C law3d]
                                                                                            │ n, v_p
                                                                  [tilt θ* - C Ĥ] <─────────┘
                                                                          │ θ
                                 platform state ──> [GT: z through the window height, x, tilts]
                                                                          v
                                                            SetpointHorizon (z, x, rx, ry)

Timing: the backward estimate runs on :class:`~app.bounce.events.ImpactStart`; the
plan for the next bounce is decided on :class:`~app.bounce.events.Impact` (the end of
the contact, after the padding), and starts one tick after that sample from the
commanded platform state (position, velocity, acceleration of the plan being executed),
so the setpoint stream stays continuous while the platform is still decelerating. If no
contact begins by the end of the window plus ``lost_margin``, a :class:`Lost` event is
emitted and the platform returns to rest at neutral; a ball that then lands after all
(within ``max_flight``) is picked up again from its flight time.

Batch invariance: :meth:`Bouncer.step` consumes samples up to and including the one at
which it decides a plan (``consumed``); batches of one sample and of thousands give the
same events and plans.

The parameters are :class:`~app.bounce.params.BounceParams`, the events those of
``app.bounce.events``; both are importable from here too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from app.bounce.compliance import ComplianceState, TiltCompliance
from app.bounce.estimator import (
    BackwardEstimate,
    BackwardEstimator,
    BackwardInput,
    CORFilter,
    CORState,
    Flight,
    ForwardEstimate,
    ForwardEstimator,
    ForwardInput,
)
from app.bounce.events import Apex, BounceEstimate, BouncerEvent, Impact, ImpactStart, Lost
from app.bounce.impacts import DetectorState, ImpactDetector
from app.bounce.law import Law1D, LawInput
from app.bounce.law3d import LandingState
from app.bounce.params import BounceParams
from app.bounce.plans import AxisPlans
from app.bounce.reference import Reference, ReferenceInput
from app.bounce.sideways import Flight3, Sideways, contact_point
from app.bounce.tilt_bias import TiltBias, TiltBiasState
from app.bounce.trajectory import (
    TrajectoryGenerator,
    TrajectoryLimits,
    TrajectoryResult,
    WindowRequest,
)
from app.plant import FloatArray, PlatformLimits, PlatformStates, SetpointHorizon

__all__ = [
    "Apex",
    "BounceEstimate",
    "BounceParams",
    "Bouncer",
    "BouncerEvent",
    "BouncerOutput",
    "Impact",
    "ImpactStart",
    "Lost",
]


@dataclass(frozen=True, slots=True)
class BouncerOutput:
    """What one :meth:`Bouncer.step` gives: samples consumed, the new plan if one was
    decided, the events in order, and the plant time by which the next decision is
    expected (None: none is)."""

    consumed: int
    plan: SetpointHorizon | None
    events: tuple[BouncerEvent, ...]
    hint_until: float | None


Phase = Literal["idle", "armed", "bouncing", "lost"]


class Bouncer:
    """The controller of thesis figure 3.4 (mode ``1d``) and figure 4.3 (``2d``: x, z
    and the tilt about y; ``3d``: x, y, z and both tilts), see the module docstring.

    It owns every block and all of the controller's state; the blocks are pure. Sideways,
    the stages on vectors are :class:`~app.bounce.sideways.Sideways`'s: the impact
    location from the moments, the horizontal velocity from the distance flown fused
    with the prediction, the impulse in three axes, the COR along the platform normal,
    the wanted outgoing velocity from the apex and the landing target (``law3d``), and
    the impact law inverted for the platform normal and its speed along it; the tilt is
    held over the window while z passes the height that puts the contact point at the
    predicted landing at zero."""

    def __init__(self, params: BounceParams, limits: PlatformLimits, tick: float) -> None:
        if tick <= 0:
            raise ValueError(f"bouncer: tick {tick} s must be positive")
        p = params
        self.params = p
        self.tick = tick
        self.limits = limits
        v_t = math.inf if p.v_terminal is None else p.v_terminal
        self.v_t = v_t
        if p.onset_level > p.threshold:
            raise ValueError(f"onset_level {p.onset_level} N exceeds threshold {p.threshold} N")
        self.detector = ImpactDetector(
            p.threshold,
            p.pad,
            p.baseline_samples,
            tick,
            p.split_ratio,
            p.onset_level,
            p.force_sample,
            holdoff=round(p.holdoff / tick),
            holdoff_threshold=p.holdoff_threshold,
        )
        self.backward = BackwardEstimator(p.g, tick, p.sigma_t, v_t, p.drop_rel_sigma)
        self.forward = ForwardEstimator(p.m_b, p.g, p.impulse_rel_sigma, v_t, p.impulse_gain)
        self.cor = CORFilter(p.cor_q, p.cor_gate)
        self.reference = Reference(p.g, v_t)
        self.law = Law1D()
        zlim = limits.stroke[2]
        if limits.stroke_single is not None:
            zlim = max(zlim, limits.stroke_single)  # 1D: x and y stay at zero
        zlim *= p.stroke_margin
        self.traj_limits = TrajectoryLimits(
            -zlim,
            zlim,
            min(p.v_max, limits.velocity),
            min(p.a_max, limits.acceleration),
            p.j_max,
        )
        self.trajectory = TrajectoryGenerator(self.traj_limits)
        self.compliance = TiltCompliance(p.compliance_prior, p.compliance_q, p.compliance_noise)
        self.sideways: Sideways | None = None
        if p.mode != "1d":
            self.sideways = Sideways(
                p, limits, self.traj_limits, self.backward, self.forward, self.compliance, v_t
            )
        self._axes = AxisPlans(tick, self._generator)
        self._det = DetectorState.initial()
        self._z_ref = p.reference_height
        self._pending_ref: float | None = None
        self._pending_gain: float | None = None
        self._cor_state: CORState = CORFilter.initial(p.e_init)
        # a property of the platform, not of the ball: kept from run to run
        self._compliance: ComplianceState = self.compliance.initial()
        # so is the tilt the encoders cannot see (tilt_bias.py)
        self.tilt_bias = TiltBias(
            p.tilt_bias_gain,
            p.tilt_bias_limit,
            p.tilt_bias_gate,
            p.tilt_bias_reset,
            planar=p.mode == "2d",
        )
        self._tilt_bias = TiltBiasState.initial()
        self._reset_run()
        self._phase: Phase = "idle"

    # ------------------------------------------------------------------ operator
    def _reset_run(self) -> None:
        """Forget the ball (a new drop, or none): the COR and the compliance stay."""
        self._drop: float | None = None
        self._flight: Flight | None = None
        self._bwd: tuple[BackwardEstimate, ImpactStart] | None = None
        self._deadline: float | None = None
        self._t_hit: float | None = None
        self._flight3: Flight3 | None = None
        self._landing: LandingState | None = None
        self._aim: FloatArray | None = None
        self._index = 0
        self._t_contact = self.params.contact_time_init
        self._armed_at: float | None = None
        self._t_now: float | None = None

    @property
    def phase(self) -> Phase:
        """idle (not controlling), armed (a drop is coming), bouncing, or lost."""
        return self._phase

    @property
    def reference_height(self) -> float:
        """The apex reference in force from the next step on, m."""
        return self._z_ref if self._pending_ref is None else self._pending_ref

    def arm(self, drop_height: float) -> None:
        """The ball is about to be released from ``drop_height`` above the neutral
        platform (m). Raises ValueError (and changes nothing) outside (0.02, 5] m."""
        if not (isinstance(drop_height, int | float) and 0.02 < drop_height <= 5.0):
            raise ValueError(f"drop height {drop_height!r} m is outside (0.02, 5] m")
        self._reset_run()
        self._drop = float(drop_height)
        self._cor_state = CORFilter.initial(self.params.e_init)
        self._phase = "armed"

    def disarm(self) -> None:
        """Stop controlling; impacts are still detected and reported."""
        self._reset_run()
        self._phase = "idle"

    def set_reference(self, reference_height: float) -> None:
        """New apex reference (m), applied at the next step. Raises ValueError (and
        changes nothing) outside the range of ``BounceParams.reference_height``."""
        if not (isinstance(reference_height, int | float) and 0.05 < reference_height <= 3.0):
            raise ValueError(f"reference height {reference_height!r} m is outside (0.05, 3] m")
        self._pending_ref = float(reference_height)

    def set_x_amplitude(self, amplitude: float) -> None:
        """Sideways landings alternate at ±``amplitude`` (m) from now on, call between
        steps: the flight under way keeps its aim, the landing after it is aimed at the
        new amplitude on the side the alternation chose. Raises ValueError (and changes
        nothing) outside the range of ``BounceParams.x_amplitude``."""
        if not (isinstance(amplitude, int | float) and 0.0 < amplitude <= 0.2):
            raise ValueError(f"landing amplitude {amplitude!r} m is outside (0, 0.2] m")
        a = float(amplitude)
        self.params = self.params.model_copy(update={"x_amplitude": a})
        if self.sideways is None:
            return
        ref = self.sideways.landing
        ref.A = a
        st = self._landing
        if ref.mode == "alternate" and st is not None:
            side = 1.0 if float(st.target[0]) >= 0.0 else -1.0
            self._landing = LandingState(np.array([side * a, 0.0]), st.index)

    def set_impulse_gain(self, gain: float) -> None:
        """Measured impulse = gain x true (from a calibration); applied at the next step."""
        if not (isinstance(gain, int | float) and 0.05 < gain <= 20.0):
            raise ValueError(f"impulse gain {gain!r} is outside (0.05, 20]")
        self._pending_gain = float(gain)

    # ------------------------------------------------------------------ loop
    def step(self, states: PlatformStates) -> BouncerOutput:
        """The detector over the batch (up to the window's deadline first, so a lost
        ball is noticed on time), each event to its handler; returns at the first plan."""
        if self._pending_ref is not None:
            self._z_ref, self._pending_ref = self._pending_ref, None
        if self._pending_gain is not None:
            self.forward.gain, self._pending_gain = self._pending_gain, None
        n = len(states)
        events: list[BouncerEvent] = []
        if n == 0:
            return BouncerOutput(0, None, (), self._hint())
        if self._phase == "armed" and self._armed_at is None:
            self._armed_at = float(states.t[0])
        pos = 0
        t = states.t
        while pos < n:
            stop = n
            deadline = self._deadline if not self._det.in_contact else None
            if deadline is not None:
                stop = min(n, int(t.searchsorted(deadline)) + 1)
                stop = max(stop, pos + 1)
            out = self.detector.step(self._det, states, pos, stop)
            self._det = out.state
            last = pos + out.consumed - 1
            plan: SetpointHorizon | None = None
            for ev in out.events:
                events.append(ev)
                if isinstance(ev, ImpactStart):
                    events.extend(self._on_start(ev))
                else:
                    made, more = self._on_impact(ev, states, last)
                    events.extend(more)
                    plan = made if made is not None else plan
            pos += out.consumed
            self._t_now = float(t[pos - 1])
            if plan is not None:
                return BouncerOutput(pos, plan, tuple(events), self._hint())
            if (
                self._deadline is not None
                and not self._det.in_contact
                and float(t[pos - 1]) >= self._deadline
            ):
                events.append(Lost(float(t[pos - 1]), "no contact within the window"))
                lost_plan = self._axes.to_rest(states, pos - 1)
                self._deadline = None
                self._phase = "lost"
                return BouncerOutput(pos, lost_plan, tuple(events), self._hint())
        return BouncerOutput(n, None, tuple(events), self._hint())

    # ------------------------------------------------------------------ handlers
    def _on_start(self, ev: ImpactStart) -> list[BouncerEvent]:
        """BE at the contact start: ``v_i`` from the flight time (or the drop height),
        fused with the prediction; the flight's apex as an :class:`Apex`."""
        p = self.params
        z_i = float(ev.pose[2])
        out: list[BouncerEvent] = []
        fl0 = self._flight
        if self._phase == "lost" and fl0 is not None and ev.t_start - fl0.t_o <= p.max_flight:
            self._phase = "bouncing"  # the lost ball landed after all
        if self._phase == "armed":
            est = self.backward.step(BackwardInput(ev.t_start, z_i, None, self._drop))
        elif self._phase == "bouncing" and self._flight is not None:
            fl = self._flight
            dt = ev.t_start - fl.t_o
            if ev.merged or dt < p.min_flight:
                v = fl.v_o - p.g * dt  # no timed flight: the ball kept its velocity
                est = BackwardEstimate(
                    v, fl.var_v_o, v, fl.var_v_o, v, fl.var_v_o, dt, fl.z_o, False
                )
            else:
                est = self.backward.step(BackwardInput(ev.t_start, z_i, fl))
            out.append(Apex(ev.t_start, est.apex, self._z_ref))
        else:
            self._bwd = None
            return out
        self._bwd = (est, ev)
        self._deadline = None
        return out

    def _on_impact(
        self, ev: Impact, states: PlatformStates, last: int
    ) -> tuple[SetpointHorizon | None, list[BouncerEvent]]:
        """Figure 3.4 at the contact end: FE, COR, CRV, C and GT (sideways: figure 4.3,
        :meth:`_on_impact_3d`)."""
        if self._bwd is None or self._phase not in ("armed", "bouncing"):
            return None, []
        bwd, _start = self._bwd
        self._bwd = None
        if self.sideways is not None:
            return self._on_impact_3d(self.sideways, ev, states, last)
        fwd: ForwardEstimate = self.forward.step(
            ForwardInput(
                bwd.v_i,
                bwd.var,
                ev.t_start,
                ev.t_end,
                float(ev.pose_start[2]),
                ev.impulse,
                ev.impulse_moment,
                0.0,
            )
        )
        self._flight = fwd.flight
        self._contact_seen(ev)
        v_pc = float(ev.twist_start[2])
        e, e_meas = self._cor(ev, bwd.v_i, bwd.var, fwd.flight.v_o, v_pc)
        t0 = float(states.t[last])
        start = self._axes.commanded(states, last)
        index = self._next_bounce()
        if not fwd.reaches:
            return self._no_rise(index, bwd, ev, fwd, e, e_meas, v_pc, states, last)
        v_ref, v_p = self._law_1d(ev, fwd, e)
        t_hit, before, after = self._window(fwd)
        res = self.trajectory.step(WindowRequest(t0, start, t_hit, v_p, before, after))
        self._axes.plans = {2: res.plan}
        self._expect(t_hit, after)
        est = self._estimate(index, bwd, ev, fwd, e, e_meas, v_ref, v_pc, v_p, res)
        return self._axes.horizon(t0), [est]

    def _on_impact_3d(
        self, sw: Sideways, ev: Impact, states: PlatformStates, last: int
    ) -> tuple[SetpointHorizon | None, list[BouncerEvent]]:
        """Figure 4.3 at the contact end: the stages of :class:`Sideways` in order (the
        backward estimate again, now at the ball-centre height on the tilted plate)."""
        p = self.params
        armed = self._phase == "armed" or self._flight3 is None
        tb = self.tilt_bias
        landed = contact_point(ev.pose_start, ev.force_sum, ev.moment_sum, p.r_b)[0][:2]
        if armed or ev.merged:
            self._tilt_bias = tb.forget(self._tilt_bias)
        else:
            self._tilt_bias = tb.update(self._tilt_bias, ev.t_start, landed)
        bias = self._tilt_bias.vector
        at = sw.locate(ev, bias)
        bwd = sw.backward(ev, at, None if armed else self._flight3, self._drop)  # BE
        fwd = sw.forward(ev, at, bwd)  # FE
        if p.tilt_compliance == "learn" and not ev.merged:
            self._compliance = sw.learn(self._compliance, ev, at, fwd)
        self._flight3, self._flight = fwd.flight, fwd.z.flight
        self._contact_seen(ev)
        v_in, v_on, v_pn = sw.normal_speeds(ev, at, bwd, fwd)
        e, e_meas = self._cor(ev, v_in, bwd.z.var, v_on, v_pn)  # COR along the normal
        v_pc = float(ev.twist_start[2])
        t0 = float(states.t[last])
        index = self._next_bounce()
        if not fwd.z.reaches:
            return self._no_rise(index, bwd.z, ev, fwd.z, e, e_meas, v_pc, states, last)
        aim = sw.aim(fwd, self._landing)
        dv_n = float(fwd.flight.vel[2] - bwd.v_i[2])
        # 2D plans no y: the ball is expected to land where it was, in y
        pred = np.array([aim.landing[0], landed[1] if sw.planar else aim.landing[1]])
        self._tilt_bias = tb.predict(self._tilt_bias, ev.t_end, pred, dv_n)
        aimed = aim.landing.copy() if self._aim is None else self._aim
        self._landing, self._aim = aim.state, aim.target
        cmd, v_ref = sw.command(fwd, at, aim, e, self._z_ref, self._t_contact)  # CRV, C
        tilt = sw.tilt(self._compliance, cmd, aim, self._t_contact, self._tilt_bias.correction)
        t_hit, before, after = self._window(fwd.z)  # GT: z, then the axes beside it
        z_req = WindowRequest(
            t0,
            self._axes.commanded(states, last, 2),
            t_hit,
            float(cmd.v_p[2]),
            before,
            after,
            sw.window_height(aim, tilt),
        )
        res = self.trajectory.step(z_req)
        starts = {a: self._axes.commanded(states, last, a) for a in (0, *sw.tilt_axes)}
        self._axes.plans = {2: res.plan, **sw.plans(t0, starts, t_hit, (before, after), cmd, tilt)}
        self._expect(t_hit, after)
        v_r = float(v_ref[2])
        est = self._estimate(index, bwd.z, ev, fwd.z, e, e_meas, v_r, v_pc, 0.0, res)
        return self._axes.horizon(t0), [sw.report(est, at, ev, bwd, fwd, aim, aimed, cmd, tilt)]

    # ------------------------------------------------------------------ stages
    def _contact_seen(self, ev: Impact) -> None:
        """A contact of its own (not half of a merged pair) times the next contact."""
        if not ev.merged:
            self._t_contact = ev.duration

    def _cor(
        self, ev: Impact, v_i: float, var_v_i: float, v_o: float, v_p: float
    ) -> tuple[float, float]:
        """COR: ``e = (v_o - v_p) / (v_p - v_i)`` of this bounce (its variance from the
        impulse's and ``v_i``'s), filtered across bounces unless the contact merged:
        (filtered e, this bounce's e)."""
        p = self.params
        rel = p.impulse_rel_sigma * ev.impulse / (self.forward.gain * p.m_b)
        e_meas, var_e = CORFilter.measure(v_i, var_v_i, v_o, rel * rel, v_p)
        if not ev.merged:
            self._cor_state, _ok = self.cor.update(self._cor_state, e_meas, var_e)
        return self._cor_state.e, e_meas

    def _next_bounce(self) -> int:
        """The index of the bounce being decided; the ball is bouncing from here on."""
        index = self._index
        self._index += 1
        self._phase = "bouncing"
        return index

    def _no_rise(
        self,
        index: int,
        bwd: BackwardEstimate,
        ev: Impact,
        fwd: ForwardEstimate,
        e: float,
        e_meas: float,
        v_pc: float,
        states: PlatformStates,
        last: int,
    ) -> tuple[SetpointHorizon, list[BouncerEvent]]:
        """The ball leaves too slowly to reach neutral again: it is lost, the platform
        goes to rest."""
        self._deadline = None
        self._phase = "lost"
        est = self._estimate(index, bwd, ev, fwd, e, e_meas, math.nan, v_pc, math.nan, None)
        t0 = float(states.t[last])
        return self._axes.to_rest(states, last), [est, Lost(t0, "the ball no longer rises")]

    def _law_1d(self, ev: Impact, fwd: ForwardEstimate, e: float) -> tuple[float, float]:
        """CRV and C (thesis eqs. 3.13-3.15): ``v_ref = sqrt(2 g (z_ref - z_o))`` and
        ``v_p = (v_ref + e v̂_i) / (1 + e)``. The launch height ``z_o``: the platform moves
        on at ``v_p`` through the next contact, the ball leaves with the offset measured
        at this contact's end; ``v_ref`` depends on it weakly (three fixed-point passes).
        Returns ``(v_ref, v_p)``."""
        p = self.params
        offset = fwd.flight.z_o - float(ev.pose_end[2])
        z_launch, v_ref, v_p = offset, 0.0, 0.0
        for _ in range(3):
            v_ref = self.reference.step(ReferenceInput(self._z_ref, z_launch))
            v_p = self.law.step(LawInput(v_ref, fwd.v_i_pred, e, p.mass_ratio))
            z_launch = offset + v_p * self._t_contact
        return v_ref, v_p

    def _window(self, fwd: ForwardEstimate) -> tuple[float, float, float]:
        """The constant-velocity window of the next impact: ``t_hit = t_o + Δt̂``, from
        ``k σ`` before it to ``k σ`` plus a contact after it."""
        p = self.params
        t_hit = fwd.flight.t_o + fwd.tau
        before = p.k_sigma * p.sigma
        after = p.k_sigma * p.sigma + self._t_contact
        return t_hit, before, after

    def _expect(self, t_hit: float, after: float) -> None:
        """The next contact is due at ``t_hit``; none by the window's end plus
        ``lost_margin``: the ball is lost."""
        self._t_hit = t_hit
        self._deadline = t_hit + after + self.params.lost_margin

    def _estimate(
        self,
        index: int,
        bwd: BackwardEstimate,
        ev: Impact,
        fwd: ForwardEstimate,
        e: float,
        e_meas: float,
        v_ref: float,
        v_pc: float,
        v_p: float,
        r: TrajectoryResult | None,
    ) -> BounceEstimate:
        """The record of one bounce (``r`` None: no plan, the ball is at rest)."""
        return BounceEstimate(
            index=index,
            t_i=ev.t_start,
            t_o=ev.t_end,
            v_i=bwd.v_i,
            v_i_meas=bwd.v_i_meas,
            v_o=fwd.flight.v_o,
            v_i_pred=fwd.v_i_pred,
            dt_pred=fwd.tau,
            t_hit_pred=fwd.flight.t_o + fwd.tau,
            apex_pred=fwd.apex_pred,
            e=e,
            e_meas=e_meas,
            v_ref=v_ref,
            v_p_contact=v_pc,
            v_p_wanted=v_p,
            v_p_commanded=r.v_p_commanded if r is not None else 0.0,
            saturated=r.saturated if r is not None else False,
            feasible=r.feasible if r is not None else False,
            reason=r.reason if r is not None else "ball at rest",
            impulse=ev.impulse,
            dp=fwd.dp,
            z_o=fwd.flight.z_o,
            merged=ev.merged,
        )

    # ------------------------------------------------------------------ plans
    def _generator(self, axis: int) -> TrajectoryGenerator:
        """The plan generator of a pose column."""
        if axis == 2 or self.sideways is None:
            return self.trajectory
        return self.sideways.generator(axis)

    def _hint(self) -> float | None:
        """Plant time by which the next decision is expected (see BouncerOutput)."""
        p = self.params
        now = self._t_now
        tail = (p.pad + 2) * self.tick + p.hint_margin
        if self._det.in_contact and self._det.acc is not None:
            return self._det.acc.t_first + 2.0 * self._t_contact + tail
        if self._phase == "bouncing" and self._t_hit is not None:
            guess = self._t_hit + self._t_contact + tail
            if now is None or now < guess:
                return guess
            return self._deadline
        if self._phase == "armed" and self._drop is not None and self._armed_at is not None:
            guess = self._armed_at + math.sqrt(2.0 * self._drop / p.g) + self._t_contact + tail
            if now is None or now < guess:
                return guess
        return None
