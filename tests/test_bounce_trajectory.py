"""Platform trajectory: the thesis's feasibility figures (physics.md) and the checked,
saturated ruckig plan, which never violates its limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from app.bounce.trajectory import (
    AxisState,
    PlatformPlan,
    TrajectoryGenerator,
    TrajectoryLimits,
    WindowRequest,
    thesis_profile_feasibility,
)
from app.constants import G

SIGMA = 0.0501  # thesis section 5.5, measured on the robot


def _integrate_thesis_profile(z_prev: float, z_ref: float, k: float) -> tuple[float, float, float]:
    """Integrate appendix B's acceleration profile numerically: -a from t0 to t1, +a from
    t1 to t3, 0 to the impact. Returns (z, v) at the impact and the lowest z."""
    p = thesis_profile_feasibility(z_prev, z_ref, 0.75, G, SIGMA, k)
    dt = 1e-6
    t = np.arange(p.t0, 0.0, dt)
    a = np.where(t < p.t1, -G, np.where(t < p.t3, G, 0.0))
    v = np.cumsum(a) * dt
    z = np.cumsum(v) * dt
    return float(z[-1]), float(v[-1]), float(z.min())


@pytest.mark.parametrize(
    ("z_prev", "z_ref", "k", "v_p", "lowest", "full", "dt", "feasible"),
    [
        # physics.md, "Feasibility figures to reproduce" (a_max = g, e = 0.75, σ = 0.0501 s)
        (0.2, 0.2, 1.0, 0.283, -0.0183, 0.330, 0.404, True),
        (0.2, 0.2, 2.0, 0.283, -0.0324, 0.488, 0.404, False),  # the thesis prints 0.411 s
        (0.5, 0.5, 1.0, 0.447, -0.033, 0.422, 0.639, True),
        (0.5, 0.5, 2.0, 0.447, -0.055, 0.591, 0.639, True),
    ],
)
def test_thesis_feasibility_figures(
    z_prev: float,
    z_ref: float,
    k: float,
    v_p: float,
    lowest: float,
    full: float,
    dt: float,
    feasible: bool,
) -> None:
    p = thesis_profile_feasibility(z_prev, z_ref, 0.75, G, SIGMA, k)
    assert p.v_p == pytest.approx(v_p, abs=5e-4)
    assert p.z_lowest == pytest.approx(lowest, abs=5e-4)
    assert p.t_full == pytest.approx(full, abs=1e-3)
    assert p.t_half == pytest.approx(full / 2, abs=1e-3)
    assert p.dt == pytest.approx(dt, abs=1e-3)
    assert p.feasible is feasible
    # appendix B's sign slip fixed: the first half moves down, z1 halfway to z2
    assert p.v1 < 0 and p.z1 == pytest.approx(p.z_lowest / 2)
    # the profile, integrated, meets the ball at neutral with v_p
    z0, v0, zmin = _integrate_thesis_profile(z_prev, z_ref, k)
    assert z0 == pytest.approx(0.0, abs=1e-5)
    assert v0 == pytest.approx(p.v_p, abs=1e-4)
    assert zmin == pytest.approx(p.z_lowest, abs=1e-5)


LIM = TrajectoryLimits(-0.095, 0.095, 2.0, 20.0, 1000.0)


def _check_limits(plan: PlatformPlan, lim: TrajectoryLimits, start: AxisState) -> None:
    t = np.arange(plan.t0, plan.t_rest + 0.05, 1e-4)
    z, v, a = plan.sample(t)
    assert np.all(z >= lim.z_min - 1e-9) and np.all(z <= lim.z_max + 1e-9)
    assert np.all(np.abs(v) <= lim.v_max + 1e-9)
    assert np.all(np.abs(a) <= lim.a_max + 1e-6)
    # continuous with the state it starts from, at rest at neutral at the end
    z0, v0, a0 = plan.sample(np.array([plan.t0]))
    assert (z0[0], v0[0], a0[0]) == pytest.approx((start.z, start.v, start.a), abs=1e-9)
    ze, ve, ae = plan.sample(np.array([plan.t_rest + 1.0]))
    assert (ze[0], ve[0], ae[0]) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    # and the exact extrema cover the sampled ones
    assert plan.z_lo <= z.min() + 1e-12 and plan.z_hi >= z.max() - 1e-12


starts = st.tuples(st.floats(-0.06, 0.06), st.floats(-1.5, 1.5), st.floats(-20.0, 20.0))


@settings(max_examples=150, deadline=None)
@given(
    start=starts,
    v_p=st.floats(-2.5, 2.5),
    lead=st.floats(0.02, 1.0),
    before=st.floats(0.0, 0.1),
    contact=st.floats(0.0, 0.03),
)
def test_plan_never_violates_limits(
    start: tuple[float, float, float], v_p: float, lead: float, before: float, contact: float
) -> None:
    z, v, a = start
    # a start it can stop from within the stroke (jerk-limited braking)
    brake = v * v / (2 * LIM.a_max) + abs(v) * (LIM.a_max + abs(a)) / LIM.j_max
    assume(abs(z) + brake + 0.01 < LIM.z_max)
    s = AxisState(z, v, a)
    gen = TrajectoryGenerator(LIM)
    res = gen.step(WindowRequest(1.0, s, 1.0 + lead, v_p, before, before + contact))
    plan = res.plan
    _check_limits(plan, LIM, s)
    if res.feasible:
        t_hit = 1.0 + lead
        tw = np.linspace(plan.t3, plan.t4, 8)[:-1]  # the window, its end belongs to the return
        _zw, vw, aw = plan.sample(tw)
        assert np.allclose(vw, res.v_p_commanded, atol=1e-9) and np.allclose(aw, 0.0)
        assert plan.sample(np.array([t_hit]))[0][0] == pytest.approx(0.0, abs=1e-9)
        assert abs(res.v_p_commanded) <= abs(v_p) + 1e-12
        assert res.v_p_commanded * v_p >= 0.0
    if res.saturated and res.feasible and res.v_p_commanded != 0.0:
        # the saturation is close to the largest reachable velocity
        more = gen.build(
            WindowRequest(1.0, s, 1.0 + lead, res.v_p_commanded * 1.01, before, before + contact)
        )
        assert not more.feasible


def test_reachable_plan_is_not_saturated() -> None:
    gen = TrajectoryGenerator(LIM)
    res = gen.step(WindowRequest(0.0, AxisState(0.0, 0.0), 0.5, 0.6, 0.02, 0.035))
    assert res.feasible and not res.saturated and res.v_p_commanded == 0.6


def test_saturation_returns_a_reachable_plan() -> None:
    """Drop 0.25 m, reference 1 m: the wanted velocity exceeds the stroke; the plan keeps
    the largest reachable one (the ball climbs over several bounces) instead of none."""
    v_i = -math.sqrt(2 * G * 0.25)
    v_ref = math.sqrt(2 * G * 1.0)
    v_want = (v_ref + 0.75 * v_i) / 1.75
    lim = TrajectoryLimits(-0.095, 0.095, 3.0, G, 1000.0)
    gen = TrajectoryGenerator(lim)
    res = gen.step(WindowRequest(0.0, AxisState(0.0, 0.0), 0.4, v_want, 0.02, 0.035))
    assert res.saturated and res.feasible
    assert 0.3 < res.v_p_commanded < v_want
    assert "stroke" in res.reason
    _check_limits(res.plan, lim, AxisState(0.0, 0.0))


def test_no_time_falls_back_to_rest() -> None:
    """The window would begin before the plan does: not even v_p = 0 fits. The plan goes
    to rest at neutral, reported infeasible."""
    gen = TrajectoryGenerator(LIM)
    s = AxisState(0.05, -0.5, 0.0)
    res = gen.step(WindowRequest(0.0, s, 0.01, 0.5, 0.02, 0.035))
    assert not res.feasible and res.saturated and res.v_p_commanded == 0.0
    _check_limits(res.plan, LIM, s)


def test_bad_limits_are_rejected() -> None:
    with pytest.raises(ValueError, match="stroke"):
        TrajectoryGenerator(TrajectoryLimits(0.01, 0.1, 1.0, 10.0, 100.0))
    with pytest.raises(ValueError, match="jerk"):
        TrajectoryGenerator(TrajectoryLimits(-0.1, 0.1, 1.0, 10.0, 0.0))


def test_saturation_is_close_even_when_little_speed_is_reachable() -> None:
    """From rest with 47 ms to the hit, hardly any speed is reachable: the saturated
    velocity is still within 1 % of the largest feasible one (16 halvings of [0, v_p]
    alone left it 2.2 % short; now 0.1 %)."""
    gen = TrajectoryGenerator(LIM)
    s = AxisState(0.0, 0.0, 0.0)
    req = WindowRequest(1.0, s, 1.0 + 0.046875, 1.0, 0.0390625, 0.0390625)
    res = gen.step(req)
    assert res.saturated and res.feasible and 0.0 < res.v_p_commanded < 0.01
    more = gen.build(
        WindowRequest(1.0, s, 1.0 + 0.046875, res.v_p_commanded * 1.01, 0.0390625, 0.0390625)
    )
    assert not more.feasible


def test_one_instant_is_the_sampled_state() -> None:
    """``at`` (the commanded start state of the next plan) is ``sample`` at one instant,
    to the bit, before the plan, inside every phase and after the rest."""
    gen = TrajectoryGenerator(LIM)
    plan = gen.build(WindowRequest(0.0, AxisState(0.01, -0.3, 5.0), 0.5, 0.6, 0.02, 0.035))
    times = np.linspace(plan.t0 - 0.01, plan.t_rest + 0.01, 301)
    times = np.concatenate([times, plan.motion.t])  # the phase boundaries themselves
    z, v, a = plan.sample(times)
    for k, t in enumerate(times):
        assert plan.at(float(t)) == (z[k], v[k], a[k])


def test_extrema_bound_the_sampled_positions() -> None:
    """The analytic extrema hold every sampled position and are reached (to the
    sampling's resolution)."""
    gen = TrajectoryGenerator(LIM)
    plan = gen.build(WindowRequest(0.0, AxisState(0.02, 0.4, -3.0), 0.45, 0.7, 0.02, 0.035))
    z, _v, _a = plan.sample(np.linspace(plan.t0, plan.t_rest, 20001))
    assert plan.z_lo <= z.min() and z.max() <= plan.z_hi
    assert z.min() == pytest.approx(plan.z_lo, abs=1e-6)
    assert z.max() == pytest.approx(plan.z_hi, abs=1e-6)


def test_early_failure_still_builds_the_fallback() -> None:
    """A check that fails before any motion exists (here the velocity limit) gives the
    plan to rest at neutral, naming the check."""
    gen = TrajectoryGenerator(LIM)
    s = AxisState(0.01, 0.2, 0.0)
    plan = gen.build(WindowRequest(0.0, s, 0.5, 2.5, 0.02, 0.035))
    assert not plan.feasible and plan.reason == "velocity" and plan.v_p == 0.0
    assert plan.at(0.0) == pytest.approx((0.01, 0.2, 0.0))
    assert plan.at(plan.t_rest + 1.0) == (0.0, 0.0, 0.0)


def test_sampling_increasing_times_is_sampling() -> None:
    """``sample_increasing`` (the horizon's tick grid) is ``sample`` to the bit, before
    the plan, on the phase boundaries and after the rest."""
    gen = TrajectoryGenerator(LIM)
    plan = gen.build(WindowRequest(0.0, AxisState(0.01, -0.3, 5.0), 0.5, 0.6, 0.02, 0.035))
    times = np.unique(
        np.concatenate([np.linspace(plan.t0 - 0.01, plan.t_rest + 0.01, 301), plan.motion.t])
    )
    for got, want in zip(plan.sample_increasing(times), plan.sample(times), strict=True):
        assert np.array_equal(got, want)
