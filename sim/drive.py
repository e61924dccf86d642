"""The lumped plants' drive: the middle plate motion that makes the sprung plate follow.

In the thesis's lumped model the platform (plate, mass ``m_p``) hangs on a spring-damper
``(k_s, d_s)`` above a prescribed middle plate, a stand-in for the robot's servo. The
thesis prescribed the middle plate with the platform's trajectory itself, so the plate
rang at its suspension's resonance (``sqrt(k_s/m_p)``, 2.2 Hz, damping ratio 0.07 for
table 3.1's middle case) and hit the ball late, early and at the wrong speed. A servo with
model feedforward does better: invert the suspension.

Plate, with the preload ``m_p g`` cancelling gravity (derived from figure 3.3)::

    m_p r'' = k_s (z_m - r) + d_s (z_m' - r')

For a wanted plate path ``r(t)`` the middle plate's lead ``w = z_m - r`` obeys

.. math:: d_s w' + k_s w = m_p r''

a first-order low-pass of ``m_p r'' / k_s`` with time constant ``d_s / k_s`` (10 ms for
``k_s = 2000, d_s = 20``), stable for every positive ``k_s, d_s``. It is integrated exactly
for an input held over each tick.

The ball's push during a contact leaves the plate ringing (a 0.4 Ns impulse on 10 kg:
0.04 m/s, 3 mm), which feedforward alone would carry into the next impact. So at each new
horizon the drive, like a servo re-initialising its reference, starts the wanted path from
the plate's actual state and lets the deviation ``e`` decay critically damped,
``e(s) = (e0 + (ed0 + omega_c e0) s) exp(-omega_c s)``, ``s = t - t0``, then inverts the
suspension for ``r + e``. With ``omega_c = 0`` the deviation is left alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.plant import FloatArray


@dataclass(frozen=True, slots=True)
class DriveState:
    """The middle plate's lead ``w`` (m) over the plate's wanted path, from tick times
    ``t`` on; after the last one it decays freely (the path is at rest)."""

    t: FloatArray
    w: FloatArray

    @staticmethod
    def at_rest() -> DriveState:
        return DriveState(np.zeros(1), np.zeros(1))

    def lead_at(self, t: float, k_s: float, d_s: float) -> float:
        """``w(t)``: interpolated inside the stored ticks, free decay after them."""
        if t <= self.t[0]:
            return float(self.w[0])
        if t <= self.t[-1]:
            return float(np.interp(t, self.t, self.w))
        if d_s <= 0.0:
            return 0.0
        return float(self.w[-1] * math.exp(-(t - self.t[-1]) * k_s / d_s))


def _first_order(u: FloatArray, w0: float, alpha: float) -> FloatArray:
    """``w[k] = alpha w[k-1] + (1 - alpha) u[k-1]`` (``u[-1] := u[0]``, ``w[-1] = w0``):
    the exact step response of ``d_s w' + k_s w = k_s u`` for ``u`` held per tick.

    In closed form per block of ``L`` ticks from the value ``w_p`` before it (derived):
    ``w[j] = alpha^j (alpha w_p + sum_{i<=j} alpha^-i (1 - alpha) u[i-1])``, a cumulative
    sum; ``L`` keeps ``alpha^-L`` far from overflow (one block for a horizon at the
    default suspension). ``w[j]``'s rounding is that of the inputs up to ``j``, as long as
    numpy's power gives ``alpha^j`` the same bits in any length of array (tested)."""
    n = len(u)
    x = np.concatenate((u[:1], u[:-1])) * (1.0 - alpha)  # (1 - alpha) u[k-1]
    if alpha <= 0.0:
        return x
    L = n if alpha >= 1.0 else int(min(n, max(1, 250.0 / -math.log10(alpha))))
    pw = alpha ** np.arange(L, dtype=np.float64)
    blocks = []
    w_prev = w0
    for a in range(0, n, L):
        p = pw[: min(L, n - a)]
        block = (np.cumsum(x[a : a + L] / p) + alpha * w_prev) * p
        w_prev = float(block[-1])
        blocks.append(block)
    return np.concatenate(blocks)


def suspension_lead(
    t: FloatArray,
    r: FloatArray,
    rd: FloatArray,
    state: DriveState,
    k_s: float,
    d_s: float,
    m_p: float,
    plate: tuple[float, float] | None = None,
    middle: float | None = None,
    omega_c: float = 0.0,
) -> tuple[FloatArray, FloatArray, DriveState]:
    """Middle plate setpoints for the wanted plate path along one axis.

    ``r``, ``rd``: the wanted plate path and its rate at the tick times ``t`` (at least
    one, at a constant tick). ``plate``: the plate's actual (position, rate) one tick
    before ``t[0]``, ``middle`` the middle plate's position then; with both and
    ``omega_c > 0`` the plate's deviation from the path decays as in the module
    docstring. Returns the middle plate's position ``r + w`` and rate ``r' + w'`` and the
    drive state to continue from."""
    h = float(t[1] - t[0]) if len(t) > 1 else 1e-3
    if plate is not None and middle is not None and omega_c > 0.0:
        # deviation at t0 - h, against the path extrapolated back one tick
        e0 = plate[0] - (r[0] - rd[0] * h)
        ed0 = plate[1] - rd[0]
        s = t - (t[0] - h)
        decay = np.exp(s * -omega_c)
        c1 = ed0 + omega_c * e0
        lin = s * c1 + e0  # e(s) / decay = e0 + c1 s
        r = lin * decay + r
        rd = (lin * -omega_c + c1) * decay + rd  # e'(s) / decay = c1 - omega_c (e0 + c1 s)
        w_prev = middle - plate[0]  # the drive restarts from the actual lead at t0 - h
    else:
        w_prev = state.lead_at(float(t[0]) - h, k_s, d_s)
    # plate acceleration held over each tick: the slope of the rate to the next tick
    rdd = np.concatenate((np.diff(rd) / np.diff(t), [0.0]))
    force = m_p * rdd  # the plate's inertia force m_p r''
    target = force / k_s
    if d_s > 0.0:
        w = _first_order(target, w_prev, math.exp(-h * k_s / d_s))
        wd = (force - k_s * w) / d_s  # w' from the ODE: (m_p r'' - k_s w) / d_s
    else:
        w = target
        wd = np.gradient(w, h)
    return r + w, wd + rd, DriveState(t.copy(), w)
