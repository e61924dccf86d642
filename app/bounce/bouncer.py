"""The bouncing controller: the blocks of ``app.bounce`` wired in one place (thesis
figure 3.4).

::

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

Timing: the backward estimate runs on :class:`~app.bounce.impacts.ImpactStart`; the
plan for the next bounce is decided on :class:`~app.bounce.impacts.Impact` (the end of
the contact, after the padding), and starts one tick after that sample from the
commanded platform state (position, velocity, acceleration of the plan being executed),
so the setpoint stream stays continuous while the platform is still decelerating. If no
contact begins by the end of the window plus ``lost_margin``, a :class:`Lost` event is
emitted and the platform returns to rest at neutral; a ball that then lands after all
(within ``max_flight``) is picked up again from its flight time.

Batch invariance: :meth:`Bouncer.step` consumes samples up to and including the one at
which it decides a plan (``consumed``); batches of one sample and of thousands give the
same events and plans.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from app.bounce.ballistics import horizontal_flight
from app.bounce.compliance import ComplianceState, TiltCompliance, moment_impulse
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
from app.bounce.events import Apex, BounceEstimate, BouncerEvent, Lost
from app.bounce.impacts import DetectorState, Impact, ImpactDetector, ImpactStart
from app.bounce.law import Law1D, LawInput
from app.bounce.law3d import (
    LandingReference,
    LandingState,
    Law3D,
    Law3DInput,
    Reference3D,
    Reference3DInput,
)
from app.bounce.params import BounceParams
from app.bounce.reference import Reference, ReferenceInput
from app.bounce.trajectory import (
    AxisState,
    PlatformPlan,
    TrajectoryGenerator,
    TrajectoryLimits,
    TrajectoryResult,
    WindowRequest,
)
from app.geometry import axis_rotation
from app.plant import FloatArray, PlatformLimits, PlatformStates, SetpointHorizon


@dataclass(frozen=True, slots=True)
class Flight3:
    """A 2D/3D flight: launch time, ball-centre position and velocity, variances."""

    t_o: float
    pos: FloatArray  # (3,)
    vel: FloatArray  # (3,)
    var_z: float
    var_h: float


@dataclass(frozen=True, slots=True)
class BouncerOutput:
    consumed: int
    plan: SetpointHorizon | None
    events: tuple[BouncerEvent, ...]
    hint_until: float | None


Phase = Literal["idle", "armed", "bouncing", "lost"]


def _t3(v: FloatArray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def contact_point(
    pose: FloatArray,
    force_sum: tuple[float, float, float],
    moment_sum: tuple[float, float, float],
    r_b: float,
) -> tuple[FloatArray, FloatArray]:
    """Ball-centre position (station frame) and platform normal at a contact, from the
    moments (derived): the force on the platform is ``-f n`` at ``r = R (ξ, η, 0)``, so
    ``R^T M = f (-η, ξ, 0)``; the ball centre is ``p + r + r_b (n - z)`` (its height is
    zero when touching the neutral platform)."""
    rot = rotation_matrix(np.asarray(pose[3:6], float))
    f = float(np.linalg.norm(force_sum))
    mp = rot.T @ np.asarray(moment_sum, float)
    xi, eta = (mp[1] / f, -mp[0] / f) if f > 0 else (0.0, 0.0)
    n = rot[:, 2]
    centre = np.asarray(pose[:3], float) + rot @ np.array([xi, eta, 0.0]) + r_b * (n - [0, 0, 1])
    return centre, n


def rotation_matrix(rv: FloatArray) -> FloatArray:
    """Rotation matrix of one rotation vector (3,): Rodrigues about its axis,
    :func:`app.geometry.axis_rotation` (the identity below 1e-15 rad)."""
    ang = float(np.linalg.norm(rv))
    if ang < 1e-15:
        return np.eye(3)
    return axis_rotation(rv / ang, ang)


class Bouncer:
    """The controller of thesis figure 3.4 (mode ``1d``) and figure 4.3 (``2d``: x, z
    and the tilt about y; ``3d``: x, y, z and both tilts), see the module docstring.

    Sideways, the same blocks work on vectors: the impact location from the moments
    (:func:`contact_point`), the horizontal velocity from the distance flown fused with
    the prediction, the impulse in three axes, the COR along the platform normal, the
    wanted outgoing velocity from the apex and the landing target (``law3d``), and the
    impact law inverted for the platform normal and its speed along it; the tilt is held
    over the window while z passes the height that puts the contact point at the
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
        self.sideways = p.mode != "1d"
        if self.sideways:
            if limits.tilt <= 0.0:
                raise ValueError(f"mode {p.mode} needs a platform that tilts (tilt limit 0)")
            xlim = limits.stroke[0] * p.stroke_margin
            self.traj_x = TrajectoryGenerator(
                TrajectoryLimits(
                    -xlim, xlim, self.traj_limits.v_max, self.traj_limits.a_max, p.j_max
                )
            )
            tlim = min(p.tilt_max, limits.tilt)
            self.traj_tilt = TrajectoryGenerator(
                TrajectoryLimits(-tlim, tlim, p.tilt_rate_max, p.tilt_acc_max, p.tilt_jerk_max)
            )
            self.law3 = Law3D(tlim * 0.999, p.law)
            self.reference3 = Reference3D(p.g, v_t)
            self.landing_ref = LandingReference(
                p.landing,
                p.x_amplitude,
                (p.target_x, 0.0 if p.mode == "2d" else p.target_y),
                p.circle_radius,
                p.circle_points,
            )
        self._plans: dict[int, PlatformPlan] = {}
        self._det = DetectorState.initial()
        self._z_ref = p.reference_height
        self._pending_ref: float | None = None
        self._pending_gain: float | None = None
        self._cor_state: CORState = CORFilter.initial(p.e_init)
        # a property of the platform, not of the ball: kept from run to run
        self.compliance = TiltCompliance(p.compliance_prior, p.compliance_q, p.compliance_noise)
        self._compliance: ComplianceState = self.compliance.initial()
        self._reset_run()
        self._phase: Phase = "idle"

    # ------------------------------------------------------------------ operator
    def _reset_run(self) -> None:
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
        return self._phase

    @property
    def reference_height(self) -> float:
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
        if not self.sideways:
            return
        self.landing_ref.A = a
        st = self._landing
        if self.landing_ref.mode == "alternate" and st is not None:
            side = 1.0 if float(st.target[0]) >= 0.0 else -1.0
            self._landing = LandingState(np.array([side * a, 0.0]), st.index)

    def set_impulse_gain(self, gain: float) -> None:
        """Measured impulse = gain x true (from a calibration); applied at the next step."""
        if not (isinstance(gain, int | float) and 0.05 < gain <= 20.0):
            raise ValueError(f"impulse gain {gain!r} is outside (0.05, 20]")
        self._pending_gain = float(gain)

    # ------------------------------------------------------------------ loop
    def step(self, states: PlatformStates) -> BouncerOutput:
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
                lost_plan = self._rest_plan(states, pos - 1)
                self._deadline = None
                self._phase = "lost"
                return BouncerOutput(pos, lost_plan, tuple(events), self._hint())
        return BouncerOutput(n, None, tuple(events), self._hint())

    # ------------------------------------------------------------------ handlers
    def _on_start(self, ev: ImpactStart) -> list[BouncerEvent]:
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
        p = self.params
        if self._bwd is None or self._phase not in ("armed", "bouncing"):
            return None, []
        bwd, _start = self._bwd
        self._bwd = None
        if self.sideways:
            return self._on_impact_3d(ev, states, last)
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
        if not ev.merged:
            self._t_contact = ev.duration
        v_pc = float(ev.twist_start[2])
        rel = p.impulse_rel_sigma * ev.impulse / (self.forward.gain * p.m_b)
        e_meas, var_e = CORFilter.measure(bwd.v_i, bwd.var, fwd.flight.v_o, rel * rel, v_pc)
        if not ev.merged:
            self._cor_state, _ok = self.cor.update(self._cor_state, e_meas, var_e)
        e = self._cor_state.e
        t0 = float(states.t[last])
        start = self._commanded(states, last)
        index = self._index
        self._index += 1
        self._phase = "bouncing"
        if not fwd.reaches:
            self._deadline = None
            self._phase = "lost"
            est = self._estimate(index, bwd, ev, fwd, e, e_meas, math.nan, v_pc, math.nan, None)
            return self._rest_plan(states, last), [est, Lost(t0, "the ball no longer rises")]
        # launch height of the next flight: the platform moves on at v_p through the
        # contact, and the ball leaves with the offset measured at this contact's end
        offset = fwd.flight.z_o - float(ev.pose_end[2])
        z_launch, v_ref, v_p = offset, 0.0, 0.0
        for _ in range(3):  # fixed point: v_ref depends on z_launch weakly
            v_ref = self.reference.step(ReferenceInput(self._z_ref, z_launch))
            v_p = self.law.step(LawInput(v_ref, fwd.v_i_pred, e, p.mass_ratio))
            z_launch = offset + v_p * self._t_contact
        t_hit = fwd.flight.t_o + fwd.tau
        before = p.k_sigma * p.sigma
        after = p.k_sigma * p.sigma + self._t_contact
        res = self.trajectory.step(WindowRequest(t0, start, t_hit, v_p, before, after))
        self._plans = {2: res.plan}
        self._t_hit = t_hit
        self._deadline = t_hit + after + p.lost_margin
        est = self._estimate(index, bwd, ev, fwd, e, e_meas, v_ref, v_pc, v_p, res)
        return self._horizon(t0), [est]

    def _on_impact_3d(
        self, ev: Impact, states: PlatformStates, last: int
    ) -> tuple[SetpointHorizon | None, list[BouncerEvent]]:
        """Sideways bouncing (thesis figure 4.3): the same blocks with vectors, the
        impact law inverted for the platform normal (law3d), the tilt held over the
        window, and the landing references."""
        p = self.params
        m, g, gain = p.m_b, p.g, self.forward.gain
        planar = p.mode == "2d"
        centre, n_0 = contact_point(ev.pose_start, ev.force_sum, ev.moment_sum, p.r_b)
        if planar:
            centre[1] = 0.0
        # the normal the impulse saw: the platform turns under an off-centre push
        n_c = rotation_matrix(np.asarray(ev.tilt_mean, float))[:, 2]
        fl3 = self._flight3
        T = ev.duration
        # backward: vertical from the flight time (at the ball-centre height on the tilted
        # plate), horizontal from the distance flown, each fused with the prediction
        if self._phase == "armed" or fl3 is None:
            bz = self.backward.step(BackwardInput(ev.t_start, float(centre[2]), None, self._drop))
            v_h, var_h = np.zeros(2), 1e-6  # dropped straight down
        else:
            dt = ev.t_start - fl3.t_o
            fl_z = Flight(fl3.t_o, float(fl3.pos[2]), float(fl3.vel[2]), fl3.var_z)
            if ev.merged or dt < p.min_flight:
                v = float(fl3.vel[2]) - g * dt
                bz = BackwardEstimate(v, fl3.var_z, v, fl3.var_z, v, fl3.var_z, dt, 0.0, False)
                v_h, var_h = fl3.vel[:2].copy(), fl3.var_h
            else:
                bz = self.backward.step(BackwardInput(ev.t_start, float(centre[2]), fl_z))
                # drag slows the horizontal motion along the path (ballistics): the
                # distance flown gives the launch velocity, both arrive decayed
                v_h0 = float(np.linalg.norm(fl3.vel[:2]))
                hf = horizontal_flight(float(fl3.vel[2]), dt, g, self.v_t, v_h0)
                meas = (centre[:2] - fl3.pos[:2]) / hf.time * hf.decay
                var_m = 2.0 * (p.location_sigma * hf.decay / hf.time) ** 2
                w = (1.0 / var_m) / (1.0 / var_m + 1.0 / fl3.var_h)
                v_h = w * meas + (1.0 - w) * fl3.vel[:2] * hf.decay
                var_h = 1.0 / (1.0 / var_m + 1.0 / fl3.var_h)
        v_i = np.array([v_h[0], v_h[1], bz.v_i])
        # forward: momentum change and where the ball leaves, in three axes
        fz = self.forward.step(
            ForwardInput(
                bz.v_i,
                bz.var,
                ev.t_start,
                ev.t_end,
                float(centre[2]),
                ev.impulse,
                ev.impulse_moment,
                0.0,
            )
        )
        if p.sideways_impulse == "normal":
            # frictionless: the impulse is along the platform normal, known from the
            # encoders; its size from the large, well-measured vertical component
            ratio = n_c[:2] / max(float(n_c[2]), 1e-6)
            j_h = ratio * ev.impulse / gain
            mom_h = ratio * ev.impulse_moment / gain
        else:
            j_h = np.array(ev.impulse_xy) / gain
            mom_h = np.array(ev.impulse_moment_xy) / gain
        v_oh = v_h + j_h / m
        x_o = centre[:2] + v_h * T + mom_h / m
        if p.tilt_compliance == "learn" and not ev.merged:
            r = centre - np.asarray(ev.pose_start[:3], float) - p.r_b * (n_0 - [0.0, 0.0, 1.0])
            H = moment_impulse(r, np.array([j_h[0], j_h[1], ev.impulse / gain]))
            seen = np.asarray(ev.tilt_mean[:2], float) - np.asarray(ev.pose_start[3:5], float)
            self._compliance = self.compliance.update(self._compliance, H, seen)
        if planar:
            v_oh[1] = x_o[1] = 0.0
        v_o = np.array([v_oh[0], v_oh[1], fz.flight.v_o])
        # the horizontal impulse is the normal's tilt times the whole impulse: a normal
        # known to normal_sigma makes each bounce's prediction that uncertain, so the
        # distance flown keeps the horizontal velocity from drifting (a random walk)
        j_n = ev.impulse / gain / max(float(n_c[2]), 1e-6)
        var_oh = (
            var_h
            + (p.impulse_rel_sigma * float(np.linalg.norm(j_h)) / m) ** 2
            + (p.normal_sigma * j_n / m) ** 2
            + 1e-10
        )
        pos_o = np.array([x_o[0], x_o[1], fz.flight.z_o])
        self._flight3 = Flight3(ev.t_end, pos_o, v_o, fz.flight.var_v_o, var_oh)
        self._flight = fz.flight
        if not ev.merged:
            self._t_contact = ev.duration
        # COR along the normal, against the platform velocity at the contact start
        v_pc = np.asarray(ev.twist_start[:3], float)
        rel = p.impulse_rel_sigma * ev.impulse / (gain * m)
        e_meas, var_e = CORFilter.measure(
            float(v_i @ n_c), bz.var, float(v_o @ n_c), rel * rel, float(v_pc @ n_c)
        )
        if not ev.merged:
            self._cor_state, _ok = self.cor.update(self._cor_state, e_meas, var_e)
        e = self._cor_state.e
        t0 = float(states.t[last])
        index = self._index
        self._index += 1
        self._phase = "bouncing"
        landed = (float(centre[0]), float(centre[1]))
        if not fz.reaches:
            self._deadline = None
            self._phase = "lost"
            est = self._estimate(
                index, bz, ev, fz, e, e_meas, math.nan, float(v_pc[2]), math.nan, None
            )
            return self._rest_plan(states, last), [est, Lost(t0, "the ball no longer rises")]
        hf = horizontal_flight(fz.flight.v_o, fz.tau, g, self.v_t, float(np.linalg.norm(v_oh)))
        landing = x_o + v_oh * hf.time
        # the landing references look at the NEXT contact (thesis eq. 4.19 with the
        # predicted impact location): the flight after it is the one being planned. With
        # the contact just made instead, every target would be aimed at twice.
        if self._landing is None:
            self._landing = self.landing_ref.initial()
        self._landing = self.landing_ref.step(self._landing, landing)
        target = self._landing.target.copy()
        aim = landing.copy() if self._aim is None else self._aim
        self._aim = target
        v_i_pred = np.array([v_oh[0] * hf.decay, v_oh[1] * hf.decay, fz.v_i_pred])
        offset = fz.flight.z_o - float(centre[2])
        z_launch = offset
        cmd = None
        v_ref = np.zeros(3)
        for _ in range(3):  # the launch height depends on the platform speed weakly
            launch = np.array([landing[0], landing[1], z_launch])
            v_ref = self.reference3.step(Reference3DInput(self._z_ref, target, launch, 0.0))
            if planar:
                v_ref[1] = 0.0
            cmd = self.law3.step(Law3DInput(v_ref, v_i_pred, e, g * self._t_contact))
            z_launch = offset + float(cmd.v_p[2]) * self._t_contact
        assert cmd is not None
        tilt_cmd = np.asarray(cmd.tilt, float)
        deflection = np.zeros(2)
        clipped = cmd.clipped
        if p.tilt_compliance == "learn":
            # the push expected at the next contact: the impulse the law's command gives
            # (plus gravity's over the contact) at the predicted landing point
            n_w = cmd.normal
            J = m * (cmd.v_o - v_i_pred) + np.array([0.0, 0.0, m * g * self._t_contact])
            r_xy = landing - p.r_b * n_w[:2]
            r = np.array([r_xy[0], r_xy[1], -float(r_xy @ n_w[:2]) / float(n_w[2])])
            H = moment_impulse(r, J)
            deflection = self.compliance.deflection(self._compliance, H)
            if planar:
                deflection[0] = 0.0
            tilt_cmd, c2 = self.compliance.command(
                self._compliance, tilt_cmd, H, self.law3.tilt_max
            )
            if planar:
                tilt_cmd[0] = 0.0
            clipped = clipped or c2
        nrm = rotation_matrix(tilt_cmd)[:, 2]
        # the plate at t_hit is placed so that the contact point under the predicted
        # landing is at height 0, where the arrival was predicted
        q_h = landing - p.r_b * nrm[:2]
        z_hit = float(q_h @ nrm[:2]) / float(nrm[2]) - p.r_b * (float(nrm[2]) - 1.0)
        t_hit = fz.flight.t_o + fz.tau
        before = p.k_sigma * p.sigma
        after = p.k_sigma * p.sigma + self._t_contact
        res = self.trajectory.step(
            WindowRequest(
                t0,
                self._commanded(states, last, 2),
                t_hit,
                float(cmd.v_p[2]),
                before,
                after,
                z_hit,
            )
        )
        plans = {2: res.plan}
        if abs(float(cmd.v_p[0])) > 0.0:  # the thesis's law moves the plate sideways
            rx_res = self.traj_x.step(
                WindowRequest(
                    t0, self._commanded(states, last, 0), t_hit, float(cmd.v_p[0]), before, after
                )
            )
            plans[0] = rx_res.plan
        tilt_axes = (4,) if planar else (3, 4)
        for axis in tilt_axes:
            tr = self.traj_tilt.step(
                WindowRequest(
                    t0,
                    self._commanded(states, last, axis),
                    t_hit,
                    0.0,
                    before,
                    after,
                    float(tilt_cmd[axis - 3]),
                )
            )
            plans[axis] = tr.plan
        self._plans = plans
        self._t_hit = t_hit
        self._deadline = t_hit + after + p.lost_margin
        est = self._estimate(
            index, bz, ev, fz, e, e_meas, float(v_ref[2]), float(v_pc[2]), 0.0, res
        )
        est = dataclasses.replace(
            est,
            v_p_wanted=float(cmd.v_p[2]),
            v_i_vec=_t3(v_i),
            v_o_vec=_t3(v_o),
            v_i_pred_vec=_t3(v_i_pred),
            landed=landed,
            landing_pred=(float(landing[0]), float(landing[1])),
            target=(float(aim[0]), float(aim[1])),
            target_after=(float(target[0]), float(target[1])),
            tilt=(float(tilt_cmd[0]), float(tilt_cmd[1])),
            tilt_clipped=clipped,
            tilt_seen=(float(ev.tilt_mean[0]), float(ev.tilt_mean[1])),
            tilt_deflection=(float(deflection[0]), float(deflection[1])),
        )
        return self._horizon(t0), [est]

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
    @property
    def _plan(self) -> PlatformPlan | None:
        return self._plans.get(2)

    def _commanded(self, states: PlatformStates, k: int, axis: int = 2) -> AxisState:
        """Where the current plan has the platform's ``axis`` (pose column) at sample
        ``k``: the new plan continues the setpoint stream in position, velocity and
        acceleration. Before any plan the station has commanded rest at neutral (the
        loop's guard starts there), not the measured pose: a plate the ball has just
        pushed is not where it was sent."""
        t0 = float(states.t[k])
        plan = self._plans.get(axis)
        if plan is not None:
            return AxisState(*plan.at(t0))
        return AxisState(0.0, 0.0, 0.0)

    def _generator(self, axis: int) -> TrajectoryGenerator:
        if axis == 2:
            return self.trajectory
        return self.traj_tilt if axis in (3, 4) else self.traj_x

    def _rest_plan(self, states: PlatformStates, k: int) -> SetpointHorizon:
        t0 = float(states.t[k])
        axes = set(self._plans) | {2}
        self._plans = {
            a: self._generator(a).to_rest(t0, self._commanded(states, k, a), "lost") for a in axes
        }
        return self._horizon(t0)

    def _horizon(self, t0: float) -> SetpointHorizon:
        """Setpoints at the plant tick from one tick after ``t0`` until every axis is at
        rest at neutral (at least one setpoint)."""
        h = self.tick
        t_rest = max(pl.t_rest for pl in self._plans.values())
        m = max(1, math.ceil((t_rest - t0) / h - 1e-9))
        # on the tick grid n·h, so that two plans name the same tick by the same float
        n0 = round(t0 / h)
        times = h * np.arange(n0 + 1, n0 + m + 1, dtype=np.float64)
        pose = np.zeros((m, 6))
        twist = np.zeros((m, 6))
        for axis, plan in self._plans.items():
            z, v, _a = plan.sample_increasing(times)
            pose[:, axis] = z
            twist[:, axis] = v
        return SetpointHorizon(times, pose, twist)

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
