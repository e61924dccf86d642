"""The setpoint guard: every limit of the robot, enforced where a setpoint leaves the station.

Whatever the controller asked (NaN and inf included), every horizon that reaches the plant
satisfies, sample by sample and continuously from the last setpoint that left (its time,
pose and rates, :class:`GuardState`):

- finite values, times strictly after the last setpoint that left;
- stroke: ``|x| <= sx, |y| <= sy, |z| <= sz`` together; on a robot with a larger
  single-axis range (``stroke_single``), one axis may go that far while the other two stay
  within a tenth of their stroke (the T-Flex: 100 mm along one axis, 50 mm together);
- tilt: the rotation vector's norm ``<= tilt``;
- rates, per axis: ``|v[k]| <= v_max`` and ``|v[k] - v[k-1]| <= a_max h[k]`` with
  ``v[k] = (p[k] - p[k-1]) / h[k]`` and ``h`` the setpoint spacing (translations against
  ``velocity``/``acceleration``, rotation-vector components against
  ``angular_velocity``/``angular_acceleration``);
- the horizon ends at rest (``|v| <= a_max tick``), so that the plant holding the last pose
  after it breaks no limit either: a horizon that ends moving gets a braking tail.

A request that meets all of this leaves unchanged. One that does not is limited from its
first offending sample on by a sequential limiter that keeps an invariant: the platform
can always brake to rest inside the stroke and the tilt at ``a_max``. The stopping
distance of an axis at speed ``v`` is at most ``v^2 / (2 a_max)`` whatever the spacing, so
the invariant is: for every axis, the pose and the pose plus that distance in the
direction of motion both lie inside the bounds of one stroke set (the box, or one axis's
single-axis set with the others within their tenth); for the tilt,
``sum_i max(r_i^2, e_i^2) <= tilt^2`` with ``e`` the rotation vector's stopping point.
Braking at ``a_max`` from a state in the invariant stays in it, so a limited path never
has to stop faster than ``a_max`` (the old clip-after-limit did, at up to 667 m/s^2). A
single-axis excursion is entered only when the others are already inside their tenth with
room to stop there, and a sideways move at the end of one waits until the axis is back
inside the box. Each kind of violation is reported once per horizon as a
:class:`~app.plant.Fault` of severity ``warning``; a non-finite request is replaced by a
ramp to neutral and reported as an ``error``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from app.plant import Fault, FloatArray, PlatformLimits, SetpointHorizon

SINGLE_AXIS_OTHERS = 0.1
"""The other axes stay within this fraction of their stroke when one uses stroke_single."""
_TOL = 1e-9  # numerical slack on every limit (m, rad, m/s, rad/s; m/s^2 scaled by h)
_TAIL_MAX = 100_000  # samples of a braking tail at the most (one is ~0.1 s at the limits)
_BISECT = 24  # halvings of the tilt step search (6e-8 of a step)


@dataclass(frozen=True, slots=True)
class GuardState:
    """The last setpoint that left the station: its time, pose (6) and rates (6:
    translational m/s, rotation-vector rad/s)."""

    t: float
    pose: FloatArray
    velocity: FloatArray

    def __post_init__(self) -> None:
        v = np.asarray(self.velocity, dtype=np.float64)
        if v.shape == (3,):  # translational rates only: the rotation at rest
            v = np.concatenate([v, np.zeros(3)])
        if v.shape != (6,) or np.shape(self.pose) != (6,):
            raise ValueError(f"guard state: pose {np.shape(self.pose)}, velocity {v.shape}")
        object.__setattr__(self, "velocity", v)

    @staticmethod
    def at_rest(t: float = 0.0, pose: FloatArray | None = None) -> GuardState:
        return GuardState(t, np.zeros(6) if pose is None else pose.copy(), np.zeros(6))


@dataclass(frozen=True, slots=True)
class GuardResult:
    horizon: SetpointHorizon
    state: GuardState
    faults: tuple[Fault, ...]


@dataclass(frozen=True, slots=True)
class _Axes:
    """The limits as per-axis rows (6): rate, acceleration; the stroke sets as bounds."""

    v_max: FloatArray
    a_max: FloatArray
    boxes: tuple[tuple[float, float, float], ...]
    """The translational stroke sets, each as per-axis bounds: the box, then one
    single-axis set per axis (where the robot has ``stroke_single``)."""
    tilt: float

    def bounds(self, axes: tuple[int, ...]) -> FloatArray:
        """The stroke sets' bounds of some translational axes, with the slack, shaped
        (sets, axes, 1) for comparing with rows of samples."""
        return _bounds(self.boxes, axes)

    @staticmethod
    def of(lim: PlatformLimits) -> _Axes:
        box = tuple(float(s) for s in lim.stroke)
        boxes = [(box[0], box[1], box[2])]
        if lim.stroke_single is not None and lim.stroke_single > max(box):
            for axis in range(3):
                b = [SINGLE_AXIS_OTHERS * s for s in box]
                b[axis] = float(lim.stroke_single)
                boxes.append((b[0], b[1], b[2]))
        lin, ang = (
            (lim.velocity, lim.acceleration),
            (lim.angular_velocity, lim.angular_acceleration),
        )
        return _Axes(
            np.array([lin[0]] * 3 + [ang[0]] * 3, dtype=np.float64),
            np.array([lin[1]] * 3 + [ang[1]] * 3, dtype=np.float64),
            tuple(boxes),
            float(lim.tilt),
        )


@functools.lru_cache(maxsize=64)
def _bounds(boxes: tuple[tuple[float, float, float], ...], axes: tuple[int, ...]) -> FloatArray:
    b = np.asarray(boxes)[:, list(axes)][:, :, None] + _TOL
    b.setflags(write=False)
    return b


class SetpointGuard:
    """Limits setpoint horizons to the robot's :class:`PlatformLimits` (module docstring)."""

    def __init__(self, limits: PlatformLimits, tick: float) -> None:
        if not tick > 0:
            raise ValueError(f"guard: tick must be positive, got {tick}")
        self.limits = limits
        self.tick = tick
        self._axes = _Axes.of(limits)

    def apply(self, horizon: SetpointHorizon, state: GuardState) -> GuardResult:
        """Enforce the limits on ``horizon``, continuing from ``state`` (the guard's own
        last output, or the platform at rest)."""
        if len(horizon) == 0:
            return GuardResult(horizon, state, ())
        if not _finite(horizon):
            fault = Fault(
                "guard.nonfinite",
                "the controller asked for a non-finite setpoint (NaN or inf); "
                "the platform ramps to neutral",
                "error",
            )
            ramp = self.ramp_to_neutral(state)
            return GuardResult(ramp, _end_state(ramp, state), (fault,))
        faults: list[Fault] = []
        keep = horizon.t > state.t + _TOL
        if not keep.all():
            faults.append(
                Fault(
                    "guard.past",
                    f"{int((~keep).sum())} setpoints at or before the last one sent "
                    f"(t = {state.t:.4f} s) dropped",
                    "warning",
                )
            )
            horizon = _rows(horizon, keep)
            if len(horizon) == 0:
                return GuardResult(horizon, state, tuple(faults))
        out, kinds = self._limit(horizon, state)
        faults.extend(_describe(kinds, horizon, self.limits))
        return GuardResult(out, _end_state(out, state), tuple(faults))

    def _limit(
        self, horizon: SetpointHorizon, state: GuardState
    ) -> tuple[SetpointHorizon, set[str]]:
        """The request unchanged when it is within every limit, else limited from its first
        offending sample on; and the kinds of limit it broke."""
        ax = self._axes
        t, pose = horizon.t, horizon.pose
        h = differences(t, state.t)
        # only the axes that move are differenced (x and y of 1D bouncing stay at zero)
        cols = np.ascontiguousarray(pose.T)
        axes = _moving_axes(cols, state)
        rows = cols[axes]
        v_rows = differences(rows, state.pose[axes])
        v_rows /= h
        bad, kinds = _offending(rows, v_rows, axes, state.velocity, h, ax, self.tick)
        rates = np.zeros((len(t), 6))
        rates[:, axes] = v_rows.T
        twist = horizon.twist.copy() if len(horizon.twist) else np.zeros((len(t), 6))
        twist[:, :3] = rates[:, :3]  # translational rates of what leaves
        if bad < 0:
            return SetpointHorizon(t, pose, twist), kinds
        # samples before the first offending one pass untouched: the state there is safe
        x = (pose[bad - 1] if bad > 0 else state.pose).tolist()
        w = (rates[bad - 1] if bad > 0 else state.velocity).tolist()
        lim_pose = [pose[k] for k in range(bad)]
        for k in range(bad, len(t)):
            w = _step(x, w, pose[k].tolist(), float(h[k]), ax)
            x = [xi + wi * float(h[k]) for xi, wi in zip(x, w, strict=True)]
            lim_pose.append(np.array(x))
        tail = _braking_tail(x, w, pose[-1].tolist(), self.tick, ax)
        t_out = (
            t if not tail else np.concatenate([t, t[-1] + self.tick * np.arange(1, len(tail) + 1)])
        )
        if tail:
            kinds.add("braking")
        new_pose = np.array(lim_pose + tail)
        new_twist = np.zeros((len(t_out), 6))
        new_twist[: len(t)] = twist
        new_twist[:, :3] = _rates(new_pose, state.pose, np.diff(t_out, prepend=state.t))[:, :3]
        rot_changed = not np.array_equal(new_pose[: len(t), 3:], pose[:, 3:]) or tail
        if rot_changed:
            new_twist[:, 3:] = _rates(new_pose, state.pose, np.diff(t_out, prepend=state.t))[:, 3:]
        return SetpointHorizon(t_out, new_pose, new_twist), kinds

    def ramp_to_neutral(self, state: GuardState, speed: float = 0.05) -> SetpointHorizon:
        """A slow ramp from the last setpoint to neutral (stop, lost ball, fault): a
        smoothstep at ``speed`` from a platform at rest, limited like any request (a
        moving platform first brakes at the limits) and ending at rest at neutral."""
        pose0 = state.pose if np.isfinite(state.pose).all() else np.zeros(6)
        dist = float(np.linalg.norm(pose0))
        steps = max(1, int(np.ceil(dist / (min(speed, self.limits.velocity) * self.tick))))
        s = np.linspace(0.0, 1.0, steps + 1)[1:]
        smooth = s * s * (3.0 - 2.0 * s)  # zero velocity at both ends
        pose = pose0[None, :] * (1.0 - smooth[:, None])
        t = state.t + self.tick * np.arange(1, steps + 1, dtype=np.float64)
        start = state if np.isfinite(state.velocity).all() else GuardState.at_rest(state.t, pose0)
        out, _kinds = self._limit(SetpointHorizon(t, pose), start)
        return out


def state_before(horizon: SetpointHorizon, t0: float, before: GuardState) -> GuardState:
    """The last setpoint of the guarded ``horizon`` before ``t0`` (half a tick of slack
    is the caller's), with its rates ``(p[k] - p[k-1]) / h[k]``: where a horizon that
    replaces the setpoints from ``t0`` on continues. ``before``: the state the horizon
    started from (where ``t0`` is before its first setpoint)."""
    k = int(horizon.t.searchsorted(t0)) - 1
    if k < 0:
        return before
    p_prev = horizon.pose[k - 1] if k > 0 else before.pose
    t_prev = float(horizon.t[k - 1]) if k > 0 else before.t
    rate = (horizon.pose[k] - p_prev) / (float(horizon.t[k]) - t_prev)
    if k == len(horizon) - 1:
        rate = np.zeros(6)  # after its last setpoint the plant holds the pose (at rest)
    return GuardState(float(horizon.t[k]), horizon.pose[k].copy(), rate)


# --------------------------------------------------------------------- the checks


def _finite(h: SetpointHorizon) -> bool:
    return bool(np.isfinite(h.t).all() and np.isfinite(h.pose).all() and np.isfinite(h.twist).all())


def _rows(h: SetpointHorizon, keep: np.ndarray) -> SetpointHorizon:
    tw = h.twist[keep] if len(h.twist) else h.twist
    return SetpointHorizon(h.t[keep], h.pose[keep], tw)


def _rates(pose: FloatArray, p0: FloatArray, h: FloatArray) -> FloatArray:
    """Finite-difference rates ``(p[k] - p[k-1]) / h[k]``, ``p[-1] = p0`` (n, 6)."""
    v = np.diff(pose, axis=0, prepend=p0[None, :])
    v /= h[:, None]
    return v


def differences(x: FloatArray, before: FloatArray | float) -> FloatArray:
    """``x[..., k] - x[..., k-1]`` along the last axis, ``x[..., -1] = before`` (as
    ``np.diff(x, prepend=before)``, the same bits, without the joined copy)."""
    out = np.empty_like(x)
    np.subtract(
        x[..., :1], np.asarray(before)[..., None] if np.ndim(before) else before, out=out[..., :1]
    )
    np.subtract(x[..., 1:], x[..., :-1], out=out[..., 1:])
    return out


def _moving_axes(cols: FloatArray, state: GuardState) -> list[int]:
    """The axes a horizon (axis by axis, (6, n)) moves, or that move at its start; the
    others stay at rest at zero and break no limit."""
    asked: list[bool] = np.asarray(cols.any(axis=1)).tolist()
    p0, v0 = state.pose.tolist(), state.velocity.tolist()
    return [i for i in range(6) if asked[i] or p0[i] != 0.0 or v0[i] != 0.0]


def _offending(
    rows: FloatArray,
    v: FloatArray,
    axes: list[int],
    v0: FloatArray,
    h: FloatArray,
    ax: _Axes,
    tick: float,
) -> tuple[int, set[str]]:
    """The first sample that breaks a limit or leaves the invariant (or -1), and the
    kinds of limit the request breaks (stroke, tilt, velocity, acceleration, ...).
    ``rows``, ``v``: the moving ``axes``' poses and rates, axis by axis (m, n)."""
    n = rows.shape[1]
    if not axes:
        return -1, set()
    v_max, a_max = ax.v_max[axes][:, None], ax.a_max[axes][:, None]
    speed = np.abs(v)
    over_v = speed > v_max + _TOL
    dv = np.abs(differences(v, v0[axes]))
    over_a = dv > a_max * h + _TOL
    stop = rows + v * speed * (0.5 / a_max)  # where each axis stops braking at a_max
    # (finite: a non-finite request never gets here; a_max = inf stops at once)
    lin = [i for i, a in enumerate(axes) if a < 3]
    rot = [i for i, a in enumerate(axes) if a >= 3]
    in_set = np.ones(n, dtype=bool)
    safe = np.ones(n, dtype=bool)
    if lin:
        p = np.abs(rows[lin])
        reach = np.maximum(p, np.abs(stop[lin]))
        bounds = ax.bounds(tuple(axes[i] for i in lin))
        safe = np.asarray((reach[None] <= bounds).all(axis=1).any(axis=0))
    over_tilt = np.zeros(n, dtype=bool)
    if rot:
        tilt2 = (ax.tilt + _TOL) ** 2
        r2 = rows[rot] ** 2
        over_tilt = r2.sum(axis=0) > tilt2
        safe &= np.maximum(r2, stop[rot] ** 2).sum(axis=0) <= tilt2
    moving_at_end = bool((speed[:, -1] > a_max[:, 0] * tick + _TOL).any())
    bad = over_v.any(axis=0) | over_a.any(axis=0) | ~safe
    if not moving_at_end and not bad.any():
        return -1, set()  # the common case: within every limit
    if lin:
        in_set = np.asarray((p[None] <= bounds).all(axis=1).any(axis=0))
    kinds = {
        name
        for name, hit in (
            ("stroke", not in_set.all()),
            ("tilt", bool(over_tilt.any())),
            ("velocity", bool(over_v[lin].any())),
            ("acceleration", bool(over_a[lin].any())),
            ("angular_velocity", bool(over_v[rot].any())),
            ("angular_acceleration", bool(over_a[rot].any())),
            ("braking", moving_at_end or bool((in_set & ~over_tilt & ~safe).any())),
        )
        if hit
    }
    first = int(np.argmax(bad)) if bad.any() else (n - 1 if moving_at_end else -1)
    return first, kinds


def _describe(kinds: set[str], horizon: SetpointHorizon, lim: PlatformLimits) -> list[Fault]:
    """One warning per kind of limit the request broke."""
    if not kinds:
        return []
    worst_mm = float(np.max(np.abs(horizon.pose[:, :3]))) * 1e3
    worst_deg = math.degrees(float(np.max(np.linalg.norm(horizon.pose[:, 3:], axis=1))))
    stroke = ", ".join(f"{s * 1e3:.0f}" for s in lim.stroke)
    single = f" ({lim.stroke_single * 1e3:.0f} along one axis)" if lim.stroke_single else ""
    text = {
        "stroke": f"setpoint reached {worst_mm:.1f} mm; stroke is {stroke} mm (x, y, z){single}",
        "tilt": f"setpoint tilted {worst_deg:.2f} deg; limit {math.degrees(lim.tilt):.2f} deg",
        "velocity": f"setpoint speed limited to {lim.velocity:.2f} m/s",
        "acceleration": f"setpoint acceleration limited to {lim.acceleration:.1f} m/s^2",
        "angular_velocity": f"setpoint rotation rate limited to {lim.angular_velocity:.2f} rad/s",
        "angular_acceleration": (
            f"setpoint rotational acceleration limited to {lim.angular_acceleration:.0f} rad/s^2"
        ),
        "braking": "setpoints braked early: the request could not stop within the stroke "
        "and tilt at the acceleration limit",
    }
    order = list(text)
    return [Fault(f"limit.{k}", text[k], "warning") for k in sorted(kinds, key=order.index)]


def _end_state(out: SetpointHorizon, before: GuardState) -> GuardState:
    if len(out) == 0:
        return before
    k = len(out) - 1
    p_prev = out.pose[k - 1] if k > 0 else before.pose
    t_prev = float(out.t[k - 1]) if k > 0 else before.t
    rate = (out.pose[k] - p_prev) / (float(out.t[k]) - t_prev)
    return GuardState(float(out.t[k]), out.pose[k].copy(), rate)


# --------------------------------------------------------------------- the limiter


def _toward(d: float, h: float, a: float) -> float:
    """The largest speed towards a point ``d`` ahead (d >= 0) after which the axis can
    still stop there: ``v h + v^2 / (2a) = d``, so ``v = 2d / (h + sqrt(h^2 + 2d/a))``."""
    return 2.0 * d / (h + math.sqrt(h * h + 2.0 * d / a))


def _within(bound: float, x: float, h: float, a: float) -> tuple[float, float]:
    """The speeds after which the axis can stop inside ``[-bound, bound]``."""
    hi = _toward(bound - x, h, a) if x <= bound else (bound - x) / h
    lo = -_toward(bound + x, h, a) if x >= -bound else (-bound - x) / h
    return lo, hi


def _meet(lo: float, hi: float, lo2: float, hi2: float) -> tuple[float, float] | None:
    """The intersection of two intervals, or None."""
    a, b = max(lo, lo2), min(hi, hi2)
    return (a, b) if a <= b else None


def _accel_box(w: float, h: float, v_max: float, a_max: float) -> tuple[float, float]:
    """Speeds reachable from ``w`` within the acceleration limit, inside ``+-v_max``
    where they reach it (else the one nearest to it: braking at the limit)."""
    lo, hi = w - a_max * h, w + a_max * h
    both = _meet(lo, hi, -v_max, v_max)
    if both is not None:
        return both
    edge = lo if lo > v_max else hi
    return edge, edge


def _step(x: list[float], w: list[float], r: list[float], h: float, ax: _Axes) -> list[float]:
    """The rates of the next sample: the request's where they keep every limit and the
    invariant, else the nearest that do, approaching the request with braking."""
    v_max, a_max = ax.v_max.tolist(), ax.a_max.tolist()
    acc = [_accel_box(w[i], h, v_max[i], a_max[i]) for i in range(6)]
    want = [(r[i] - x[i]) / h for i in range(6)]
    trans = _translation(x, acc, want, h, a_max, ax.boxes)
    if trans is None or trans != want[:3]:
        gentle = [_braked(want[i], r[i] - x[i], h, a_max[i]) for i in range(3)]
        trans = _translation(x, acc, gentle, h, a_max, ax.boxes)
    if trans is None:  # unreachable from a state in the invariant; brake
        trans = [min(max(0.0, acc[i][0]), acc[i][1]) for i in range(3)]
    if not any(x[3:]) and not any(w[3:]) and not any(r[3:]):
        return [*trans, 0.0, 0.0, 0.0]  # no rotation asked, none under way
    norm = math.sqrt(r[3] * r[3] + r[4] * r[4] + r[5] * r[5])
    goal = r[3:] if norm <= ax.tilt else [ri * ax.tilt / norm for ri in r[3:]]
    rot = _rotation(x[3:], acc[3:], want[3:], goal, h, a_max[3:], ax.tilt)
    return trans + rot


def _braked(want: float, d: float, h: float, a: float) -> float:
    """``want`` towards a point ``d`` away, no faster than one can stop there."""
    if d > 0.0 and want > 0.0:
        return min(want, _toward(d, h, a))
    if d < 0.0 and want < 0.0:
        return max(want, -_toward(-d, h, a))
    return want


def _translation(
    x: list[float],
    acc: list[tuple[float, float]],
    want: list[float],
    h: float,
    a_max: list[float],
    boxes: tuple[tuple[float, float, float], ...],
) -> list[float] | None:
    """The translational rates nearest to ``want`` that keep the acceleration limit and
    leave the platform able to stop inside one stroke set; None if no set allows it."""
    best: list[float] | None = None
    cost = math.inf
    for bounds in boxes:
        v = []
        for i in range(3):
            span = _meet(*acc[i], *_within(bounds[i] + _TOL, x[i], h, a_max[i]))
            if span is None:
                break
            v.append(min(max(want[i], span[0]), span[1]))
        else:
            c = sum((v[i] - want[i]) ** 2 for i in range(3))
            if c < cost:
                best, cost = v, c
                if c == 0.0:
                    break
    return best


def _rotation(
    x: list[float],
    acc: list[tuple[float, float]],
    want: list[float],
    r: list[float],
    h: float,
    a_max: list[float],
    tilt: float,
) -> list[float]:
    """Rotation-vector rates: the request's (``want``) if they keep the limits and the
    tilt invariant, else the largest step from braking towards ``r`` (the request inside
    the tilt limit) that does."""

    def clip(v: list[float]) -> list[float]:
        return [min(max(v[i], acc[i][0]), acc[i][1]) for i in range(3)]

    def safe(v: list[float]) -> bool:
        total = 0.0
        for i in range(3):
            p = x[i] + v[i] * h
            e = p + v[i] * abs(v[i]) * (0.5 / a_max[i])
            total += max(p * p, e * e)
        return total <= (tilt + _TOL) ** 2

    exact = clip(want)
    if exact == want and safe(exact):
        return exact
    goal = clip([_braked((r[i] - x[i]) / h, r[i] - x[i], h, a_max[i]) for i in range(3)])
    if safe(goal):
        return goal
    brake = clip([0.0, 0.0, 0.0])
    lo, hi = 0.0, 1.0
    for _ in range(_BISECT):
        mid = 0.5 * (lo + hi)
        if safe([brake[i] + mid * (goal[i] - brake[i]) for i in range(3)]):
            lo = mid
        else:
            hi = mid
    return [brake[i] + lo * (goal[i] - brake[i]) for i in range(3)]


def _braking_tail(
    x: list[float], w: list[float], r: list[float], tick: float, ax: _Axes
) -> list[FloatArray]:
    """Samples a tick apart after a horizon that ends moving, limited towards its last
    requested pose, until every axis can stop within one tick (then holding is safe)."""
    a_max = ax.a_max.tolist()
    tail: list[FloatArray] = []
    while any(abs(w[i]) > a_max[i] * tick + _TOL for i in range(6)) and len(tail) < _TAIL_MAX:
        w = _step(x, w, r, tick, ax)
        x = [xi + wi * tick for xi, wi in zip(x, w, strict=True)]
        tail.append(np.array(x))
    return tail
