"""The 1D law and the reference against simulated impacts and flights: the platform's own
reaction (10 kg lumped plate, 0.91 kg T-Flex end-effector) derived and checked."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from app.bounce.law import Law1D, LawInput
from app.bounce.reference import Reference, ReferenceInput
from app.constants import G
from app.plant import FloatArray

M_B = 0.057


def impact(
    v_i: float,
    V: float,
    M: float,
    k_c: float = 3000.0,
    d_c: float = 3.0,
    k_s: float = 0.0,
    d_s: float = 0.0,
) -> tuple[float, float]:
    """Ball (v_i) on a platform of mass M moving at V, linear spring-damper contact that
    never pulls, the platform optionally on a spring-damper (k_s, d_s) above a middle
    plate that keeps moving at V (the lumped plant); no gravity (its effect over the
    contact is the estimator's business). Returns (v_o, V_o) at separation."""

    def rhs(t: float, y: FloatArray) -> list[float]:
        zb, vb, zp, vp = y
        pen = zp - zb
        f = max(0.0, k_c * pen + d_c * (vp - vb)) if pen > 0 else 0.0
        support = -k_s * (zp - V * t) - d_s * (vp - V)
        return [vb, f / M_B, vp, (support - f) / M]

    def leave(_t: float, y: FloatArray) -> float:
        pen = y[2] - y[0]
        return k_c * pen + d_c * (y[3] - y[1]) if pen > 0 else -1.0

    leave.terminal = True  # type: ignore[attr-defined]
    leave.direction = -1  # type: ignore[attr-defined]
    y0 = [1e-12, v_i, 0.0, V]
    sol = solve_ivp(rhs, (0, 0.2), y0, events=leave, rtol=1e-10, atol=1e-13, max_step=1e-5)
    y = sol.y_events[0][0]
    return float(y[1]), float(y[3])


@settings(max_examples=12, deadline=None)
@given(v_i=st.floats(-5.0, -1.5), V=st.floats(-0.5, 1.5), M=st.sampled_from([0.91, 10.0]))
def test_apparent_cor_absorbs_the_platform_reaction(v_i: float, V: float, M: float) -> None:
    """Measured against the platform velocity before the impact, the COR is
    e' = (e - μ)/(1 + μ) with e the COR of the relative velocities and μ = m/M."""
    mu = M_B / M
    v_o, V_o = impact(v_i, V, M)
    e_rel = -(v_o - V_o) / (v_i - V)
    e_app = (v_o - V) / (V - v_i)
    assert e_app == pytest.approx((e_rel - mu) / (1 + mu), rel=1e-6)
    # momentum conserved (no gravity, no support spring)
    assert M_B * v_i + M * V == pytest.approx(M_B * v_o + M * V_o, rel=1e-7)


@pytest.mark.parametrize("M", [0.91, 10.0])
def test_law_inverted_then_simulated_gives_the_reference(M: float) -> None:
    mu = M_B / M
    v_i, v_ref = -3.9, 3.84  # a 0.75 m bounce
    # the COR as the station measures it: one bounce on the moving platform
    v_o0, V_o0 = impact(-4.4, 0.0, M)
    e_app = v_o0 / 4.4
    e_rel = -(v_o0 - V_o0) / -4.4
    law = Law1D()
    vp = law.step(LawInput(v_ref, v_i, e_app, 0.0))
    assert impact(v_i, vp, M)[0] == pytest.approx(v_ref, rel=1e-4)
    # the same with the relative-velocity COR and the mass ratio in the law
    vp2 = law.step(LawInput(v_ref, v_i, e_rel, mu))
    assert vp2 == pytest.approx(vp, rel=1e-4)
    # ignoring the reaction with the relative COR misses by mu (v_ref - v_i)/(1 + e)
    vp3 = law.step(LawInput(v_ref, v_i, e_rel, 0.0))
    assert vp - vp3 == pytest.approx(mu * (v_ref - v_i) / (1 + e_rel), rel=1e-3)
    miss = impact(v_i, vp3, M)[0] - v_ref
    assert abs(miss) > (0.01 if M < 1 else 0.001) * v_ref


def test_support_spring_is_negligible_during_contact() -> None:
    """The lumped plate's support (k_s = 2000 N/m, d_s = 20 Ns/m, 10 kg: 2.2 Hz) hardly
    acts over the 13 ms contact: the outgoing velocity changes by less than 0.1 %."""
    free = impact(-4.4, 0.5, 10.0)[0]
    sprung = impact(-4.4, 0.5, 10.0, k_s=2000.0, d_s=20.0)[0]
    assert sprung == pytest.approx(free, rel=1e-3)


def test_thesis_1d_example() -> None:
    """0.2 m -> 0.2 m, e = 0.75 (physics.md): v_p = 0.283 m/s."""
    v = math.sqrt(2 * G * 0.2)
    assert Law1D().step(LawInput(v, -v, 0.75)) == pytest.approx(0.283, abs=5e-4)


@settings(max_examples=20, deadline=None)
@given(
    z_ref=st.floats(0.1, 2.0),
    z_o=st.floats(-0.05, 0.05),
    v_t=st.sampled_from([math.inf, 8.0, 22.0]),
)
def test_reference_reaches_the_apex(z_ref: float, z_o: float, v_t: float) -> None:
    v = Reference(G, v_t).step(ReferenceInput(z_ref, z_o))
    k = 0.0 if math.isinf(v_t) else G / (v_t * v_t)

    def rhs(_t: float, y: FloatArray) -> list[float]:
        return [y[1], -G - k * y[1] * abs(y[1])]

    def top(_t: float, y: FloatArray) -> float:
        return y[1]

    top.terminal = True  # type: ignore[attr-defined]
    sol = solve_ivp(rhs, (0, 5), [z_o, v], events=top, rtol=1e-11, atol=1e-13)
    assert float(sol.y_events[0][0][0]) == pytest.approx(z_ref, abs=1e-7)
