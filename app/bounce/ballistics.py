"""Vertical ball flight, with or without quadratic air drag: the closed forms the
estimators and the reference use.

Heights are ball-centre heights in the station frame (0: touching the platform at
neutral), velocities signed, up positive. Drag is described by the terminal speed
``v_t`` (``math.inf``: no drag). With quadratic drag ``F = ½ ρ C_d A v²`` and
``v_t = sqrt(m g / (½ ρ C_d A))`` (physics.md, "Air resistance"):

.. math::

    \\text{rising: } v(t) = v_t \\tan(\\arctan(v_0/v_t) - g t / v_t), \\quad
    h_{apex} = \\frac{v_t^2}{2g} \\ln(1 + v_0^2/v_t^2)

    \\text{falling from rest: } v(t) = -v_t \\tanh(g t / v_t), \\quad
    d(t) = \\frac{v_t^2}{g} \\ln\\cosh(g t / v_t)

Without drag these reduce to ``h = v0²/2g`` and ``z_n = z_o + v_o τ - g τ²/2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Arrival:
    """Where a flight meets a given height on its way down."""

    tau: float  # flight time from launch to arrival, s
    v: float  # velocity on arrival (< 0), m/s
    apex: float  # apex height, m
    reaches: bool  # False: the apex is below the height (tau, v then at the apex)


def apex_rise(v0: float, g: float, v_t: float = math.inf) -> tuple[float, float]:
    """Time to the apex and height gained from upward speed ``v0`` (>= 0)."""
    v0 = max(v0, 0.0)
    if not math.isfinite(v_t):
        return v0 / g, v0 * v0 / (2.0 * g)
    return (v_t / g) * math.atan(v0 / v_t), (v_t * v_t / (2.0 * g)) * math.log1p((v0 / v_t) ** 2)


def launch_speed_for_rise(dz: float, g: float, v_t: float = math.inf) -> float:
    """Upward launch speed that gains height ``dz`` (inverse of :func:`apex_rise`):
    ``sqrt(2 g dz)``; with drag ``v_t sqrt(exp(2 g dz / v_t²) - 1)``."""
    dz = max(dz, 0.0)
    if not math.isfinite(v_t):
        return math.sqrt(2.0 * g * dz)
    return v_t * math.sqrt(math.expm1(2.0 * g * dz / (v_t * v_t)))


def fall(d: float, g: float, v_t: float = math.inf) -> tuple[float, float]:
    """Time and (negative) velocity after falling ``d`` (>= 0) from rest."""
    d = max(d, 0.0)
    if not math.isfinite(v_t):
        return math.sqrt(2.0 * d / g), -math.sqrt(2.0 * g * d)
    tf = (v_t / g) * math.acosh(math.exp(g * d / (v_t * v_t)))
    return tf, -v_t * math.tanh(g * tf / v_t)


def arrival(z_o: float, v_o: float, z_n: float, g: float, v_t: float = math.inf) -> Arrival:
    """Flight launched at height ``z_o`` with velocity ``v_o``, meeting height ``z_n`` on
    the way down (physics.md, corrected thesis eq. 3.11):

    .. math:: \\tau = \\frac{v_o + \\sqrt{v_o^2 - 2 g (z_n - z_o)}}{g}, \\quad
              \\hat v_i = v_o - g \\tau

    A ball launched downward (``v_o < 0``) is treated as falling from a virtual apex.
    """
    return Arrival(*_arrival(z_o, v_o, z_n, g, v_t))


def _arrival(
    z_o: float, v_o: float, z_n: float, g: float, v_t: float
) -> tuple[float, float, float, bool]:
    """:func:`arrival` as a plain ``(tau, v, apex, reaches)`` tuple, for the root
    searches that evaluate it many times."""
    if v_o >= 0.0:
        t_up, rise = apex_rise(v_o, g, v_t)
    else:  # going down already: the virtual apex it would have fallen from
        if math.isfinite(v_t):
            s = min(-v_o / v_t, 1.0 - 1e-12)
            t0 = (v_t / g) * math.atanh(s)
            rise = (v_t * v_t / g) * math.log(math.cosh(g * t0 / v_t))
        else:
            t0 = -v_o / g
            rise = v_o * v_o / (2.0 * g)
        t_up = -t0
    apex = z_o + rise
    d = apex - z_n
    if d < 0.0:
        return t_up, 0.0, apex, False
    t_down, v = fall(d, g, v_t)
    return t_up + t_down, v, apex, True


def launch_from_flight_time(
    z_o: float, z_i: float, dt: float, g: float, v_t: float = math.inf
) -> tuple[float, float]:
    """Launch and arrival velocities of the flight from ``z_o`` to ``z_i`` taking ``dt``
    (the backward estimate). Without drag (physics.md, corrected thesis eq. 3.8):

    .. math:: v_i = \\frac{z_i - z_o}{\\Delta t} - \\frac{g \\Delta t}{2}, \\quad
              v_o = v_i + g \\Delta t

    With drag, the launch speed is the root of ``arrival(v).tau - dt`` (monotone in the
    launch speed), bracketed, then found by the Illinois variant of regula falsi to
    1e-10 m/s (superlinear: a handful of evaluations, each a closed form).
    """
    if dt <= 0.0:
        raise ValueError(f"flight time must be positive, got {dt}")
    v_i0 = (z_i - z_o) / dt - 0.5 * g * dt
    if not math.isfinite(v_t):
        return v_i0 + g * dt, v_i0

    newton = _newton_launch(z_o, z_i, dt, g, v_t, v_i0 + g * dt)
    if newton is not None:
        return newton

    def err(v: float) -> float:
        return _arrival(z_o, v, z_i, g, v_t)[0] - dt

    # drag shortens a flight launched at the drag-free speed: the root lies above it, by
    # about v^3 / (3 v_t^2) (first order in 1/v_t^2); a tight bracket saves evaluations
    v_free = v_i0 + g * dt
    lift = abs(v_free) ** 3 / (3.0 * v_t * v_t)
    lo, hi = v_free - 0.5 * lift - 1e-3, v_free + 2.0 * lift + 1e-3
    f_lo, f_hi = err(lo), err(hi)
    step = 1.0
    while f_lo > 0.0 and lo > -v_t:
        lo -= step
        step *= 2.0
        f_lo = err(lo)
    step = 1.0
    while f_hi < 0.0:
        hi += step
        step *= 2.0
        f_hi = err(hi)
    side = 0
    v_o = 0.5 * (lo + hi)
    for _ in range(100):
        if hi - lo < 1e-10 or f_hi == f_lo:
            break
        v_o = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        f = err(v_o)
        if f == 0.0:
            break
        if f < 0.0:
            lo, f_lo = v_o, f
            if side == -1:
                f_hi *= 0.5
            side = -1
        else:
            hi, f_hi = v_o, f
            if side == 1:
                f_lo *= 0.5
            side = 1
        if abs(f) < 1e-13:
            break
    return v_o, _arrival(z_o, v_o, z_i, g, v_t)[1]


def _newton_launch(
    z_o: float, z_i: float, dt: float, g: float, v_t: float, v_free: float
) -> tuple[float, float] | None:
    """Launch and arrival velocities by Newton's method on ``arrival(v).tau = dt``
    from the drag-free launch speed plus its first-order drag correction
    ``v^3 / (3 v_t^2)``; None (the caller brackets
    instead) when a step leaves the flights that reach ``z_i`` or it does not settle
    to 1e-12 m/s in 8 steps. Derivative (derived from :func:`arrival`'s closed forms):
    ``dtau/dv = (1 + v / |v_arrival|) / (g (1 +- (v/v_t)^2))``, ``+`` rising, ``-``
    launched downward (the virtual apex)."""
    v = v_free + v_free * abs(v_free) / (3.0 * v_t * v_t) * abs(v_free)
    for _ in range(8):
        tau, v_arr, _apex, reaches = _arrival(z_o, v, z_i, g, v_t)
        if not reaches or v_arr >= 0.0:
            return None
        r = v / v_t
        den = g * (1.0 + r * r) if v >= 0.0 else g * (1.0 - r * r)
        slope = (1.0 + v / -v_arr) / den
        if not (slope > 0.0 and math.isfinite(slope)):
            return None
        step = (tau - dt) / slope
        if abs(step) < 1e-12:  # converged: this v (the step is below the tolerance)
            return v - step, v_arr
        v -= step
    return None


@dataclass(frozen=True, slots=True)
class HorizontalFlight:
    """How quadratic drag slows the horizontal motion over a flight of duration ``tau``:
    the distance flown is ``v_h0 · time`` and the horizontal velocity on arrival
    ``v_h0 · decay``."""

    time: float  # ∫_0^τ exp(-k s(t)) dt, s; τ without drag
    decay: float  # exp(-k s(τ)); 1 without drag


def horizontal_flight(
    v0: float, tau: float, g: float, v_t: float = math.inf, v_h: float = 0.0, n: int = 200
) -> HorizontalFlight:
    """Horizontal motion under quadratic drag (derived): the drag is along the velocity,
    ``dv_h/dt = -k |v| v_h`` with ``k = g / v_t²``, so along the path length ``s``
    (``ds = |v| dt``) ``dv_h/ds = -k v_h`` and ``v_h = v_h0 exp(-k s)``. The path is
    that of the vertical flight launched upwards at ``v0`` (its velocity ``v_t tan(a -
    g t/v_t)``, ``a = atan(v0/v_t)``, rising, ``-v_t tanh(g t'/v_t)`` falling from the
    apex) with the horizontal speed ``v_h`` beside it (near the apex the vertical speed
    vanishes). Integrals by the midpoint rule on ``n`` steps: for a tennis ball's bounce
    the distance to a micrometre against the full 2D equations (tests)."""
    if not math.isfinite(v_t) or tau <= 0.0:
        return HorizontalFlight(max(tau, 0.0), 1.0)
    k = g / (v_t * v_t)
    t_a, _h = apex_rise(v0, g, v_t)
    a = math.atan(max(v0, 0.0) / v_t)
    dt = tau / n
    s = 0.0
    time = 0.0
    for i in range(n):
        t = (i + 0.5) * dt
        vz = v_t * math.tan(a - g * t / v_t) if t <= t_a else -v_t * math.tanh(g * (t - t_a) / v_t)
        ds = math.hypot(v_h * math.exp(-k * s), vz) * dt
        time += math.exp(-k * (s + 0.5 * ds)) * dt
        s += ds
    return HorizontalFlight(time, math.exp(-k * s))
