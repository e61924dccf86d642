"""The station loop: one code path for the booth and for headless runs.

::

    plant.read() ──> SampleBatch ──> estimator ─> PlatformStates ──> bouncer.step()
         ^                                                               │
         │                        plan (SetpointHorizon) <───────────────┘
         └── plant.command() <── guard (stroke, tilt, velocity, acceleration)

One :meth:`ControlLoop.step` is one iteration. Paced (the booth, the bridge) it runs once a
tick on the plant's clock; unpaced (headless) a lookahead simulator hands over many ticks at
once and the loop keeps only the samples the bouncer consumed before it issued a new plan:
the plant recomputes the rest under that plan, so both paths see the same samples.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from time import perf_counter_ns
from typing import Any, cast

import numpy as np

from app.bounce.bouncer import BounceParams, Bouncer
from app.bounce.calibration import OnlineCalibration
from app.bounce.events import BouncerEvent
from app.bounce.impacts import DetectorOutput, DetectorState, ImpactDetector
from app.estimation import PlatformEstimator, estimator_for
from app.plant import Fault, Plant, PlatformStates, SampleBatch, SetpointHorizon
from app.plants import implied_by_mode, implied_controller, make_plant, plant_for_mode
from app.station.guard import GuardState, SetpointGuard, state_before
from app.station.timing import COMMAND, DETECTION, GUARD, PLANNING, READ, SENSING, PhaseClock


@dataclass(frozen=True, slots=True)
class LoopTick:
    """What one loop iteration saw and did."""

    batch: SampleBatch
    states: PlatformStates
    events: tuple[BouncerEvent, ...]
    faults: tuple[Fault, ...]
    plan: SetpointHorizon | None = None
    """The guarded plan issued in this iteration, if any."""


class _TimedDetector:
    """The bouncer's impact detector with its time kept (``ns``, summed over the calls of
    one bouncer step): the rest of the bouncer's step is its planning."""

    __slots__ = ("inner", "ns")

    def __init__(self, inner: ImpactDetector) -> None:
        self.inner = inner
        self.ns = 0

    def step(
        self, state: DetectorState, states: PlatformStates, start: int = 0, stop: int | None = None
    ) -> DetectorOutput:
        t0 = perf_counter_ns()
        out = self.inner.step(state, states, start, stop)
        self.ns += perf_counter_ns() - t0
        return out

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


class ControlLoop:
    """Wires plant, estimator, bouncer and guard; owns all controller state."""

    def __init__(
        self,
        plant: Plant,
        bouncer: Bouncer,
        estimator: PlatformEstimator | None = None,
        guard: SetpointGuard | None = None,
        calibration: OnlineCalibration | None = None,
        pace: float | None = None,
        plant_for_mode: Callable[[str], Plant] | None = None,
    ) -> None:
        spec = plant.spec
        if pace is not None and not spec.lookahead:
            raise ValueError("pace needs a lookahead plant: a paced plant advances one tick")
        self.pace = pace
        """Live station on a lookahead simulator: each step advances the plant by at most
        ``pace`` seconds of plant time (the samples of that stretch are computed in C at
        once and handed over together); None: headless, as far as the bouncer expects."""
        self._paced_until = 0.0
        self._plant_for_mode = plant_for_mode
        self.plant = plant
        self.bouncer = bouncer
        self.estimator = estimator if estimator is not None else estimator_for(spec)
        self.guard = guard if guard is not None else SetpointGuard(spec.limits, spec.tick)
        self.calibration = calibration
        """Online impulse-gain calibration from the flight times (thesis 5.5's 31 % low
        impulse absorbed); fed with every tick's events, it sets the bouncer's gain."""
        self._guard_state = GuardState.at_rest()
        self._plan: SetpointHorizon | None = None
        self._plan_start = self._guard_state
        """The state the current plan continues from (where a new one may start before it)."""
        self._hint: float | None = None
        self._t = 0.0
        self._drop_height: float | None = None
        self.phases = PhaseClock()
        """Where each step's time goes (read, sensing, detection, planning, guard,
        command); the station's runtime adds its own blocks and ends each tick."""
        self._timed: _TimedDetector | None = None
        self._deferred: tuple[BouncerEvent, ...] = ()
        """Live, the contacts of the last tick, for the calibration in this one (the
        gain it finds applies from the next contact on either way)."""
        self._live = pace is not None or not spec.lookahead
        self._ramp: _StopRamp | None = None
        """The stop's ramp being guarded a chunk a tick (live, a plant stepped a tick at
        a time)."""

    @property
    def t(self) -> float:
        """Plant time of the last consumed sample."""
        return self._t

    @property
    def plan(self) -> SetpointHorizon | None:
        return self._plan

    # --- operator actions, applied between iterations -------------------------------
    def arm(self, drop_height: float) -> None:
        """Get ready for a ball released from ``drop_height`` above the neutral platform."""
        self._observe()
        self._drop_height = drop_height
        self.bouncer.arm(drop_height)
        if self.calibration is not None:
            self.calibration.arm(drop_height)

    def drop(self) -> bool:
        """Release the ball (simulators). False where the operator releases it by hand."""
        if self._drop_height is None:
            raise RuntimeError("drop before arm: no drop height")
        return self.plant.drop_ball(self._drop_height)

    def set_reference(self, reference_height: float) -> None:
        self.bouncer.set_reference(reference_height)

    def set_mode(self, mode: str) -> None:
        """1D (the tube) or 2D/3D (the open plate), between runs: the bouncer is made anew
        for the mode and, on a simulator, the plant too (the tube taken off, or the thesis's
        2D lumped model); on the robot the operator takes the tube off."""
        if mode == self.bouncer.params.mode:
            return
        params = self.bouncer.params.model_copy(update=implied_by_mode(mode, self.plant.spec))
        if self._plant_for_mode is not None:
            plant = self._plant_for_mode(mode)
            if plant is not self.plant:
                self.plant.close()
                self.plant = plant
                self.estimator = estimator_for(plant.spec)
                self.guard = SetpointGuard(plant.spec.limits, plant.spec.tick)
        spec = self.plant.spec
        ref = self.bouncer.reference_height
        self.bouncer = Bouncer(params, spec.limits, spec.tick)
        self.bouncer.set_reference(ref)
        self.reset()

    def set_target(self, x: float) -> None:
        """Sideways: land alternately at +-|x| (m); 0 keeps the thesis's +-0.05 m. The
        running controller takes it over (a bouncing ball goes on, towards the new
        landings); in 1D it is kept for the next sideways run."""
        self.bouncer.set_x_amplitude(abs(x) if x != 0.0 else 0.05)

    @property
    def controller_phase(self) -> str:
        """The controller's own phase (``idle``, ``armed``, ``bouncing``, ``lost``): what
        the station may show."""
        return self.bouncer.phase

    def stop(self) -> None:
        """Controller idle, platform ramped back to neutral. Live on a plant stepped a
        tick at a time (the lumped simulator, the robot), the ramp is guarded
        ``STOP_CHUNK`` samples a tick, each chunk sent well before it is due: the guard's
        sequential limiter over a whole ramp from a moving platform (400 samples) took a
        tick of ~10 ms; headless, and on a lookahead simulator, whole."""
        self.bouncer.disarm()
        self._drop_height = None
        tick = self.plant.spec.tick
        start = self._guard_state_at(self._t + tick)
        finite = np.isfinite(start.pose).all() and np.isfinite(start.velocity).all()
        if self.plant.spec.lookahead or not finite:
            self._ramp = None
            self._send(self.guard.ramp_to_neutral(start))
            return
        self._ramp = _StopRamp(neutral_request(start, self.guard, tick), start)
        self._ramp_chunk()

    def _ramp_chunk(self) -> None:
        """The next chunk of the stop's ramp guarded from where the last one ended, and
        sent (the plan so far: the chunks before it, then it)."""
        ramp = self._ramp
        if ramp is None:
            return
        req, i = ramp.request, ramp.next
        j = min(len(req), i + STOP_CHUNK)
        t0 = perf_counter_ns()
        out = self.guard.apply(SetpointHorizon(req.t[i:j], req.pose[i:j]), ramp.state)
        self.phases.add(GUARD, perf_counter_ns() - t0)
        guarded = out.horizon
        if self._plan is not None and i > 0:
            before = self._plan.slice(-math.inf, float(req.t[i]) - 0.5 * self.plant.spec.tick)
            guarded = _joined(before, guarded)
        ramp.next, ramp.state = j, _state_at(out.horizon, j - i - 1, ramp.state)
        if j >= len(req):
            self._ramp = None
        t1 = perf_counter_ns()
        self._plan = guarded
        if self.plant.spec.horizon is None:
            self.plant.command(out.horizon)
            self._guard_state = out.state
        else:
            self._send_window()
        self.phases.add(COMMAND, perf_counter_ns() - t1)

    def reset(self) -> None:
        """Plant and controller back to the start: the plant's clock restarts, so the
        bouncer starts afresh too (its plans are on the old clock); the calibrated
        impulse gain, a property of the robot, is kept."""
        old = self.bouncer
        self.bouncer = Bouncer(old.params, old.limits, old.tick)
        self.bouncer.set_reference(old.reference_height)
        self.bouncer.set_impulse_gain(old.forward.gain)
        self.plant.reset()
        self._guard_state = GuardState.at_rest()
        self._plan = None
        self._ramp = None
        self._deferred = ()
        self._plan_start = self._guard_state
        self._hint = None
        self._t = 0.0
        self._paced_until = 0.0
        self._drop_height = None

    # --- the iteration ----------------------------------------------------------------
    def step(self) -> LoopTick:
        spec = self.plant.spec
        ph = self.phases
        hint = self._hint
        if hint is not None and hint < self._t + spec.tick:
            hint = None  # a stale expectation: let the plant take its default chunk
        if self.pace is not None:
            self._paced_until = max(self._paced_until, self._t) + self.pace
            hint = self._paced_until if hint is None else min(hint, self._paced_until)
            if hint < self._t + 0.5 * spec.tick:
                hint = self._t + spec.tick
        t0 = perf_counter_ns()
        batch = self.plant.read(until=hint if spec.lookahead else None)
        t1 = perf_counter_ns()
        ph.add(READ, t1 - t0)
        if len(batch) == 0:
            empty = PlatformStates(batch.t, batch.q, batch.qd, batch.tau)
            return LoopTick(batch, empty, (), batch.faults)
        states = self.estimator(batch)
        t2 = perf_counter_ns()
        ph.add(SENSING, t2 - t1)
        self._observe()  # the last tick's contacts (live), before the bouncer steps on
        timed = self._timed_detector()
        out = self.bouncer.step(states)
        if self.calibration is not None and out.events:
            if self._live:  # the tick that planned is the long one: calibrate in the next
                self._deferred = out.events
            else:
                self.calibration.observe(out.events, self.bouncer)
        t3 = perf_counter_ns()
        ph.add(DETECTION, timed.ns)
        ph.add(PLANNING, t3 - t2 - timed.ns)
        if out.consumed < len(batch):
            batch = batch.head(out.consumed)
            states = PlatformStates(
                states.t[: out.consumed],
                states.pose[: out.consumed],
                states.twist[: out.consumed],
                states.wrench[: out.consumed],
            )
        self._t = float(batch.t[-1])
        self._hint = out.hint_until
        faults = batch.faults
        sent: SetpointHorizon | None = None
        if out.plan is not None and len(out.plan):
            self._ramp = None  # a new plan replaces the stop's ramp
            faults = faults + self._send(out.plan)
            sent = self._plan
        elif self._ramp is not None:
            if self._ramp.fresh:
                self._ramp.fresh = False  # its first chunk went with the stop
            else:
                self._ramp_chunk()
        elif spec.horizon is not None and self._plan is not None:
            t4 = perf_counter_ns()
            self._send_window()
            ph.add(COMMAND, perf_counter_ns() - t4)
        return LoopTick(batch, states, tuple(out.events), faults, sent)

    def _observe(self) -> None:
        """The calibration observes the contacts deferred from the last tick."""
        if self._deferred and self.calibration is not None:
            self.calibration.observe(self._deferred, self.bouncer)
        self._deferred = ()

    def _timed_detector(self) -> _TimedDetector:
        """The current bouncer's detector, timed (a new bouncer gets it timed anew)."""
        det = self.bouncer.detector
        timed = self._timed
        if timed is None or det is not timed:
            inner = det.inner if isinstance(det, _TimedDetector) else det
            timed = self._timed = _TimedDetector(inner)
            self.bouncer.detector = cast(ImpactDetector, timed)
        timed.ns = 0
        return timed

    def _send(self, plan: SetpointHorizon) -> tuple[Fault, ...]:
        """Guard a new plan, keep it, and send it (whole, or its first window)."""
        t0 = perf_counter_ns()
        start = self._guard_state_at(float(plan.t[0]))
        result = self.guard.apply(plan, start)
        self._plan, self._plan_start = result.horizon, start
        t1 = perf_counter_ns()
        self.phases.add(GUARD, t1 - t0)
        if self.plant.spec.horizon is None:
            self.plant.command(result.horizon)
            self._guard_state = result.state
        else:
            self._send_window()
        self.phases.add(COMMAND, perf_counter_ns() - t1)
        return result.faults

    def _guard_state_at(self, t0: float) -> GuardState:
        """The commanded pose and rates one tick before ``t0``: where a new plan starts."""
        tick = self.plant.spec.tick
        plan = self._plan
        if plan is None:
            return GuardState(t0 - tick, self._guard_state.pose.copy(), np.zeros(6))
        # the setpoint before t0 (half a tick of slack: plan times carry rounding)
        last = state_before(plan, t0 - 0.5 * tick, self._plan_start)
        return GuardState(t0 - tick, last.pose, last.velocity)

    def _send_window(self) -> None:
        plan = self._plan
        spec = self.plant.spec
        if plan is None or spec.horizon is None:
            return
        window = plan.slice(self._t + 0.5 * spec.tick, self._t + spec.horizon)
        if len(window):
            self.plant.command(window)


STOP_CHUNK = 10
"""Samples of a stop's ramp guarded in one tick (about 0.3 ms where the limiter works
sample by sample): 10 ms of ramp, sent 9 ticks before the next chunk is due."""


@dataclass(slots=True)
class _StopRamp:
    """A stop's ramp to neutral as asked (``request``), guarded up to sample ``next``,
    the guard's output there being ``state``."""

    request: SetpointHorizon
    state: GuardState
    next: int = 0
    fresh: bool = True


def neutral_request(state: GuardState, guard: SetpointGuard, tick: float) -> SetpointHorizon:
    """The ramp to neutral :meth:`SetpointGuard.ramp_to_neutral` limits, as asked: a
    smoothstep from ``state``'s pose at 0.05 m/s (or the velocity limit), one sample a
    tick, ending at rest at neutral."""
    pose0 = state.pose
    speed = min(0.05, guard.limits.velocity)
    steps = max(1, int(np.ceil(float(np.linalg.norm(pose0)) / (speed * tick))))
    s = np.linspace(0.0, 1.0, steps + 1)[1:]
    smooth = s * s * (3.0 - 2.0 * s)  # zero velocity at both ends
    t = state.t + tick * np.arange(1, steps + 1, dtype=np.float64)
    return SetpointHorizon(t, pose0[None, :] * (1.0 - smooth[:, None]))


def _state_at(h: SetpointHorizon, k: int, before: GuardState) -> GuardState:
    """The guarded horizon's sample ``k`` with its rates ``(p[k] - p[k-1]) / h[k]``
    (moving: a chunk of a ramp continues from it)."""
    p_prev = h.pose[k - 1] if k > 0 else before.pose
    t_prev = float(h.t[k - 1]) if k > 0 else before.t
    return GuardState(float(h.t[k]), h.pose[k].copy(), (h.pose[k] - p_prev) / (h.t[k] - t_prev))


def _joined(a: SetpointHorizon, b: SetpointHorizon) -> SetpointHorizon:
    """``a``'s setpoints, then ``b``'s (rates kept where both have them)."""
    if not len(a):
        return b
    both = len(a.twist) and len(b.twist)
    tw = np.concatenate((a.twist, b.twist)) if both else np.zeros((0, 6))
    return SetpointHorizon(np.concatenate((a.t, b.t)), np.concatenate((a.pose, b.pose)), tw)


def build_loop(
    plant_name: str,
    plant_params: dict[str, Any] | None = None,
    controller_params: dict[str, Any] | None = None,
    lookahead: bool = False,
    plant: Plant | None = None,
    pace: float | None = None,
) -> ControlLoop:
    """A loop on a named simulator: ``lumped`` (the thesis's 1D plant) or ``hexapod``.
    ``plant``: reuse this one (reset first) instead of building it from the parameters.
    ``pace``: a live station stepping a lookahead simulator that many seconds a step."""
    lookahead = lookahead or pace is not None
    base = dict(plant_params or {})
    if plant is None:
        plant = make_plant(plant_name, base, lookahead=lookahead)
    else:
        plant.reset()
    spec = plant.spec
    controller = {**implied_controller(plant_name, spec), **(controller_params or {})}
    bouncer = Bouncer(BounceParams(**controller), spec.limits, spec.tick)

    def plant_of_mode(mode: str) -> Plant:
        if plant_name == "bridge":
            return loop.plant  # the robot: the operator takes the tube off
        name = plant_for_mode(plant_name, mode)
        params = (
            dict(base) if name == plant_for_mode(plant_name, "1d") or name == plant_name else {}
        )
        if name == "hexapod":
            params["ball"] = "tube" if mode == "1d" else "plate"
        return make_plant(name, params, lookahead=lookahead)

    loop = ControlLoop(
        plant, bouncer, calibration=OnlineCalibration(), pace=pace, plant_for_mode=plant_of_mode
    )
    return loop
