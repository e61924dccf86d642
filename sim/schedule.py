"""The middle plate's setpoint schedule of the lumped plants: one row per tick (pure numpy).

A lumped plant prescribes its middle plate along a few pose axes. The schedule keeps,
for the ticks from its first stored one on, the setpoint of each axis (clamped to
+-``limit``), its rate, and whether the clamp acted; before and after the stored rows
the middle plate holds the last setpoint (clamped, rate 0).

A new horizon replaces the rows from its first tick on (:meth:`SetpointSchedule.write`):
from the first tick at or after ``t[0]`` the setpoints follow the horizon, interpolated
linearly, and hold its last pose after ``t[-1]``. Rates: the horizon's own, interpolated,
or without them the slope of the interpolated pose; 0 from the tick at ``t[-1]`` on and
wherever the clamp acts. A hold beyond the limit gets one stored row of its own, so that
the clamp is reported once.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from app.plant import FloatArray

BoolArray = NDArray[np.bool_]


def tick_grid(h: float, t: FloatArray) -> tuple[int, FloatArray, bool]:
    """The ticks (step ``h``) that times ``t`` cover: the first one at or after ``t[0]``,
    the tick times up to the last at or before ``t[-1]``, and whether ``t`` lies on them
    (then a horizon at ``t`` is its own interpolation)."""
    k0 = math.ceil(t[0] / h - 1e-9)
    ticks = np.arange(k0, math.floor(t[-1] / h + 1e-9) + 1) * h
    on_grid = len(ticks) == len(t) and bool((ticks == t).all())
    return k0, ticks, on_grid


def interp_columns(x: FloatArray, xp: FloatArray, fp: FloatArray) -> FloatArray:
    """``np.interp`` of every column of ``fp`` (rows at ``xp``) at ``x``: (len(x), columns)."""
    out = np.empty((len(x), fp.shape[1]))
    for i in range(fp.shape[1]):
        out[:, i] = np.interp(x, xp, fp[:, i])
    return out


class SetpointSchedule:
    """Middle plate setpoints per tick along ``len(limit)`` axes (see the module docstring).

    ``tick``: the tick, s; ``limit``: each axis's clamp, +-.
    """

    def __init__(self, tick: float, limit: FloatArray) -> None:
        self.tick = tick
        self.hi = np.asarray(limit, dtype=np.float64)
        self.lo = -self.hi
        self.clear()

    def clear(self) -> None:
        """No stored rows; holding 0 on every axis."""
        na = len(self.hi)
        self._u0 = 0  # tick of the first stored row
        self._u = np.zeros((0, na))  # setpoints per tick, clamped
        self._ud = np.zeros((0, na))  # their rates
        self._clamped = np.zeros((0, na), dtype=bool)
        self._hold = np.zeros(na)  # after the last row

    @property
    def first(self) -> int:
        """The tick of the first stored row."""
        return self._u0

    def __len__(self) -> int:
        """The number of stored rows."""
        return len(self._u)

    def window(self, k_from: int, k_to: int) -> tuple[FloatArray, FloatArray, BoolArray]:
        """Setpoints (clamped), rates and clamp flags of ticks ``k_from`` .. ``k_to``."""
        n = k_to - k_from + 1
        na = len(self.hi)
        u = np.empty((n, na))
        ud = np.zeros((n, na))
        cl = np.zeros((n, na), dtype=bool)
        a = max(k_from, self._u0)
        b = min(k_to, self._u0 + len(self._u) - 1)
        if b >= a:  # stored rows a..b, the hold around them
            i, j = a - self._u0, b - self._u0 + 1
            u[: a - k_from] = self._hold
            u[a - k_from : b - k_from + 1] = self._u[i:j]
            u[b - k_from + 1 :] = self._hold
            ud[a - k_from : b - k_from + 1] = self._ud[i:j]
            cl[a - k_from : b - k_from + 1] = self._clamped[i:j]
        else:
            u[:] = self._hold
        return u, ud, cl

    def at(self, k: int) -> FloatArray:
        """The setpoint (clamped) of tick ``k``: row ``k`` of :meth:`window`."""
        i = k - self._u0
        return self._u[i] if 0 <= i < len(self._u) else self._hold

    def write(self, t: FloatArray, pose: FloatArray, twist: FloatArray | None) -> int:
        """Replace the rows from the first tick at or after ``t[0]`` on by the horizon
        ``pose`` (rows at the times ``t``, finite, one column per axis) and its rates
        ``twist`` (None: the pose's slope); returns that first tick. The rows before it
        stay as they were (a hold before it is stored up to it)."""
        k0, ticks, on_grid = tick_grid(self.tick, t)
        keep_u, keep_ud, keep_cl = self._kept(k0)
        # a horizon on the tick grid (a planner's) is its own interpolation
        u_new = pose if on_grid else interp_columns(ticks, t, pose)
        ud_new = self._rates(ticks, on_grid, t, pose, twist)
        hold = pose[-1]
        hold_cl = hold.clip(self.lo, self.hi)
        if (hold_cl != hold).any():  # one flagged row of the clamped hold
            u_new = np.concatenate((u_new, hold[None, :]))
            ud_new = np.concatenate((ud_new, np.zeros((1, len(hold)))))
        cl_new = (u_new < self.lo) | (u_new > self.hi)
        self._u = np.concatenate((keep_u, u_new.clip(self.lo, self.hi)))
        self._ud = np.concatenate((keep_ud, np.where(cl_new, 0.0, ud_new)))
        self._clamped = np.concatenate((keep_cl, cl_new))
        self._hold = hold_cl
        return k0

    def _kept(self, k0: int) -> tuple[FloatArray, FloatArray, BoolArray]:
        """The rows before tick ``k0`` (the hold stored up to ``k0 - 1`` where no row is);
        with none before it the schedule starts at ``k0``."""
        if self._u0 < k0 <= self._u0 + len(self._u):  # the kept rows are stored rows
            cut = k0 - self._u0
            return self._u[:cut], self._ud[:cut], self._clamped[:cut]
        if k0 > self._u0:
            return self.window(self._u0, k0 - 1)
        self._u0 = k0
        return self._u[:0], self._ud[:0], self._clamped[:0]

    @staticmethod
    def _rates(
        ticks: FloatArray, on_grid: bool, t: FloatArray, pose: FloatArray, twist: FloatArray | None
    ) -> FloatArray:
        """The rates at the tick times ``ticks``: ``twist`` interpolated, or the slope of
        the pose's segment each tick lies on; 0 from the tick at ``t[-1]`` on."""
        if twist is not None:
            rates = twist if on_grid else interp_columns(ticks, t, twist)
        elif len(t) > 1:
            slope = np.diff(pose, axis=0) / np.diff(t)[:, None]
            seg = np.clip(np.searchsorted(t, ticks, side="right") - 1, 0, len(t) - 2)
            rates = slope[seg]
        else:
            rates = np.zeros((len(ticks), pose.shape[1]))
        # holding still after the last setpoint
        moving = ticks < t[-1]
        result: FloatArray = np.where(moving[:, None], rates, 0.0)
        return result

    def forget_before(self, first: int) -> None:
        """Drop the stored rows before tick ``first`` (no rewind can reach them)."""
        if first > self._u0:
            cut = min(first - self._u0, len(self._u))
            self._u, self._ud, self._clamped = self._u[cut:], self._ud[cut:], self._clamped[cut:]
            self._u0 += cut
