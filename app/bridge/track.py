"""Setpoint bookkeeping shared by the bridge's two ends (pure: no clock, no I/O).

:class:`SetpointTrack` keeps setpoints under the plant contract's rule (app.plant): a
horizon replaces every setpoint at or after its first time; between setpoints the pose
is interpolated linearly; after the last one the last pose holds. The station's client
streams windows of it to the target; the target evaluates it to know the pose it is
commanding (the start of a ramp to neutral). :func:`neutral_ramp` is that ramp.
"""

from __future__ import annotations

import math

import numpy as np

from app.plant import FloatArray, PlatformLimits, SetpointHorizon


class SetpointTrack:
    """Time-tagged poses (and twists where known) on the plant's clock.

    ``capacity`` bounds the stored points (the oldest go first); callers prune the past
    with :meth:`prune` so that only the plan ahead is kept.
    """

    def __init__(self, capacity: int = 20_000) -> None:
        if capacity < 2:
            raise ValueError(f"setpoint track capacity {capacity}, at least 2")
        self.capacity = capacity
        self.t: FloatArray = np.zeros(0)
        self.pose: FloatArray = np.zeros((0, 6))
        self.twist: FloatArray = np.zeros((0, 6))
        self.twist_known = np.zeros(0, dtype=bool)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def clear(self) -> None:
        self.__init__(self.capacity)  # type: ignore[misc]

    def replace(self, h: SetpointHorizon) -> None:
        """Replace every setpoint at or after ``h.t[0]`` by ``h`` (app.plant rule)."""
        if len(h) == 0:
            return
        i = int(np.searchsorted(self.t, h.t[0], side="left"))
        known = len(h.twist) == len(h)
        tw = h.twist if known else np.zeros((len(h), 6))
        self.t = np.concatenate([self.t[:i], h.t])
        self.pose = np.concatenate([self.pose[:i], h.pose])
        self.twist = np.concatenate([self.twist[:i], tw])
        self.twist_known = np.concatenate([self.twist_known[:i], np.full(len(h), known)])
        if len(self) > self.capacity:
            self._drop(len(self) - self.capacity)

    def _drop(self, k: int) -> None:
        self.t, self.pose = self.t[k:], self.pose[k:]
        self.twist, self.twist_known = self.twist[k:], self.twist_known[k:]

    def prune(self, before: float) -> None:
        """Forget points before ``before`` except the last one (needed to interpolate)."""
        k = int(np.searchsorted(self.t, before, side="right")) - 1
        if k > 0:
            self._drop(k)

    def at(self, t: float, default: FloatArray | None = None) -> FloatArray:
        """The pose at ``t``: linear between points, the first before the first, the last
        after the last; ``default`` (or zeros: neutral) when the track is empty."""
        n = len(self)
        if n == 0:
            return np.zeros(6) if default is None else default.copy()
        j = int(np.searchsorted(self.t, t, side="right"))
        if j == 0:
            return self.pose[0].copy()
        if j == n:
            return self.pose[-1].copy()
        t0, t1 = self.t[j - 1], self.t[j]
        a = (t - t0) / (t1 - t0)
        return np.asarray((1.0 - a) * self.pose[j - 1] + a * self.pose[j], dtype=np.float64)

    def twist_at(self, t: float) -> FloatArray | None:
        """The twist at ``t`` (linear like the pose) if known at both neighbours."""
        n = len(self)
        if n == 0:
            return np.zeros(6)
        j = int(np.searchsorted(self.t, t, side="right"))
        if j in (0, n):
            return np.zeros(6)  # before the first or after the last point the pose holds
        if not (self.twist_known[j - 1] and self.twist_known[j]):
            return None
        t0, t1 = self.t[j - 1], self.t[j]
        a = (t - t0) / (t1 - t0)
        return np.asarray((1.0 - a) * self.twist[j - 1] + a * self.twist[j], dtype=np.float64)

    def window(self, t_from: float, max_points: int, t_to: float = math.inf) -> SetpointHorizon:
        """The track from ``t_from`` on, as a horizon that reproduces it exactly under
        linear interpolation: first point ``(t_from, at(t_from))``, then the stored
        points after ``t_from`` and before ``t_to``, at most ``max_points`` in all.
        Twists are included only if known for every point."""
        rows = self.window_rows(t_from, max_points, t_to)
        if rows.shape[1] == 13:
            return SetpointHorizon(rows[:, 0], rows[:, 1:7], rows[:, 7:13])
        return SetpointHorizon(rows[:, 0], rows[:, 1:7])

    def window_rows(self, t_from: float, max_points: int, t_to: float = math.inf) -> FloatArray:
        """:meth:`window` packed as rows ``[t, pose(6)]`` or ``[t, pose(6), twist(6)]``."""
        if len(self) == 0:
            row = np.zeros((1, 7))
            row[0, 0] = t_from
            return row
        i = int(np.searchsorted(self.t, t_from, side="right"))
        j = min(int(np.searchsorted(self.t, t_to, side="left")), i + max_points - 1)
        known = bool(np.all(self.twist_known[max(i - 1, 0) : max(j, i + 1)]))
        return window_rows(
            self.t, self.pose, self.twist if known else None, t_from, max_points, t_to
        )


def window_rows(
    t: FloatArray,
    pose: FloatArray,
    twist: FloatArray | None,
    t_from: float,
    max_points: int,
    t_to: float = math.inf,
) -> FloatArray:
    """Setpoints ``(t, pose[, twist])`` from ``t_from`` on, as rows ``[t, pose(6)
    [, twist(6)]]``: first ``t_from`` with the linearly interpolated pose (held before
    the first and after the last point, where the twist is zero), then the points after
    ``t_from`` and before ``t_to``; at most ``max_points`` rows (>= 1)."""
    if max_points < 1:
        raise ValueError(f"window of {max_points} points")
    n = t.shape[0]
    i = int(np.searchsorted(t, t_from, side="right"))
    j = max(i, min(int(np.searchsorted(t, t_to, side="left")), i + max_points - 1))
    cols = 7 if twist is None else 13
    rows = np.empty((1 + j - i, cols))
    rows[0, 0] = t_from
    if 0 < i < n:
        a = (t_from - t[i - 1]) / (t[i] - t[i - 1])
        rows[0, 1:7] = (1.0 - a) * pose[i - 1] + a * pose[i]
        if twist is not None:
            rows[0, 7:13] = (1.0 - a) * twist[i - 1] + a * twist[i]
    else:
        rows[0, 1:7] = pose[0] if i == 0 else pose[-1]
        if twist is not None:
            rows[0, 7:13] = 0.0
    rows[1:, 0] = t[i:j]
    rows[1:, 1:7] = pose[i:j]
    if twist is not None:
        rows[1:, 7:13] = twist[i:j]
    return rows


def ramp_duration(
    pose0: FloatArray, limits: PlatformLimits, fraction: float, t_min: float
) -> float:
    """Duration of a cosine blend to neutral that keeps speed and acceleration below
    ``fraction`` of the limits.

    For :math:`s(\\tau) = (1 - \\cos(\\pi \\tau / T))/2` over a distance :math:`d`:
    peak speed :math:`\\pi d / (2T)` and peak acceleration :math:`\\pi^2 d / (2T^2)`
    (derived). Rotations count as the arc at 0.1 m lever (the platform's corner
    radius order of magnitude; the limits carry no angular rate).
    """
    d = max(float(np.max(np.abs(pose0[:3]))), 0.1 * float(np.linalg.norm(pose0[3:])))
    v = max(fraction * limits.velocity, 1e-6)
    a = max(fraction * limits.acceleration, 1e-6)
    return max(t_min, math.pi * d / (2.0 * v), math.pi * math.sqrt(d / (2.0 * a)))


def neutral_ramp(
    t0: float,
    pose0: FloatArray,
    tick: float,
    limits: PlatformLimits,
    fraction: float = 0.25,
    t_min: float = 0.3,
) -> SetpointHorizon:
    """A smooth setpoint ramp from ``pose0`` at ``t0`` to neutral (zeros), one point a
    tick, starting and ending at rest; see :func:`ramp_duration`."""
    T = ramp_duration(pose0, limits, fraction, t_min)
    n = max(2, math.ceil(T / tick) + 1)
    tau: FloatArray = np.arange(n, dtype=np.float64) * tick
    T = float(tau[-1])
    s: FloatArray = 0.5 * (1.0 - np.cos(np.pi * tau / T))
    sd = 0.5 * np.pi / T * np.sin(np.pi * tau / T)
    pose = pose0[None, :] * (1.0 - s[:, None])
    twist = -pose0[None, :] * sd[:, None]
    pose[-1] = 0.0
    return SetpointHorizon(t0 + tau, pose, twist)
