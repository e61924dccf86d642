"""The setpoint guard: every limit of the robot, enforced where a setpoint leaves the station.

Whatever the controller asked, a horizon that reaches the plant satisfies, sample by sample:

- stroke: ``|x| <= sx, |y| <= sy, |z| <= sz`` together; on a robot with a larger
  single-axis range (``stroke_single``), one axis may go that far while the other two stay
  within a tenth of their stroke (the T-Flex: 100 mm along one axis, 50 mm together);
- tilt: the rotation vector's norm ``<= tilt``;
- velocity: ``|p[k] - p[k-1]| / h <= v_max`` per translational axis;
- acceleration: ``|v[k] - v[k-1]| / h <= a_max`` per translational axis,

with ``h`` the setpoint spacing, starting from the last setpoint that left (its pose and
velocity: continuity across horizons is checked too). A violating horizon is not dropped:
it is clipped to the stroke and tilt, then rate-limited (velocity, then acceleration), and
each kind of violation is reported once as a :class:`~app.plant.Fault` of severity
``warning``: the platform keeps moving safely and the operator sees why.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.plant import Fault, FloatArray, PlatformLimits, SetpointHorizon

_SINGLE_AXIS_OTHERS = 0.1  # others within 10 % of their stroke when one uses stroke_single
_TOL = 1e-9  # numerical slack on every limit (m, rad, m/s, m/s^2 scaled by h)


@dataclass(frozen=True, slots=True)
class GuardState:
    """The last setpoint that left the station: its time, pose and translational velocity."""

    t: float
    pose: FloatArray
    velocity: FloatArray

    @staticmethod
    def at_rest(t: float = 0.0, pose: FloatArray | None = None) -> GuardState:
        return GuardState(t, np.zeros(6) if pose is None else pose.copy(), np.zeros(3))


@dataclass(frozen=True, slots=True)
class GuardResult:
    horizon: SetpointHorizon
    state: GuardState
    faults: tuple[Fault, ...]


def _clip_stroke(
    p: FloatArray, limits: PlatformLimits, cols: FloatArray | None = None
) -> FloatArray:
    """Clip translations (n, 3) into the reachable set described in the module docstring;
    ``cols``: the same translations axis by axis (3, n), contiguous for a fast check."""
    if len(p) == 0:
        return p
    # |p| <= s (to the slack) on every axis, from the axis's extremes (NaN fails the check)
    cols = p.T if cols is None else cols
    hi, lo = cols.max(axis=1).tolist(), cols.min(axis=1).tolist()
    if all(
        -(s + _TOL) <= a and b <= s + _TOL for s, a, b in zip(limits.stroke, lo, hi, strict=True)
    ):
        return p  # within the box: nothing to clip
    box = np.asarray(limits.stroke, dtype=float)
    over = np.abs(p) > box + _TOL
    out = p.copy()
    if limits.stroke_single is None:
        return np.clip(out, -box, box)
    single = over.sum(axis=1) == 1
    for k in np.flatnonzero(single):
        axis = int(np.flatnonzero(over[k])[0])
        others = [a for a in range(3) if a != axis]
        if np.all(np.abs(p[k, others]) <= _SINGLE_AXIS_OTHERS * box[others] + _TOL):
            out[k, axis] = np.clip(p[k, axis], -limits.stroke_single, limits.stroke_single)
            continue
        out[k] = np.clip(p[k], -box, box)
    multi = ~single
    out[multi] = np.clip(p[multi], -box, box)
    return out


def _clip_tilt(r: FloatArray, tilt: float, rows: FloatArray | None = None) -> FloatArray:
    """Scale rotation vectors (n, 3) down to the tilt limit; ``rows``: the same axis by
    axis (3, n), contiguous for a fast check."""
    if not (r if rows is None else rows).any():
        return r  # no rotation
    sq = np.einsum("ij,ij->i", r, r)
    if not np.any(sq > tilt * tilt):
        return r  # within the limit: nothing to clip
    norm = np.sqrt(sq)
    scale = np.where(norm > tilt, tilt / np.maximum(norm, 1e-300), 1.0)
    return r * scale[:, None]


class SetpointGuard:
    """Clips and rate-limits setpoint horizons to the robot's :class:`PlatformLimits`."""

    def __init__(self, limits: PlatformLimits, tick: float) -> None:
        if tick <= 0:
            raise ValueError(f"guard: tick must be positive, got {tick}")
        self.limits = limits
        self.tick = tick

    def apply(self, horizon: SetpointHorizon, state: GuardState) -> GuardResult:
        """Enforce the limits on ``horizon``, continuing from ``state``."""
        n = len(horizon)
        if n == 0:
            return GuardResult(horizon, state, ())
        lim = self.limits
        faults: list[Fault] = []
        # the request's pose and times leave as they are unless clipped or limited (a
        # horizon is not changed after it is made): copied only where it changes
        pose = horizon.pose

        trans_in, rot_in = pose[:, :3], pose[:, 3:]
        # the pose axis by axis (6, n): the checks run along contiguous rows
        rows = np.ascontiguousarray(horizon.pose.T)
        cols = rows[:3]
        trans = _clip_stroke(trans_in, lim, cols)
        if trans is not trans_in and np.any(np.abs(trans - trans_in) > _TOL):
            worst = float(np.max(np.abs(pose[:, :3])))
            faults.append(
                Fault(
                    "limit.stroke",
                    f"setpoint reached {worst * 1e3:.1f} mm; stroke is "
                    f"{', '.join(f'{s * 1e3:.0f}' for s in lim.stroke)} mm (x, y, z)",
                    "warning",
                )
            )
        rot = _clip_tilt(rot_in, lim.tilt, rows[3:])
        if rot is not rot_in and np.any(np.abs(rot - rot_in) > _TOL):
            worst = float(np.max(np.linalg.norm(rot_in, axis=1)))
            faults.append(
                Fault(
                    "limit.tilt",
                    f"setpoint tilted {np.degrees(worst):.2f} deg; "
                    f"limit {np.degrees(lim.tilt):.2f} deg",
                    "warning",
                )
            )

        h = np.empty(n)  # setpoint spacing, from the last setpoint that left
        h[0] = horizon.t[0] - state.t
        np.subtract(horizon.t[1:], horizon.t[:-1], out=h[1:])
        # (the later spacings are positive: a horizon's times strictly increase)
        if h[0] <= 0.0:
            h = np.maximum(h, self.tick)  # a horizon that starts in the past: spacing >= tick
        reach = np.full(3, lim.stroke_single) if lim.stroke_single else np.asarray(lim.stroke)
        if trans is not trans_in:
            cols = np.ascontiguousarray(trans.T)
        limited, v_last, v_hit, a_hit, v_in = _rate_limit(
            trans, cols, state.pose[:3], state.velocity, h, lim.velocity, lim.acceleration, reach
        )
        if limited is not trans:
            limited = _clip_stroke(limited, lim)
        if v_hit:
            faults.append(
                Fault(
                    "limit.velocity",
                    f"setpoint speed limited to {lim.velocity:.2f} m/s",
                    "warning",
                )
            )
        if a_hit:
            faults.append(
                Fault(
                    "limit.acceleration",
                    f"setpoint acceleration limited to {lim.acceleration:.1f} m/s^2",
                    "warning",
                )
            )
        if limited is not trans_in or rot is not rot_in:
            pose = pose.copy()  # (``trans_in`` and ``rot_in`` are views of the request's)
            if limited is not trans_in:
                pose[:, :3] = limited
            if rot is not rot_in:
                pose[:, 3:] = rot
        # the rotational rates as requested, the translational ones of what leaves
        twist = horizon.twist.copy() if len(horizon.twist) else np.zeros((n, 6))
        if limited is trans and v_in is not None:
            twist[:, :3] = v_in.T  # the request's own rates: nothing was limited
        else:
            twist[:, :3] = _rates(limited, state.pose[:3], h)
        out = SetpointHorizon(horizon.t, pose, twist)
        new_state = GuardState(float(horizon.t[-1]), pose[-1].copy(), v_last)
        return GuardResult(out, new_state, tuple(faults))

    def ramp_to_neutral(self, state: GuardState, speed: float = 0.05) -> SetpointHorizon:
        """A slow straight ramp from the last setpoint to neutral (stop, lost ball, fault)."""
        dist = float(np.linalg.norm(state.pose))
        steps = max(1, int(np.ceil(dist / (min(speed, self.limits.velocity) * self.tick))))
        s = np.linspace(0.0, 1.0, steps + 1)[1:]
        smooth = s * s * (3.0 - 2.0 * s)  # zero velocity at both ends
        pose = state.pose[None, :] * (1.0 - smooth[:, None])
        t = state.t + self.tick * np.arange(1, steps + 1, dtype=np.float64)
        return SetpointHorizon(t, pose)


def _rates(p: FloatArray, p0: FloatArray, h: FloatArray) -> FloatArray:
    """Finite-difference rates ``(p[k] - p[k-1]) / h[k]``, ``p[-1] = p0``."""
    v = np.empty_like(p)
    v[0] = p[0] - p0
    np.subtract(p[1:], p[:-1], out=v[1:])
    v /= h[:, None]
    return v


def _within(
    cols: FloatArray, p0: FloatArray, v0: FloatArray, h: FloatArray, v_max: float, a_max: float
) -> tuple[int, FloatArray]:
    """Index of the first sample of the translations ``cols`` (3, m: axis by axis) that
    breaks the velocity or acceleration limit (or -1), and their rates (3, m):
    ``|v[k]| > v_max`` or ``|v[k] - v[k-1]| > a_max h[k]`` on any axis, with
    ``v[k] = (p[k] - p[k-1]) / h[k]``, ``p[-1] = p0``, ``v[-1] = v0``; each to the slack.
    An axis that stays at zero, starting there at rest (x and y of 1D bouncing), has zero
    rates and breaks no limit: only the others are differenced, each on its own row."""
    v = np.zeros_like(cols)
    dv_max = a_max * h
    dv_max += _TOL
    v_lim = v_max + _TOL
    within = True
    moving: list[bool] = np.asarray(cols.any(axis=1)).tolist()  # (NaN counts as moving)
    for axis, (moves, x0, w0) in enumerate(zip(moving, p0.tolist(), v0.tolist(), strict=True)):
        if not (moves or x0 != 0.0 or w0 != 0.0):
            continue
        row, rate = cols[axis], v[axis]
        rate[0] = row[0] - x0
        np.subtract(row[1:], row[:-1], out=rate[1:])
        rate /= h
        dv = np.empty_like(rate)
        dv[0] = rate[0] - w0
        np.subtract(rate[1:], rate[:-1], out=dv[1:])
        np.abs(dv, out=dv)
        # the largest speed against its limit (NaN compares False either way)
        within = within and not (np.abs(rate).max() > v_lim or (dv > dv_max).any())
    if within:
        return -1, v
    dv = np.empty_like(v)  # a violation (rare): locate its first sample on all axes
    dv[:, 0] = v[:, 0] - v0
    np.subtract(v[:, 1:], v[:, :-1], out=dv[:, 1:])
    np.abs(dv, out=dv)
    over = np.abs(v) > v_lim
    over |= dv > dv_max
    return int(np.argmax(over.any(axis=0))), v


def _rate_limit(
    p: FloatArray,
    cols: FloatArray,
    p0: FloatArray,
    v0: FloatArray,
    h: FloatArray,
    v_max: float,
    a_max: float,
    reach: FloatArray,
) -> tuple[FloatArray, FloatArray, bool, bool, FloatArray | None]:
    """Sequential velocity and acceleration limiter; returns the limited positions.

    Besides ``|v| <= v_max`` and ``|dv| <= a_max h``, the speed towards a stroke end is
    bounded by ``sqrt(2 a_max d)`` (``d`` the distance left), so braking in time keeps the
    limited path inside the stroke. Samples before the first violation pass untouched, and
    once the limited path has rejoined the request the rest is checked in one go. The
    last element: the rates of ``p`` (3, n) when nothing was limited (``p`` itself
    returned). ``cols``: ``p`` axis by axis (3, n).
    """
    first, v_req_all = _within(cols, p0, v0, h, v_max, a_max)
    if first < 0:
        return p, v_req_all[:, -1].copy(), False, False, v_req_all
    out = p.copy()
    pos = (p[first - 1] if first > 0 else p0).astype(float).copy()
    vel = ((pos - (p[first - 2] if first > 1 else p0)) / h[first - 1] if first > 0 else v0).copy()
    v_hit = a_hit = False
    for k in range(first, p.shape[0]):
        hk = h[k]
        v_req = (p[k] - pos) / hk
        v = v_req
        if np.any(np.abs(v) > v_max + _TOL):
            v_hit = True
            v = np.clip(v, -v_max, v_max)
        v_up = np.sqrt(2.0 * a_max * np.maximum(reach - pos, 0.0))
        v_dn = -np.sqrt(2.0 * a_max * np.maximum(reach + pos, 0.0))
        v = np.clip(v, v_dn, v_up)
        dv = v - vel
        if np.any(np.abs(dv) > a_max * hk + _TOL):
            a_hit = True
            v = vel + np.clip(dv, -a_max * hk, a_max * hk)
        pos = pos + v * hk
        vel = v
        out[k] = pos
        if k + 1 < p.shape[0] and np.allclose(v, v_req, rtol=0, atol=1e-12):
            rest, _v = _within(p[k + 1 :].T, pos, vel, h[k + 1 :], v_max, a_max)
            if rest < 0:  # back on the requested path: the rest is within the limits
                v_end = (p[-1] - (p[-2] if p.shape[0] - k > 2 else pos)) / h[-1]
                return out, v_end, v_hit, a_hit, None
    return out, vel, v_hit, a_hit, None
