"""The numpy ground truth of the bouncing tests (tests/support/bounce_sim.py) against
closed forms and an independent ODE solution (scipy)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from app.constants import G
from app.plant import FloatArray
from tests.support.bounce_sim import BallPlant, free_parabola, true_contacts


def test_free_fall_is_a_parabola() -> None:
    p = BallPlant()
    t0 = p.drop(1.0)
    smp = p.run(300)
    assert np.all(smp.force == 0.0)
    z0, v0 = free_parabola(smp.t, smp.ball_z, t0)
    d = smp.t - t0
    assert np.allclose(smp.ball_z, z0 + v0 * d - 0.5 * G * d * d, atol=1e-12)
    # semi-implicit Euler: the samples' parabola starts h g/2 fast, h² g/2 low
    assert v0 == pytest.approx(-0.5 * G * p.tick, abs=1e-12)


def _ode_bounce(k_c: float, d_c: float, h0: float) -> tuple[float, float, float]:
    """Drop on a fixed plate: (impulse, contact time, COR) from scipy."""
    m = 0.057
    v0 = -math.sqrt(2 * G * h0)

    def rhs(_t: float, y: FloatArray) -> list[float]:
        pen = -y[0]
        f = max(0.0, k_c * pen - d_c * y[1]) if pen > 0 else 0.0
        return [y[1], f / m - G]

    def leave(_t: float, y: FloatArray) -> float:
        return k_c * -y[0] - d_c * y[1] if -y[0] > 0 else -1.0

    leave.terminal = True  # type: ignore[attr-defined]
    leave.direction = -1  # type: ignore[attr-defined]
    sol = solve_ivp(rhs, (0, 0.2), [0.0, v0], events=leave, rtol=1e-10, atol=1e-12, max_step=1e-5)
    T = float(sol.t_events[0][0])
    v1 = float(sol.y_events[0][0][1])
    return m * (v1 - v0) + m * G * T, T, v1 / -v0


def test_contact_matches_ode() -> None:
    """At a fine step the plant's contact converges to the exact spring-damper ODE."""
    p = BallPlant(tick=1e-5, k_c=3000.0, d_c=3.0)
    p.drop(1.0)
    smp = p.run(50_000)
    J, T, e = _ode_bounce(3000.0, 3.0, 1.0)
    (a, b), *_ = true_contacts(smp.force)
    assert smp.force[a : b + 1].sum() * p.tick == pytest.approx(J, rel=2e-3)
    assert (b - a + 1) * p.tick == pytest.approx(T, abs=2e-5)
    _, v_in = free_parabola(smp.t[a - 50 : a], smp.ball_z[a - 50 : a], smp.t[a])
    _, v_out = free_parabola(smp.t[b + 1 : b + 51], smp.ball_z[b + 1 : b + 51], smp.t[b])
    assert v_out / -v_in == pytest.approx(e, abs=2e-3)
