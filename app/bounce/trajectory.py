"""Platform trajectory (thesis section 3.7 and appendix B; block GT of figure 3.4).

The plan for one bounce, in z (1D), all of it checked before it is returned:

::

      z
      │             window: constant v_p          return
      │                  ╱‾‾‾‾‾‾╲___
   0 ─┼──╮ approach     ╱ t_hit    ‾‾‾╲___________  rest at neutral
      │   ╲___________╱
      └──t0──────────t3──────t4─────────t_rest──> t

- approach: from the current commanded state (position, velocity, acceleration) at
  ``t0`` to ``(z3, v_p, 0)`` at exactly ``t3 = t_hit - before``, ``z3 = -before·v_p``:
  one jerk-limited, time-synchronised ruckig profile (``minimum_duration = t3 - t0``);
  it dips as deep as needed to reach ``v_p``;
- window: constant ``v_p`` from ``t3`` to ``t4 = t_hit + after`` (``after`` covers the
  prediction error and the contact itself), through neutral at ``t_hit``;
- return: time-optimal jerk-limited profile from ``(z4, v_p, 0)`` to rest at neutral.

Why ruckig rather than the thesis's quadratic/cubic pieces: bounded jerk (the
flexures and the lumped plate's spring are excited less), exact time synchronisation
from any start state (the new plan starts while the previous one is still decelerating)
and analytic position extrema for the stroke check. Checks: stroke (every segment's
extrema), velocity (window speed; ruckig keeps the rest within ``v_max``), acceleration
and jerk (ruckig), time (the approach must end exactly at ``t3``). An infeasible
``v_p`` is saturated (bisection on its magnitude) to the largest feasible one; if even
``v_p = 0`` cannot be met the plan goes to rest at neutral as fast as allowed. A plan is
always returned.

:func:`thesis_profile_feasibility` reproduces the thesis's own profile (appendix B, sign
slip fixed) for the feasibility figures of physics.md.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from itertools import pairwise
from typing import TypeGuard

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Trajectory

from app.constants import G
from app.plant import FloatArray


@dataclass(frozen=True, slots=True)
class AxisState:
    """Position, velocity and acceleration of one platform axis (z, or a tilt angle)."""

    z: float
    v: float
    a: float = 0.0


@dataclass(frozen=True, slots=True)
class TrajectoryLimits:
    z_min: float  # m, lowest allowed platform z (stroke, margin applied)
    z_max: float
    v_max: float
    a_max: float
    j_max: float


@dataclass(frozen=True, slots=True)
class WindowRequest:
    t0: float  # plan start (the decision time)
    start: AxisState  # commanded state at t0
    t_hit: float  # predicted impact at neutral
    v_p: float  # wanted platform velocity at the impact
    before: float  # window before t_hit, s (k σ)
    after: float  # window after t_hit, s (k σ + contact time)
    z_hit: float = 0.0  # where the window passes at t_hit (0: neutral; a held tilt angle)


Segment = tuple[float, float, float, float, float]
"""One constant-jerk segment: start time, and position, velocity, acceleration, jerk there."""


@dataclass(frozen=True, slots=True)
class PiecewiseJerk:
    """Piecewise-constant-jerk motion: segment k starts at ``t[k]`` with ``p[k], v[k],
    a[k]`` and has jerk ``j[k]``; the last segment holds its state (j, a of it apply).
    ``rows`` (5, n): the rows ``t, p, v, a, j``."""

    rows: FloatArray

    @staticmethod
    def of(segments: list[Segment]) -> PiecewiseJerk:
        """The motion of ``(t, p, v, a, j)`` segments in time order."""
        return PiecewiseJerk(np.array(segments, dtype=float).T)

    @property
    def t(self) -> FloatArray:
        return self.rows[0]

    @property
    def p(self) -> FloatArray:
        return self.rows[1]

    @property
    def v(self) -> FloatArray:
        return self.rows[2]

    @property
    def a(self) -> FloatArray:
        return self.rows[3]

    @property
    def j(self) -> FloatArray:
        return self.rows[4]

    def extrema(self) -> tuple[float, float]:
        """Lowest and highest position, exactly (:func:`_extrema`)."""
        return _extrema(self.rows.T.tolist())  # the segments, each a list of floats

    def at(self, time: float) -> tuple[float, float, float]:
        """Position, velocity and acceleration at one instant: :meth:`sample` in floats."""
        rows = self.rows
        k = max(bisect_right(rows[0].tolist(), time) - 1, 0)
        t, p, v, a, j = rows[:, k].tolist()
        d = time - t
        return (
            p + v * d + a * d * d / 2.0 + j * d * d * d / 6.0,
            v + a * d + j * d * d / 2.0,
            a + j * d,
        )

    def sample(self, times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position, velocity and acceleration at ``times`` (before ``t[0]``: the first
        segment's polynomial)."""
        t, p, v, a, j = self.rows
        k = np.maximum(np.searchsorted(t, times, side="right") - 1, 0)
        return _polynomials(times - t[k], p[k], v[k], a[k], j[k])

    def sample_increasing(self, times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:meth:`sample` at increasing ``times`` (a horizon's tick grid), to the bit:
        each segment's first sample found by one search of the segment starts among the
        times, its coefficients repeated over its run of samples."""
        m = len(times)
        first = np.searchsorted(times, self.rows[0]).tolist()  # first sample >= t[k]
        counts = [b - a for a, b in zip(first, [*first[1:], m], strict=True)]
        counts[0] += first[0]  # before t[0]: the first segment's polynomial
        t, p, v, a, j = np.repeat(self.rows, counts, axis=1)
        return _polynomials(times - t, p, v, a, j)


def _polynomials(
    d: FloatArray, p: FloatArray, v: FloatArray, a: FloatArray, j: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``z = p + v d + a d²/2 + j d³/6``, ``v + a d + j d²/2`` and ``a + j d``, the terms
    they share formed once, in the order of the products written out."""
    ad = a * d
    jd = j * d
    jdd = jd * d
    return p + v * d + ad * d / 2.0 + jdd * d / 6.0, v + ad + jdd / 2.0, a + jd


def _extrema(segments: list[Segment]) -> tuple[float, float]:
    """Lowest and highest position of a piecewise-jerk motion, exactly: segment ends and
    the zeros of the velocity inside each segment (the last segment holds: its start
    only). Each candidate ``d`` in ``[0, dur]`` gives ``z = p + v d + a d²/2 + j d³/6``;
    at ``d = 0`` that is ``p``."""
    lo = hi = segments[0][1]
    for (t, p, v, a, j), after in pairwise(segments):
        if p < lo:
            lo = p
        elif p > hi:
            hi = p
        dur = after[0] - t
        # the segment's end, then the zeros of its velocity
        if abs(j) > 1e-15:
            disc = a * a - 2.0 * j * v
            if disc >= 0.0:
                r = math.sqrt(disc)
                cands: tuple[float, ...] = (dur, (-a + r) / j, (-a - r) / j)
            else:
                cands = (dur,)
        elif abs(a) > 1e-15:
            cands = (dur, -v / a)
        else:
            cands = (dur,)
        for d in cands:
            if 0.0 <= d <= dur:
                z = p + v * d + a * d * d / 2.0 + j * d * d * d / 6.0
                if z < lo:
                    lo = z
                elif z > hi:
                    hi = z
    p = segments[-1][1]  # the last segment holds its start
    if p < lo:
        lo = p
    elif p > hi:
        hi = p
    return lo, hi


@dataclass(frozen=True, slots=True)
class PlatformPlan:
    """A checked plan. ``feasible`` False: the fallback (rest at neutral), ``reason``
    says which check failed for the wanted velocity."""

    t0: float
    t3: float
    t4: float
    t_rest: float
    v_p: float
    motion: PiecewiseJerk
    z_lo: float
    z_hi: float
    feasible: bool
    reason: str

    def sample(self, times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        return self.motion.sample(times)

    def sample_increasing(self, times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        return self.motion.sample_increasing(times)

    def at(self, time: float) -> tuple[float, float, float]:
        return self.motion.at(time)


@dataclass(frozen=True, slots=True)
class TrajectoryResult:
    plan: PlatformPlan
    v_p_wanted: float
    v_p_commanded: float
    saturated: bool
    feasible: bool  # False: not even v_p = 0 fits; the plan is the fallback
    reason: str  # why the wanted v_p was not feasible ("" when it was)


def _segments(traj: Trajectory, t0: float) -> list[Segment]:
    """(t, p, v, a, j) of a 1-DoF ruckig trajectory's phases, absolute times."""
    out: list[Segment] = []
    prof = traj.profiles[0][0]
    t = t0
    br = prof.brake
    if br.duration > 0.0:
        t = _append_phases(out, t, br.t, br.p, br.v, br.a, br.j)
    _append_phases(out, t, prof.t, prof.p, prof.v, prof.a, prof.j)
    return out


def _append_phases(
    out: list[Segment],
    t: float,
    durations: list[float],
    p: list[float],
    v: list[float],
    a: list[float],
    j: list[float],
) -> float:
    """Appends the phases of positive duration, the first starting at ``t`` (ruckig's
    per-phase lists, read once: each attribute access converts them); returns the end."""
    for k, dur in enumerate(durations):
        if dur > 0.0:
            out.append((t, p[k], v[k], a[k], j[k]))
            t += dur
    return t


def _feasible(plan: PlatformPlan | str) -> TypeGuard[PlatformPlan]:
    """A plan of :meth:`TrajectoryGenerator._build` that passed every check (a string is
    the name of the check that failed before any motion existed)."""
    return isinstance(plan, PlatformPlan) and plan.feasible


_RUCKIG_OK = (Result.Working, Result.Finished)
_REST = AxisState(0.0, 0.0, 0.0)

SATURATION_REL = 0.005
"""How close (relative) a saturated platform velocity is to the largest reachable one."""


class TrajectoryGenerator:
    """Builds and checks the plan; see the module docstring."""

    def __init__(self, limits: TrajectoryLimits, iterations: int = 16) -> None:
        if not (limits.z_min < 0.0 < limits.z_max):
            raise ValueError(f"trajectory: stroke [{limits.z_min}, {limits.z_max}] must hold 0")
        if min(limits.v_max, limits.a_max, limits.j_max) <= 0:
            raise ValueError("trajectory: velocity, acceleration and jerk limits must be > 0")
        self.lim = limits
        self.iterations = iterations
        self._otg = Ruckig(1)
        # the input's limits are the generator's; each call sets its states
        self._inp = InputParameter(1)
        self._inp.max_velocity = [limits.v_max]
        self._inp.max_acceleration = [limits.a_max]
        self._inp.max_jerk = [limits.j_max]
        # ruckig's outputs for a plan's approach and return: each is read into the plan's
        # segments before it is computed again
        self._approach = Trajectory(1)
        self._return = Trajectory(1)

    def _ruckig(
        self,
        start: AxisState,
        target: AxisState,
        min_duration: float | None,
        traj: Trajectory,
    ) -> Trajectory | None:
        """``traj`` computed from ``start`` to ``target`` (None: ruckig failed)."""
        inp = self._inp
        inp.current_position = [start.z]
        inp.current_velocity = [start.v]
        inp.current_acceleration = [start.a]
        inp.target_position = [target.z]
        inp.target_velocity = [target.v]
        inp.target_acceleration = [target.a]
        inp.minimum_duration = min_duration
        try:
            res = self._otg.calculate(inp, traj)
        except Exception:  # ruckig.RuckigError: input outside its limits
            return None
        if res not in _RUCKIG_OK:
            return None
        return traj

    def build(self, req: WindowRequest) -> PlatformPlan:
        """The plan for ``req`` with its checks; ``feasible`` False names the failure."""
        plan = self._build(req)
        return self._fail(req, plan) if isinstance(plan, str) else plan

    def _build(self, req: WindowRequest) -> PlatformPlan | str:
        """:meth:`build` without the fallback: a check that fails before any motion
        exists returns its name (the saturation search needs only the feasibility, and
        the fallback, the same for every candidate, is made once when it is used)."""
        lim = self.lim
        v_p = req.v_p
        t3 = req.t_hit - req.before
        t4 = req.t_hit + req.after
        z3 = req.z_hit - req.before * v_p
        z4 = req.z_hit + req.after * v_p
        if abs(v_p) > lim.v_max:
            return "velocity"
        reasons: list[str] = []
        T = t3 - req.t0
        if T <= 0.0:
            return "time"
        app = self._ruckig(req.start, AxisState(z3, v_p, 0.0), T, self._approach)
        if app is None:
            return "approach"
        if app.duration > T + 1e-9:
            reasons.append("time")
        ret = self._ruckig(AxisState(z4, v_p, 0.0), _REST, None, self._return)
        if ret is None:
            return "return"
        t_rest = t4 + ret.duration
        segs = _segments(app, req.t0)
        segs.append((t3, z3, v_p, 0.0, 0.0))
        segs.extend(_segments(ret, t4))
        segs.append((t_rest, 0.0, 0.0, 0.0, 0.0))
        # ruckig 0.19's position_extrema misses a maximum inside a constant-jerk-free
        # phase (seen: 0.054 m reported, 0.070 m reached); the extrema are computed here
        z_lo, z_hi = _extrema(segs)
        motion = PiecewiseJerk.of(segs)
        if z_lo < lim.z_min - 1e-12 or z_hi > lim.z_max + 1e-12:
            reasons.append("stroke")
        return PlatformPlan(
            req.t0, t3, t4, t_rest, v_p, motion, z_lo, z_hi, not reasons, ",".join(reasons)
        )

    def to_rest(self, t0: float, start: AxisState, reason: str = "") -> PlatformPlan:
        """Time-optimal plan to rest at neutral (after a lost ball, or as the fallback)."""
        traj = self._ruckig(start, _REST, None, self._return)
        if traj is None:  # cannot happen within the limits; hold the start position
            segs: list[Segment] = [(t0, start.z, 0.0, 0.0, 0.0)]
            t_rest = t0
        else:
            segs = _segments(traj, t0)
            t_rest = t0 + traj.duration
            segs.append((t_rest, 0.0, 0.0, 0.0, 0.0))
        z_lo, z_hi = _extrema(segs)
        motion = PiecewiseJerk.of(segs)
        return PlatformPlan(t0, t_rest, t_rest, t_rest, 0.0, motion, z_lo, z_hi, False, reason)

    def _fail(self, req: WindowRequest, reason: str) -> PlatformPlan:
        return self.to_rest(req.t0, req.start, reason)

    def step(self, req: WindowRequest) -> TrajectoryResult:
        """The plan for the wanted ``v_p``, saturated to the largest feasible magnitude
        (same sign) when needed; never returns nothing. A window that only holds a
        position (``v_p = 0``, e.g. a tilt) is saturated on ``z_hit`` instead."""
        plan = self._build(req)
        if _feasible(plan):
            return TrajectoryResult(plan, req.v_p, req.v_p, False, True, "")
        reason = plan if isinstance(plan, str) else plan.reason
        if req.v_p == 0.0 and req.z_hit != 0.0:
            return self._saturate_hold(req, reason)
        zero = self._build(_with_v(req, 0.0))
        if not _feasible(zero):
            fb = self.to_rest(req.t0, req.start, reason)
            return TrajectoryResult(fb, req.v_p, 0.0, True, False, reason)
        lo, hi, best = 0.0, 1.0, zero
        k = 0
        # ``iterations`` halvings, then more while the bracket is wide against what is
        # reachable (a start that leaves almost no speed: 1 % of it, at most 16 more)
        while k < self.iterations or (hi - lo > SATURATION_REL * lo and k < 2 * self.iterations):
            mid = 0.5 * (lo + hi)
            cand = self._build(_with_v(req, mid * req.v_p))
            if _feasible(cand):
                lo, best = mid, cand
            else:
                hi = mid
            k += 1
        return TrajectoryResult(best, req.v_p, best.v_p, True, True, reason)

    def _saturate_hold(self, req: WindowRequest, reason: str) -> TrajectoryResult:
        """Largest fraction of ``z_hit`` that can be held over the window."""
        zero = self._build(_with_z(req, 0.0))
        if not _feasible(zero):
            fb = self.to_rest(req.t0, req.start, reason)
            return TrajectoryResult(fb, 0.0, 0.0, True, False, reason)
        lo, hi, best = 0.0, 1.0, zero
        for _ in range(self.iterations):
            mid = 0.5 * (lo + hi)
            cand = self._build(_with_z(req, mid * req.z_hit))
            if _feasible(cand):
                lo, best = mid, cand
            else:
                hi = mid
        return TrajectoryResult(best, 0.0, 0.0, True, True, reason)


def _with_v(req: WindowRequest, v_p: float) -> WindowRequest:
    return WindowRequest(req.t0, req.start, req.t_hit, v_p, req.before, req.after, req.z_hit)


def _with_z(req: WindowRequest, z_hit: float) -> WindowRequest:
    return WindowRequest(req.t0, req.start, req.t_hit, req.v_p, req.before, req.after, z_hit)


# ---------------------------------------------------------------------- thesis profile
@dataclass(frozen=True, slots=True)
class ThesisProfile:
    """The thesis's quadratic/cubic profile (appendix B) for one bounce."""

    v_p: float  # platform velocity at the impact (law, thesis eq. 3.15)
    z_lowest: float  # z2, the deepest point (negative)
    t_half: float  # t_i - t0
    t_full: float  # the symmetric profile's duration
    dt: float  # flight time available (the incoming flight)
    feasible: bool  # t_full <= dt and |z_lowest| <= stroke
    z1: float  # position at the end of the first (downward) acceleration
    v1: float  # velocity there (the fastest downward speed)
    t0: float  # the boundary times of appendix B, impact at 0
    t1: float
    t2: float
    t3: float
    z3: float


def thesis_profile_feasibility(
    z_prev: float,
    z_ref: float,
    e: float,
    a_max: float,
    sigma: float,
    k_sigma: float = 1.0,
    g: float = G,
    stroke: float = 0.1,
) -> ThesisProfile:
    """Appendix B's profile with its sign slip fixed, for a bounce from apex ``z_prev``
    to ``z_ref`` (both above the neutral launch point). Window ``±k_sigma·σ`` (the
    thesis: k = 1, a "2σ" window; physics.md's "4σ" is k = 2).

    Signed throughout (up positive), impact at ``t_i = 0`` at neutral:
    ``t3 = -kσ``, ``z3 = -kσ v_p`` (B.1, B.3); ``t2 = t3 - v_p/a`` and
    ``z2 = z3 - v_p²/(2a)`` (B.4, B.5, the deepest point, at rest). From rest at 0 the
    platform accelerates down and brakes, each for half of ``t2 - t0``:
    ``t2 - t0 = 2 sqrt(|z2|/a)`` (B.8 with |z2|) and ``v_1 = -a (t2 - t0)/2`` (downward:
    B.7 takes it positive while B.6 gives ``2 z2/(t2 - t0) < 0``; with the positive one
    B.10 puts ``z1`` above neutral, the slip), so ``z1 = (t1 - t0) v_1 / 2 = z2/2``.
    The return is the mirror image; the profile fits when its duration is at most the
    incoming flight time ``Δt = 2 sqrt(2 g z_prev)/g`` (the previous profile's second
    half and this one's first half share it).
    """
    v_i = -math.sqrt(2.0 * g * z_prev)
    v_ref = math.sqrt(2.0 * g * z_ref)
    v_p = (v_ref + e * v_i) / (1.0 + e)
    t3 = -k_sigma * sigma
    z3 = t3 * v_p
    t2 = t3 - abs(v_p) / a_max
    z2 = z3 - math.copysign(v_p * v_p / (2.0 * a_max), v_p)
    t0 = t2 - 2.0 * math.sqrt(abs(z2) / a_max)
    t1 = 0.5 * (t0 + t2)
    v1 = math.copysign(a_max * (t2 - t0) / 2.0, z2)  # B.6's sign: 2 z2 / (t2 - t0)
    z1 = 0.5 * (t1 - t0) * v1  # B.10 with the signed v_1: z2 / 2
    t_half = -t0
    dt = 2.0 * math.sqrt(2.0 * g * z_prev) / g
    t_full = 2.0 * t_half
    ok = t_full <= dt and abs(z2) <= stroke
    return ThesisProfile(v_p, z2, t_half, t_full, dt, ok, z1, v1, t0, t1, t2, t3, z3)
