"""The thesis's lumped 1D plant (sim/lumped.py) against an independent ODE solution.

The ODE is solved with scipy, not MuJoCo: ball and plate-on-spring, the middle plate at
rest, f = max(0, k_c pen + d_c pen_dot), events at contact start (pen = 0) and end (f = 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.integrate import solve_ivp

from app.plant import Plant, SampleBatch, SetpointHorizon
from sim.lumped import (
    COARSE_PAST,
    PARK_HEIGHT,
    G,
    LumpedParams,
    LumpedPlant1D,
    bare_steps_per_second,
)


@dataclass(frozen=True)
class Bounce:
    peak: float  # N
    contact_time: float  # s
    cor_apex: float  # sqrt(apex after / drop height)
    cor: float = math.nan  # -(v_b - v_p)_out / (v_b - v_p)_in, ODE only
    cor_gap: float = math.nan  # the same, "out" where the gap opens (after the force ends)


def ode_bounce(p: LumpedParams, drop: float, fixed_plate: bool = False) -> Bounce:
    """One drop on the still middle plate, solved as an ODE (state z_b, v_b, z_p, v_p).

    z_b is the ball centre minus r_b, z_p the plate surface; pen = z_p - z_b."""

    def rhs(t: float, y: np.ndarray, contact: bool) -> list[float]:
        zb, vb, zp, vp = y
        f = p.k_c * (zp - zb) + p.d_c * (vp - vb) if contact else 0.0
        ap = 0.0 if fixed_plate else (-f - p.k_s * zp - p.d_s * vp) / p.m_p
        return [vb, f / p.m_b - G, vp, ap]

    def touch(t: float, y: np.ndarray, contact: bool) -> float:
        return float(y[2] - y[0])

    def release(t: float, y: np.ndarray, contact: bool) -> float:
        return float(p.k_c * (y[2] - y[0]) + p.d_c * (y[3] - y[1]))

    def apex(t: float, y: np.ndarray, contact: bool) -> float:
        return float(y[1])

    def leave(t: float, y: np.ndarray, contact: bool) -> float:
        return float(y[2] - y[0])

    for ev, direction in ((touch, 1), (release, -1), (apex, -1), (leave, -1)):
        ev.terminal = True  # type: ignore[attr-defined]
        ev.direction = direction  # type: ignore[attr-defined]
    kw = {"method": "DOP853", "rtol": 1e-11, "atol": 1e-13, "dense_output": True}
    fall = solve_ivp(rhs, (0, 5), [drop, 0, 0, 0], events=touch, args=(False,), **kw)
    t0, y0 = fall.t_events[0][0], fall.y_events[0][0]
    hit = solve_ivp(rhs, (t0, t0 + 1), y0, events=release, args=(True,), max_step=1e-4, **kw)
    t1, y1 = hit.t_events[0][0], hit.y_events[0][0]
    y = hit.sol(np.linspace(t0, t1, 20001))
    force = p.k_c * (y[2] - y[0]) + p.d_c * (y[3] - y[1])
    rise = solve_ivp(rhs, (t1, t1 + 5), y1, events=apex, args=(False,), **kw)
    z_apex = rise.y_events[0][0][0]
    cor = -(y1[1] - y1[3]) / (y0[1] - y0[3])
    gone = solve_ivp(rhs, (t1, t1 + 1), y1, events=leave, args=(False,), **kw).y_events[0][0]
    cor_gap = -(gone[1] - gone[3]) / (y0[1] - y0[3])
    return Bounce(
        float(force.max()), float(t1 - t0), math.sqrt(z_apex / drop), float(cor), float(cor_gap)
    )


def read_all(plant: LumpedPlant1D, until: float) -> SampleBatch:
    """Every sample up to ``until``, in one batch (paced: one read per tick)."""
    parts: list[SampleBatch] = []
    while plant.t < until - 0.5 * plant.spec.tick:
        parts.append(plant.read(until=until))
    return concat(parts)


def concat(parts: list[SampleBatch]) -> SampleBatch:
    return SampleBatch.concat(parts)


def hold_neutral(plant: LumpedPlant1D) -> None:
    h = plant.spec.tick
    plant.command(SetpointHorizon(np.array([plant.t + h, 10.0]), np.zeros((2, 6))))


def sim_bounce(p: LumpedParams, drop: float) -> tuple[Bounce, SampleBatch, slice]:
    """Drop the ball on the still platform; the first contact's figures from the samples."""
    plant = LumpedPlant1D(p, lookahead=True)
    hold_neutral(plant)
    assert plant.drop_ball(drop)
    b = plant.read(until=plant.t + 1.2)
    assert b.truth is not None
    f = b.truth.contact_force
    i0 = int(np.argmax(f > 0))
    i1 = i0 + int(np.argmax(f[i0:] == 0))  # first sample after the contact
    nxt = i1 + int(np.argmax(f[i1:] > 0)) if np.any(f[i1:] > 0) else len(f)
    apex = float(b.truth.ball_pos[i1:nxt, 2].max())  # sampled at v ~ 0: error < g h^2 / 8
    plant.close()
    return Bounce(float(f.max()), (i1 - i0) * p.timestep, math.sqrt(apex / drop)), b, slice(i0, i1)


def speed_at_gap_crossing(b: SampleBatch, i: int, after: bool) -> float:
    """The ball's speed relative to the plate where the gap z_b - z_p crosses 0,
    extrapolated under gravity from the free-flight sample ``i`` (the plate's own
    acceleration, < 0.3 m/s^2, over < 1 ms neglected): in, the next crossing; out, the
    nearest (the force ends with the ball still in the surface)."""
    assert b.truth is not None
    gap = float(b.truth.ball_pos[i, 2] - b.q[i, 2])
    v = float(b.truth.ball_vel[i, 2] - b.qd[i, 2])
    taus = np.roots([-G / 2, v, gap]).real
    tau = taus[np.argmin(np.abs(taus))] if after else taus[taus > 0].min()
    return v - G * float(tau)


def contact_cor(b: SampleBatch, c: slice) -> float:
    """-v_out / v_in of the contact ``c`` at the gap crossings: the contact's COR, free of
    the 1 ms flight's own error (semi-implicit Euler: the apex COR sqrt(apex / drop) is
    g h (1/v_in + 1/v_out) / 2 = 0.27 % low for a 1 m drop, derived)."""
    return -speed_at_gap_crossing(b, c.stop, True) / speed_at_gap_crossing(b, c.start - 1, False)


CASES = [(3000.0, 3.0), (2000.0, 2.0), (2000.0, 4.0), (5000.0, 2.0), (5000.0, 4.0), (1500.0, 1.0)]


def test_ode_reproduces_published_reference() -> None:
    """stack-notes.md, "MuJoCo contact as a linear spring-damper": exact ODE, rigid plate,
    1 m drop, 3000/3: peak 50.7 N, 12.9 ms, COR 0.713; CORs 0.756 (2000/2), 0.588
    (2000/4), 0.835 (5000/2), 0.706 (5000/4)."""
    ref = {(3000.0, 3.0): 0.713, (2000.0, 2.0): 0.756, (2000.0, 4.0): 0.588}
    ref |= {(5000.0, 2.0): 0.835, (5000.0, 4.0): 0.706}
    for (k_c, d_c), e in ref.items():
        b = ode_bounce(LumpedParams(k_c=k_c, d_c=d_c), 1.0, fixed_plate=True)
        assert b.cor == pytest.approx(e, abs=6e-4)
        if (k_c, d_c) == (3000.0, 3.0):
            assert b.peak == pytest.approx(50.7, abs=0.06)
            assert b.contact_time == pytest.approx(12.9e-3, abs=6e-5)


@pytest.mark.parametrize(("k_c", "d_c", "m_p"), [(*c, 10.0) for c in CASES] + [(3000.0, 3.0, 0.5)])
def test_drop_converges_to_the_ode(k_c: float, d_c: float, m_p: float) -> None:
    """At a 0.05 ms step the plant is the ODE: this checks the contact law, m_eff (the
    reduced mass in solref; the light 0.5 kg plate shows it: with m_b in its place the
    peak is 4.7 % low) and the sprung plate. Residual errors are first order in the step
    (semi-implicit Euler): <= 0.25 % measured, allowed 0.5 %; contact time within two
    samples of 0.05 ms."""
    p = LumpedParams(k_c=k_c, d_c=d_c, m_p=m_p, timestep=5e-5)
    ode = ode_bounce(p, 1.0)
    sim, _, _ = sim_bounce(p, 1.0)
    assert sim.peak == pytest.approx(ode.peak, rel=5e-3)
    assert sim.cor_apex == pytest.approx(ode.cor_apex, rel=5e-3)
    assert abs(sim.contact_time - ode.contact_time) <= 2 * p.timestep


@pytest.mark.parametrize(("k_c", "d_c"), CASES)
def test_drop_at_the_thesis_step(k_c: float, d_c: float) -> None:
    """At the thesis's 1 ms step the explicit contact damper lags by one step: the leading
    error is the damping per step, d_c h / (2 m_b) (2.6 % for 3000/3), and MuJoCo's COR
    comes out higher than the ODE's (stack-notes: 0.732 against 0.713). Measured over
    table 3.1's corners and table 4.1's 1500/1: COR +1.0-1.2x that figure, peak force
    +1.5-1.8x; allowed 1.5x and 2.5x plus 0.5 %. The contact time is n samples of 1 ms:
    within 1.5 samples of the ODE's. (Contact substeps off: the 1 ms step throughout.)"""
    p = LumpedParams(k_c=k_c, d_c=d_c, contact_substeps=1)
    ode = ode_bounce(p, 1.0)
    sim, _, _ = sim_bounce(p, 1.0)
    lag = d_c * p.timestep / (2 * p.m_b)
    assert abs(sim.cor_apex / ode.cor_apex - 1) <= 1.5 * lag + 5e-3
    assert abs(sim.peak / ode.peak - 1) <= 2.5 * lag + 5e-3
    assert abs(sim.contact_time - ode.contact_time) <= 1.5 * p.timestep
    assert sim.cor_apex > ode.cor_apex  # the direction of the known bias


@pytest.mark.parametrize(("k_c", "d_c"), CASES)
def test_drop_with_substeps_as_the_thesis_sampled_it(k_c: float, d_c: float) -> None:
    """Ten MuJoCo steps per 1 ms sample (the thesis's Simscape: fine integration, force
    sampled at 1 ms): the COR within 0.3 % of the ODE's (0.26 % measured), the sampled
    peak below the true one by at most the sampling bound 1 - cos(pi h / 2T) (+0.1 %),
    the contact time within one sample."""
    p = LumpedParams(k_c=k_c, d_c=d_c, substeps=10, contact_substeps=1)
    ode = ode_bounce(p, 1.0)
    sim, _, _ = sim_bounce(p, 1.0)
    assert sim.cor_apex == pytest.approx(ode.cor_apex, rel=3e-3)
    bound = 1 - math.cos(math.pi * p.timestep / (2 * ode.contact_time))
    assert -bound - 1e-3 <= sim.peak / ode.peak - 1 <= 1e-3
    assert abs(sim.contact_time - ode.contact_time) <= p.timestep


@pytest.mark.parametrize("contact_substeps", [1, 10])
def test_impulse_equals_momentum_change_plus_gravity(contact_substeps: int) -> None:
    """sum(f h) over a contact = m_b dv + m_b g T_contact (physics.md: gravity during the
    contact); exact under the sample convention (the force of sample k acts from t_k to
    t_k+1: its start state's, or on a fine tick the mean over the tick's steps)."""
    p = LumpedParams(contact_substeps=contact_substeps)
    _, b, c = sim_bounce(p, 0.75)
    assert b.truth is not None
    f = b.truth.contact_force
    v = b.truth.ball_vel[:, 2]
    n = c.stop - c.start
    impulse = float(np.sum(f[c]) * p.timestep)
    dv = v[c.stop] - v[c.start]
    assert impulse == pytest.approx(p.m_b * dv + p.m_b * G * n * p.timestep, rel=1e-9)
    # the measured wrench is the force on the platform: pushed down
    assert np.all(b.tau[c, 2] < 0)
    np.testing.assert_array_equal(b.tau[:, 2], -f)
    np.testing.assert_array_equal(b.tau[:, [0, 1, 3, 4, 5]], 0.0)


def _scripted_run(
    lookahead: bool, substeps: int = 1, contact_substeps: int = 1, t_cmd: float = 0.4
) -> SampleBatch:
    """Drop at 0.05 s, a platform plan, and a new plan issued at ``t_cmd`` (0.4 s: in
    flight; 0.376 s: inside the first contact, 0.370-0.383 s). The lookahead plant has
    already computed past it and must rewind."""
    p = LumpedParams(substeps=substeps, contact_substeps=contact_substeps)
    plant = LumpedPlant1D(p, lookahead=lookahead, chunk=0.25)
    h = plant.spec.tick
    t1 = (np.arange(1, 1501) * h).astype(np.float64)
    pose1 = np.zeros((len(t1), 6))
    pose1[:, 2] = 0.02 * np.sin(2 * np.pi * 1.5 * t1)
    plant.command(SetpointHorizon(t1, pose1))
    parts: list[SampleBatch] = []
    while plant.t < 0.05 - h / 2:
        parts.append(plant.read(until=0.05))
    plant.drop_ball(0.5)
    while True:
        b = plant.read()
        if b.t[-1] >= t_cmd - h / 2:
            keep = int(np.searchsorted(b.t, t_cmd + h / 2))
            parts.append(b.head(keep))
            break
        parts.append(b)
    t2 = (t_cmd + np.arange(1, 401) * h).astype(np.float64)
    pose2 = np.zeros((len(t2), 6))
    pose2[:, 2] = -0.03 * np.sin(np.pi * (t2 - t_cmd) / 0.4) ** 2
    twist2 = np.zeros_like(pose2)
    twist2[:, 2] = -0.03 * np.pi / 0.4 * np.sin(2 * np.pi * (t2 - t_cmd) / 0.4)
    plant.command(SetpointHorizon(t2, pose2, twist2))
    while plant.t < 1.5 - h / 2:
        parts.append(plant.read(until=1.5))
    plant.close()
    return concat(parts)


@pytest.mark.parametrize(
    ("substeps", "contact_substeps", "t_cmd"),
    [(1, 1, 0.4), (3, 1, 0.4), (1, 10, 0.4), (1, 10, 0.376), (3, 4, 0.376)],
)
def test_lookahead_equals_paced_with_rewind(
    substeps: int, contact_substeps: int, t_cmd: float
) -> None:
    """Paced (one tick per read) and lookahead (chunks in C, coarse and fine stretches,
    a rewind into a flight or into a contact) give the same samples."""
    paced = _scripted_run(False, substeps, contact_substeps, t_cmd)
    ahead = _scripted_run(True, substeps, contact_substeps, t_cmd)
    assert len(paced) == len(ahead) == 1500
    np.testing.assert_allclose(ahead.t, np.arange(1, 1501) * 1e-3, rtol=0, atol=1e-12)
    for name in ("t", "q", "qd", "tau"):
        np.testing.assert_allclose(getattr(ahead, name), getattr(paced, name), rtol=0, atol=1e-12)
    assert ahead.truth is not None and paced.truth is not None
    np.testing.assert_allclose(ahead.truth.ball_pos, paced.truth.ball_pos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ahead.truth.ball_vel, paced.truth.ball_vel, rtol=0, atol=1e-12)
    # the run is not trivial: the ball bounced, and the second plan moved the platform
    assert np.count_nonzero(paced.truth.contact_force) > 10
    assert paced.q[:, 2].min() < -0.02


CORNERS = [(2000.0, 2.0), (2000.0, 4.0), (5000.0, 2.0), (5000.0, 4.0), (3000.0, 3.0)]


def test_contact_substeps_give_the_odes_cor() -> None:
    """Table 3.1's corner contacts at the default contact substeps (10 steps per 1 ms tick
    in and near contact, free flight at 1 ms): the contact's COR (relative speeds where
    the gap crosses 0) within 0.5 % of the exact ODE's (-0.17 to -0.40 % measured, first
    order in the fine step); at 1 ms throughout +2 to +4 %. The apex COR also carries the
    1 ms flight's -0.27 % (derived in sim/lumped.py)."""
    for k_c, d_c in CORNERS:
        p = LumpedParams(k_c=k_c, d_c=d_c)
        ode = ode_bounce(p, 1.0)
        _, b, c = sim_bounce(p, 1.0)
        assert contact_cor(b, c) == pytest.approx(ode.cor_gap, rel=5e-3), (k_c, d_c)
        sim_apex = sim_bounce(p, 1.0)[0].cor_apex
        assert sim_apex == pytest.approx(ode.cor_apex, rel=8e-3), (k_c, d_c)
        _, b1, c1 = sim_bounce(p.model_copy(update={"contact_substeps": 1}), 1.0)
        assert contact_cor(b1, c1) / ode.cor_gap - 1 > 1e-2, (k_c, d_c)


@pytest.mark.parametrize(("k_c", "d_c"), CORNERS)
def test_cor_does_not_depend_on_the_contact_phase(k_c: float, d_c: float) -> None:
    """20 drops of 0.9-1.0 m start their contact at phases spread over the whole 1 ms
    step grid (the ODE's COR varies by 0.03 % over them): the apex COR's spread (max -
    min, relative) < 0.2 % with the contact substeps (<= 0.09 % measured; 0.35-0.7 %
    with 10 even steps without the shortened first step); with them off (1) > 2 %
    (3.5-7 % measured), the bounce-to-bounce scatter that a closed loop sees."""
    heights = np.linspace(0.9, 1.0, 20)
    phase = np.sqrt(2 * heights / G) / 1e-3 % 1.0
    assert np.ptp(phase) > 0.8  # the touch moments cover the step grid

    def spread(p: LumpedParams) -> float:
        cors = np.array([sim_bounce(p, h)[0].cor_apex for h in heights])
        return float(np.ptp(cors) / np.mean(cors))

    p = LumpedParams(k_c=k_c, d_c=d_c)
    assert spread(p) < 2e-3
    assert spread(p.model_copy(update={"contact_substeps": 1})) > 2e-2


def test_a_stale_hint_still_advances() -> None:
    plant = LumpedPlant1D(lookahead=True)
    plant.read(until=0.5)
    b = plant.read(until=0.2)
    assert len(b) == 1 and b.t[0] == pytest.approx(0.501)


def test_rewind_discards_samples_computed_under_the_old_plan() -> None:
    plant = LumpedPlant1D(lookahead=True)
    hold_neutral(plant)
    first = plant.read(until=0.3)
    assert first.t[-1] == pytest.approx(0.3)
    pose = np.zeros((2, 6))
    pose[:, 2] = [-0.05, -0.05]
    plant.command(SetpointHorizon(np.array([0.101, 1.0]), pose))
    again = plant.read(until=0.3)
    assert again.t[0] == pytest.approx(0.101)
    np.testing.assert_array_equal(again.q[0], first.q[100])  # state at 0.101 unchanged
    assert again.q[-1, 2] < -0.01  # the platform follows the new plan


def test_stroke_is_clamped_and_reported() -> None:
    p = LumpedParams(d_s=300.0, drive="direct")  # well damped: settles within a second
    for lookahead in (False, True):
        plant = LumpedPlant1D(p, lookahead=lookahead)
        pose = np.zeros((2, 6))
        pose[:, 2] = 0.15
        plant.command(SetpointHorizon(np.array([0.001, 0.002]), pose))
        b = read_all(plant, 2.0)
        codes = [f.code for f in b.faults]
        assert "limit.stroke" in codes
        assert b.q[-1, 2] == pytest.approx(0.1, abs=1e-4)
        assert b.q[:, 2].max() < 0.1 + 0.02  # overshoot of the plate, middle plate at 0.1
        plant.close()


def test_sprung_plate_rests_at_neutral_and_parked_ball_stays() -> None:
    for lookahead in (False, True):
        plant = LumpedPlant1D(lookahead=lookahead)
        assert isinstance(plant, Plant)
        b = read_all(plant, 1.0)
        assert b.truth is not None
        assert np.max(np.abs(b.q)) < 1e-12
        assert np.max(np.abs(b.qd)) < 1e-12
        assert np.all(b.truth.contact_force == 0.0)
        assert np.max(np.abs(b.truth.ball_pos[:, 2] - PARK_HEIGHT)) < 1e-9
        plant.reset()
        assert plant.t == 0.0
        plant.close()


def test_spec() -> None:
    plant = LumpedPlant1D()
    s = plant.spec
    assert (s.name, s.tick, s.sensing, s.dofs) == ("lumped-1d", 1e-3, "wrench", ("z",))
    assert s.limits.stroke == (0.0, 0.0, 0.1) and s.limits.tilt == 0.0
    assert s.can_drop_ball and not s.lookahead


def test_invalid_parameters_name_the_field() -> None:
    with pytest.raises(ValidationError, match="k_c"):
        LumpedParams(k_c=-1.0)
    with pytest.raises(ValidationError, match="spring_rate"):
        LumpedParams(spring_rate=1.0)  # type: ignore[call-arg]
    p = LumpedParams()
    with pytest.raises(ValidationError):
        p.k_c = 5.0


def test_parameters_the_step_cannot_resolve_are_refused() -> None:
    """sqrt(k_c / m_eff) * step <= 0.5: beyond it a 1 m drop gains energy."""
    with pytest.raises(ValidationError, match=r"k_c = 100000 is too stiff.*substeps >= 3"):
        LumpedParams(k_c=1e5)
    with pytest.raises(ValidationError, match="d_c"):
        LumpedParams(d_c=50.0)
    assert LumpedParams(k_c=1e5, substeps=3).k_c == 1e5


def test_bad_input_changes_nothing() -> None:
    plant = LumpedPlant1D(lookahead=True)
    with pytest.raises(ValueError, match="drop height"):
        plant.drop_ball(-0.1)
    with pytest.raises(ValueError, match="x = y = 0"):
        plant.drop_ball(0.5, x=0.1)
    pose = np.zeros((2, 6))
    pose[1, 2] = math.nan
    plant.command(SetpointHorizon(np.array([0.001, 0.5]), pose))
    b = plant.read(until=0.5)
    assert [f.code for f in b.faults] == ["setpoint.invalid"]
    assert np.max(np.abs(b.q)) < 1e-12
    assert b.truth is not None and np.all(b.truth.ball_pos[:, 2] == PARK_HEIGHT)
    # a command reaching before the rewind history is applied from the next tick
    plant.read(until=2.0)
    plant.command(SetpointHorizon(np.array([0.1, 0.2]), np.zeros((2, 6))))
    b = plant.read(until=2.1)
    assert [f.code for f in b.faults] == ["command.late"]
    assert b.t[0] == pytest.approx(2.001)
    # paced: the tick already stepped cannot change
    paced = LumpedPlant1D()
    paced.read()
    paced.read()
    paced.command(SetpointHorizon(np.array([0.002, 0.2]), np.zeros((2, 6))))
    assert [f.code for f in paced.read().faults] == ["command.late"]
    paced.command(SetpointHorizon(np.array([0.004, 0.2]), np.zeros((2, 6))))
    assert paced.read().faults == ()


def test_bare_rollout_rate_is_measured() -> None:
    assert bare_steps_per_second(LumpedParams(), seconds=0.05, min_wall=0.01) > 0


def test_feedforward_drive_makes_the_sprung_plate_follow_the_setpoint() -> None:
    """thesis-1d's plate rings at 2.2 Hz on its suspension; the feedforward drive inverts
    it, so the plate itself tracks a 0.4 s, 40 mm move (jerk-free, smooth-step shaped)."""
    t = 0.001 * np.arange(1, 1001)
    s = np.clip((t - 0.1) / 0.4, 0.0, 1.0)
    z = 0.04 * (10 * s**3 - 15 * s**4 + 6 * s**5)
    zd = 0.04 * (30 * s**2 - 60 * s**3 + 30 * s**4) / 0.4 * ((t > 0.1) & (t < 0.5))
    pose = np.zeros((len(t), 6))
    twist = np.zeros((len(t), 6))
    pose[:, 2], twist[:, 2] = z, zd
    errors = {}
    for drive in ("feedforward", "direct"):
        plant = LumpedPlant1D(LumpedParams(drive=drive), lookahead=True)
        plant.command(SetpointHorizon(t, pose, twist))
        b = read_all(plant, 1.0)
        errors[drive] = float(np.max(np.abs(b.q[:, 2] - np.interp(b.t, t, z))))
        plant.close()
    assert errors["feedforward"] < 0.5e-3
    assert errors["direct"] > 5e-3  # the thesis's way: the plate lags and rings


def test_feedforward_drive_clips_the_platform_stroke() -> None:
    plant = LumpedPlant1D(LumpedParams(), lookahead=False)
    pose = np.zeros((2, 6))
    pose[:, 2] = 0.15
    plant.command(SetpointHorizon(np.array([0.001, 0.002]), pose))
    b = read_all(plant, 0.01)
    assert "limit.stroke" in [f.code for f in b.faults]
    plant.close()


def test_a_coarse_stretch_ends_where_the_ball_is_foreseen_near() -> None:
    """Dropped from 0.5 m on the still platform, the ball falls for sqrt(2 h / g) = 319 ms:
    a coarse stretch rolls out to where it is foreseen near (a few ticks early: the
    margin) plus COARSE_PAST ticks, not to the end of the read. (That the samples do not
    depend on where stretches end is test_lookahead_equals_paced_with_rewind.)"""
    plant = LumpedPlant1D(LumpedParams(), lookahead=True)
    plant.drop_ball(0.5)
    state = plant._state()
    rows = plant._coarse_rows(state, plant._k, 2000)
    fall = math.sqrt(2 * 0.5 / G) / plant.spec.tick
    assert fall - 8 < rows - 1 - COARSE_PAST < fall
    plant.close()
