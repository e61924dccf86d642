"""Estimation blocks against simulated ground truth (physics.md, "Estimation").

Ground truth comes from numerical integration (scipy's solve_ivp, and the numpy ball plant
of ``tests.support.bounce_sim``), never from the formulas under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from app.bounce.ballistics import (
    apex_rise,
    arrival,
    launch_from_flight_time,
    launch_speed_for_rise,
)
from app.bounce.estimator import (
    BackwardEstimator,
    BackwardInput,
    CORFilter,
    Flight,
    ForwardEstimator,
    ForwardInput,
)
from app.bounce.impacts import DetectorState, Impact, ImpactDetector
from app.constants import G
from app.plant import FloatArray, SetpointHorizon
from tests.support.bounce_sim import BallPlant, Samples, free_parabola, true_contacts


def _fly(z_o: float, v_o: float, z_n: float, v_t: float = math.inf) -> tuple[float, float, float]:
    """Integrate a vertical flight (quadratic drag when v_t is finite) until the ball comes
    down through z_n: (time, velocity, apex)."""
    k = 0.0 if math.isinf(v_t) else G / (v_t * v_t)

    def rhs(_t: float, y: FloatArray) -> list[float]:
        return [y[1], -G - k * y[1] * abs(y[1])]

    def down(_t: float, y: FloatArray) -> float:
        return y[0] - z_n

    down.terminal = True  # type: ignore[attr-defined]
    down.direction = -1  # type: ignore[attr-defined]
    sol = solve_ivp(
        rhs, (0.0, 20.0), [z_o, v_o], events=down, rtol=1e-11, atol=1e-13, dense_output=True
    )
    tt = np.linspace(0.0, float(sol.t_events[0][0]), 4001)
    return float(sol.t_events[0][0]), float(sol.y_events[0][0][1]), float(sol.sol(tt)[0].max())


heights = st.floats(0.1, 1.5)
offsets = st.floats(-0.08, 0.08)


@settings(max_examples=40, deadline=None)
@given(apex=heights, z_o=offsets, z_n=offsets)
def test_arrival_matches_integrated_flight(apex: float, z_o: float, z_n: float) -> None:
    v_o = math.sqrt(2 * G * (apex + max(0.0, z_n - z_o)))
    tau, v, top = _fly(z_o, v_o, z_n)
    arr = arrival(z_o, v_o, z_n, G)
    assert arr.reaches
    assert arr.tau == pytest.approx(tau, abs=1e-7)
    assert arr.v == pytest.approx(v, abs=1e-6)
    assert arr.apex == pytest.approx(top, abs=1e-6)


@settings(max_examples=25, deadline=None)
@given(apex=heights, z_o=offsets, z_n=offsets, v_t=st.floats(4.0, 30.0))
def test_drag_closed_forms_match_integrated_flight(
    apex: float, z_o: float, z_n: float, v_t: float
) -> None:
    v_o = launch_speed_for_rise(apex + max(0.0, z_n - z_o), G, v_t)
    tau, v, top = _fly(z_o, v_o, z_n, v_t)
    arr = arrival(z_o, v_o, z_n, G, v_t)
    assert arr.tau == pytest.approx(tau, abs=1e-6)
    assert arr.v == pytest.approx(v, abs=1e-5)
    assert arr.apex == pytest.approx(top, abs=1e-6)
    # the inverse closed forms
    assert launch_speed_for_rise(apex_rise(v_o, G, v_t)[1], G, v_t) == pytest.approx(v_o)
    v_o2, v_i2 = launch_from_flight_time(z_o, z_n, tau, G, v_t)
    assert v_o2 == pytest.approx(v_o, abs=1e-6)
    assert v_i2 == pytest.approx(v, abs=1e-5)


@settings(max_examples=40, deadline=None)
@given(apex=heights, z_o=offsets, z_i=offsets, t_o=st.floats(0.0, 100.0))
def test_backward_estimate_recovers_incoming_velocity(
    apex: float, z_o: float, z_i: float, t_o: float
) -> None:
    """Corrected eq. 3.8: the flight time alone gives v_i (the thesis's sign would not)."""
    v_o = math.sqrt(2 * G * (apex + max(0.0, z_i - z_o)))
    tau, v_true, top = _fly(z_o, v_o, z_i)
    be = BackwardEstimator(G, tick=1e-3, sigma_t=0.0)
    est = be.step(BackwardInput(t_o + tau, z_i, Flight(t_o, z_o, v_o, 1e-4)))
    assert est.v_i_meas == pytest.approx(v_true, abs=1e-6)
    assert est.v_i_pred == pytest.approx(v_true, abs=1e-6)
    assert est.v_i == pytest.approx(v_true, abs=1e-6)
    assert est.apex == pytest.approx(top, abs=1e-6)
    # the thesis's eq. 3.8 as printed is off whenever z_i != z_o
    thesis = (z_o - z_i) / tau - 0.5 * G * tau
    assert abs(thesis - v_true) == pytest.approx(2 * abs(z_i - z_o) / tau, rel=1e-6, abs=1e-9)


def test_first_bounce_from_drop_height() -> None:
    tau, v_true, _ = _fly(1.0, 0.0, 0.013)
    be = BackwardEstimator(G, 1e-3, 0.0)
    est = be.step(BackwardInput(tau, 0.013, None, drop_height=1.0))
    assert est.v_i == pytest.approx(v_true, abs=1e-6)
    with pytest.raises(ValueError, match="drop height"):
        be.step(BackwardInput(tau, 0.0, None, None))


def test_fusion_weights_by_variance() -> None:
    """Fused estimate: between the two, closer to the better one, variance below both."""
    be = BackwardEstimator(G, tick=1e-3, sigma_t=0.0)
    fl = Flight(0.0, 0.0, 3.0, 0.05**2)  # a poor prediction
    tau, _v_true, _ = _fly(0.0, 3.0, 0.0)
    est = be.step(BackwardInput(tau + 0.002, 0.0, fl))  # the measurement sees 2 ms more
    lo, hi = sorted((est.v_i_meas, est.v_i_pred))
    assert lo <= est.v_i <= hi
    assert abs(est.v_i - est.v_i_meas) < abs(est.v_i - est.v_i_pred)
    assert est.var < min(est.var_meas, est.var_pred)
    w = (1 / est.var_meas) / (1 / est.var_meas + 1 / est.var_pred)
    assert est.v_i == pytest.approx(w * est.v_i_meas + (1 - w) * est.v_i_pred)
    # a prediction far outside the gate (a missed bounce) is not used
    bad = be.step(BackwardInput(tau, 0.0, Flight(0.0, 0.0, 2.0, 1e-6)))
    assert not bad.consistent and bad.v_i == bad.v_i_meas


@settings(max_examples=30, deadline=None)
@given(apex=heights, z_o=offsets, z_n=offsets)
def test_forward_prediction_recovers_arrival(apex: float, z_o: float, z_n: float) -> None:
    v_o = math.sqrt(2 * G * (apex + max(0.0, z_n - z_o)))
    tau, v, _ = _fly(z_o, v_o, z_n)
    fe = ForwardEstimator(0.057, G, 0.01)
    # a contact of zero duration with the impulse that turns -1 m/s into v_o
    est = fe.step(ForwardInput(-1.0, 1e-6, 5.0, 5.0, z_o, 0.057 * (v_o + 1.0), 0.0, z_n))
    assert est.flight.v_o == pytest.approx(v_o)
    assert est.tau == pytest.approx(tau, abs=1e-7)
    assert est.v_i_pred == pytest.approx(v, abs=1e-6)


def _contact(plant: BallPlant, drop: float, v_p: float) -> tuple[Impact, Samples, int, int]:
    """One drop on a platform moving at constant v_p through neutral at the impact."""
    t_hit = math.sqrt(2 * drop / G) + 0.0005
    t = np.arange(0.0, 2.0, plant.tick)
    pose = np.zeros((len(t), 6))
    twist = np.zeros((len(t), 6))
    pose[:, 2] = v_p * (t - t_hit)
    twist[:, 2] = v_p
    plant.command(SetpointHorizon(t, pose, twist))
    plant.drop(drop)
    smp = plant.run(int(t_hit / plant.tick) + 120)
    det = ImpactDetector(1.0, 5, 40, plant.tick)
    out = det.step(DetectorState.initial(), smp.states())
    imp = [e for e in out.events if isinstance(e, Impact)]
    assert len(imp) == 1
    (a, b), *_ = true_contacts(smp.force)
    return imp[0], smp, a, b


@pytest.mark.parametrize(
    ("k_c", "d_c", "drop", "v_p"), [(3000, 3, 1.0, 0.0), (5000, 2, 0.5, 0.4), (2000, 4, 0.75, -0.3)]
)
def test_gravity_during_contact_correction(k_c: float, d_c: float, drop: float, v_p: float) -> None:
    """Spring-damper contact (the numpy plant): impulse - m g T gives the true outgoing
    velocity, and the impulse's moment where the ball leaves; without the gravity term
    the outgoing velocity is off by g T (~0.13 m/s, 3-4 %)."""
    plant = BallPlant(k_c=k_c, d_c=d_c)
    imp, smp, a, b = _contact(plant, drop, v_p)
    # truth: the free-flight parabolas before and after the contact (fitted to samples)
    pre, post = slice(a - 40, a), slice(b + 1, b + 41)
    z_i, v_i = free_parabola(smp.t[pre], smp.ball_z[pre], imp.t_start)
    z_true, v_true = free_parabola(smp.t[post], smp.ball_z[post], imp.t_end)
    fe = ForwardEstimator(0.057, G, 0.01)
    inp = ForwardInput(v_i, 1e-8, imp.t_start, imp.t_end, z_i, imp.impulse, imp.impulse_moment)
    est = fe.step(inp)
    assert est.flight.v_o == pytest.approx(v_true, abs=1e-6)
    assert est.flight.z_o == pytest.approx(z_true, abs=1e-6)
    naive = v_i + imp.impulse / 0.057
    assert naive - v_true == pytest.approx(G * imp.duration, rel=1e-6)
    assert abs(naive - v_true) / abs(v_true) > 0.02
    # the impulse gain hook: a sensor reading 31 % low, calibrated
    fe_low = ForwardEstimator(0.057, G, 0.01, impulse_gain=0.69)
    low = fe_low.step(
        ForwardInput(
            v_i, 1e-8, imp.t_start, imp.t_end, z_i, 0.69 * imp.impulse, 0.69 * imp.impulse_moment
        )
    )
    assert low.flight.v_o == pytest.approx(est.flight.v_o)
    assert low.flight.z_o == pytest.approx(est.flight.z_o)


def test_cor_measurement_and_filter() -> None:
    """Per-bounce COR (eq. 3.1 with the platform velocity) and the filter's behaviour."""
    e, var = CORFilter.measure(-4.0, 1e-6, 3.5, 1e-6, 0.5)
    assert e == pytest.approx((3.5 - 0.5) / (0.5 + 4.0))
    assert var > 0
    f = CORFilter(q=0.005, gate=4.0)
    s = CORFilter.initial(0.75)
    rng = np.random.default_rng(1)
    for _ in range(30):
        s, ok = f.update(s, 0.70 + 0.003 * rng.standard_normal(), 0.003**2)
        assert ok
    assert s.e == pytest.approx(0.70, abs=0.004)
    s2, ok = f.update(s, 0.95, 0.003**2)  # a merged or misdetected bounce
    assert not ok and s2.e == s.e
    s3, ok = f.update(s, math.nan, 1.0)
    assert not ok and s3.e == s.e
    # a genuinely different ball: after reset_after rejections the filter follows
    for _ in range(3):
        s, ok = f.update(s, 0.55, 0.003**2)
    assert ok and s.e == pytest.approx(0.55, abs=0.01)
