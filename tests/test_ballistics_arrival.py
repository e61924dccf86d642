"""The arrival's closed forms, written in place for the root searches, against the public
pieces they stand for: the rise to the apex (or the fall from a virtual apex for a ball
launched downward), then the fall from the apex."""

from __future__ import annotations

import math

import numpy as np

from app.bounce.ballistics import _arrival, apex_rise, fall

G = 9.81


def composed(z_o: float, v_o: float, z_n: float, v_t: float) -> tuple[float, float, float, bool]:
    """The arrival from :func:`apex_rise` and :func:`fall` (virtual apex as in ``arrival``)."""
    if v_o >= 0.0:
        t_up, rise = apex_rise(v_o, G, v_t)
    elif math.isfinite(v_t):
        t0 = (v_t / G) * math.atanh(min(-v_o / v_t, 1.0 - 1e-12))
        t_up, rise = -t0, (v_t * v_t / G) * math.log(math.cosh(G * t0 / v_t))
    else:
        t_up, rise = v_o / G, v_o * v_o / (2.0 * G)
    apex = z_o + rise
    if apex - z_n < 0.0:
        return t_up, 0.0, apex, False
    t_down, v = fall(apex - z_n, G, v_t)
    return t_up + t_down, v, apex, True


def test_arrival_is_rise_then_fall_exactly() -> None:
    rng = np.random.default_rng(5)
    for v_t in (math.inf, 5.0, 22.0, 60.0, *rng.uniform(3.0, 80.0, 5).tolist()):
        for z_o, v_o, z_n in rng.uniform((-0.05, -15.0, -0.05), (1.5, 15.0, 1.5), (400, 3)):
            assert _arrival(z_o, v_o, z_n, G, v_t) == composed(z_o, v_o, z_n, v_t)
