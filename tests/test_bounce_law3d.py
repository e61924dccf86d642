"""The 2D/3D impact law: inverted, then simulated with a contact integrated numerically,
it returns the wanted outgoing velocity; it reduces to the 1D law; the tilt limit holds
whatever is asked; appendix D's relation against a ballistic simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from app.bounce.law import Law1D, LawInput
from app.bounce.law3d import (
    LandingReference,
    Law3D,
    Law3DInput,
    Reference3D,
    Reference3DInput,
    normal_of,
)
from app.constants import G
from app.plant import FloatArray

TILT = math.radians(11.5)
K, D, M = 3000.0, 1.5, 0.057


def contact_cor(k: float = K, d: float = D, m: float = M) -> float:
    """COR of a linear spring-damper that may pull (closed form, underdamped)."""
    z = d / (2 * math.sqrt(k * m))
    return math.exp(-z * math.pi / math.sqrt(1 - z * z))


def simulate_impact(v_i: FloatArray, v_p: FloatArray, n: FloatArray) -> FloatArray:
    """A ball hits a plane with normal n moving at v_p: frictionless linear
    spring-damper along n (integrated), no gravity. Returns the outgoing velocity."""
    n = n / np.linalg.norm(n)

    def rhs(t: float, y: FloatArray) -> FloatArray:
        x, v = y[:3], y[3:]
        pen = float((v_p * t - x) @ n)  # plane through the start point, moving at v_p
        f = (K * pen + D * float((v_p - v) @ n)) * n
        return np.concatenate((v, f / M))

    def leave(t: float, y: FloatArray) -> float:
        return float((v_p * t - y[:3]) @ n) + 1e-15 * (t == 0)

    leave.terminal = True  # type: ignore[attr-defined]
    leave.direction = -1  # type: ignore[attr-defined]
    y0 = np.concatenate((np.zeros(3), v_i))
    sol = solve_ivp(rhs, (0, 0.5), y0, events=leave, rtol=1e-11, atol=1e-14, max_step=2e-4)
    return np.asarray(sol.y_events[0][0][3:])


vel_in = st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-5.0, -2.0))
vel_out = st.tuples(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4), st.floats(2.0, 5.0))


@settings(max_examples=25, deadline=None)
@given(v_i=vel_in, v_o=vel_out)
def test_law_inverted_then_simulated(
    v_i: tuple[float, float, float], v_o: tuple[float, float, float]
) -> None:
    e = contact_cor()
    law = Law3D(math.radians(60.0))  # limit out of the way: the exact inverse
    cmd = law.step(Law3DInput(np.array(v_o), np.array(v_i), e))
    assert not cmd.clipped
    out = simulate_impact(np.array(v_i), cmd.v_p, cmd.normal)
    assert out == pytest.approx(np.array(v_o), abs=2e-5)
    assert np.allclose(normal_of(cmd.tilt), cmd.normal, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(v_i=st.floats(-6.0, -1.0), v_ref=st.floats(1.0, 6.0), e=st.floats(0.3, 0.95))
def test_reduces_to_the_1d_law(v_i: float, v_ref: float, e: float) -> None:
    cmd = Law3D(TILT).step(Law3DInput(np.array([0, 0, v_ref]), np.array([0, 0, v_i]), e))
    assert np.allclose(cmd.tilt, 0.0) and np.allclose(cmd.normal, [0, 0, 1])
    assert cmd.v_p[2] == pytest.approx(Law1D().step(LawInput(v_ref, v_i, e)), rel=1e-12)
    assert np.allclose(cmd.v_p[:2], 0.0)


@settings(max_examples=80, deadline=None)
@given(
    v_i=vel_in,
    v_o=st.tuples(st.floats(-6.0, 6.0), st.floats(-6.0, 6.0), st.floats(0.5, 6.0)),
    e=st.floats(0.3, 0.95),
)
def test_tilt_limit_is_never_exceeded(
    v_i: tuple[float, float, float], v_o: tuple[float, float, float], e: float
) -> None:
    vi, vo = np.array(v_i), np.array(v_o)
    cmd = Law3D(TILT).step(Law3DInput(vo, vi, e))
    assert float(np.linalg.norm(cmd.tilt)) <= TILT + 1e-12
    # what the command does is what the impact law says
    assert np.allclose(cmd.v_o, vi + (1 + e) * ((cmd.v_p - vi) @ cmd.normal) * cmd.normal)
    if cmd.clipped:
        assert cmd.v_o[2] == pytest.approx(vo[2], rel=1e-9)  # the apex kept
        # no other normal within the limit gives a closer horizontal velocity at that apex
        rng = np.random.default_rng(0)
        best = float(np.linalg.norm(cmd.v_o[:2] - vo[:2]))
        for _ in range(200):
            a, az = TILT * math.sqrt(rng.random()), 2 * math.pi * rng.random()
            n = np.array([math.sin(a) * math.cos(az), math.sin(a) * math.sin(az), math.cos(a)])
            s = (vo[2] - vi[2]) / n[2]
            assert float(np.linalg.norm(vi[:2] + s * n[:2] - vo[:2])) >= best - 1e-9
    else:
        assert cmd.v_o == pytest.approx(vo, abs=1e-9)


def test_thesis_law_does_not_reduce_to_1d() -> None:
    """physics.md: for 1D, 0.2 m, e = 0.75 the thesis's 2D law gives 0.66 m/s, not 0.283."""
    v = math.sqrt(2 * G * 0.2)
    th = Law3D(TILT, law="thesis").step(Law3DInput(np.array([0, 0, v]), np.array([0, 0, -v]), 0.75))
    assert np.linalg.norm(th.v_p) == pytest.approx(0.660, abs=1e-3)
    ours = Law3D(TILT).step(Law3DInput(np.array([0, 0, v]), np.array([0, 0, -v]), 0.75))
    assert ours.v_p[2] == pytest.approx(0.283, abs=5e-4)
    # and with it the ball overshoots: the impact law gives more than the reference
    assert th.v_o[2] > 1.3 * v


def _fly(v0: FloatArray, z_end: float) -> tuple[float, FloatArray]:
    """Ballistic flight from the origin until it comes down to z_end: (apex, landing)."""

    def rhs(_t: float, y: FloatArray) -> list[float]:
        return [y[3], y[4], y[5], 0.0, 0.0, -G]

    def down(_t: float, y: FloatArray) -> float:
        return y[2] - z_end

    down.terminal = True  # type: ignore[attr-defined]
    down.direction = -1  # type: ignore[attr-defined]
    sol = solve_ivp(
        rhs, (0, 10), [0, 0, 0, *v0], events=down, rtol=1e-11, atol=1e-13, dense_output=True
    )
    te = float(sol.t_events[0][0])
    tt = np.linspace(0, te, 5001)
    return float(sol.sol(tt)[2].max()), np.asarray(sol.y_events[0][0][:2])


@settings(max_examples=25, deadline=None)
@given(
    z_ref=st.floats(0.2, 1.5),
    dx=st.floats(-0.15, 0.15),
    dy=st.floats(-0.15, 0.15),
    z_land=st.floats(-0.03, 0.03),
)
def test_reference_velocity_against_ballistics(
    z_ref: float, dx: float, dy: float, z_land: float
) -> None:
    v = Reference3D(G).step(Reference3DInput(z_ref, np.array([dx, dy]), np.zeros(3), z_land))
    apex, land = _fly(v, z_land)
    assert apex == pytest.approx(z_ref, abs=1e-6)
    assert land == pytest.approx(np.array([dx, dy]), abs=1e-6)
    # appendix D, eqs. 4.13-4.15 (launch and landing at one height):
    # Δz/Δx = tan γ / 4, |v_o| = sqrt(2 g Δz) / sin γ
    v0 = Reference3D(G).step(Reference3DInput(z_ref, np.array([dx, 0.0]), np.zeros(3), 0.0))
    gamma = math.atan2(4 * z_ref, dx)
    assert math.atan2(v0[2], v0[0]) == pytest.approx(gamma, abs=1e-9)
    assert float(np.linalg.norm(v0)) == pytest.approx(math.sqrt(2 * G * z_ref) / math.sin(gamma))


def test_landing_references() -> None:
    alt = LandingReference("alternate", amplitude=0.05)
    s = alt.initial()
    assert s.target.tolist() == [0.05, 0.0]
    s = alt.step(s, np.array([0.051, 0.0]))  # landed at x >= 0.05: go left
    assert s.target.tolist() == [-0.05, 0.0]
    s2 = alt.step(s, np.array([-0.03, 0.0]))  # not past -0.05: unchanged (eq. 4.19)
    assert s2.target.tolist() == [-0.05, 0.0]
    s3 = alt.step(s2, np.array([-0.06, 0.0]))
    assert s3.target.tolist() == [0.05, 0.0]
    circ = LandingReference("circle", radius=0.04, points=5)
    c = circ.initial()
    pts = [c.target]
    for _ in range(5):
        c = circ.step(c, np.zeros(2))
        pts.append(c.target)
    assert np.allclose(pts[0], pts[5]) and np.allclose([np.linalg.norm(p) for p in pts], 0.04)
    assert len({tuple(np.round(p, 9)) for p in pts[:5]}) == 5
    fixed = LandingReference("fixed", fixed=(0.02, -0.01))
    assert fixed.step(fixed.initial(), np.ones(2)).target.tolist() == [0.02, -0.01]
