"""The simulated T-Flex's drawn world: the nominal profile is the ideal plant, a seed
reproduces its world and the draws stay in their ranges, the drive's joint rates from the
quantised encoders stay near the true rates, the ball's drag and COR are what the plant
shows against independent ground truth (scipy, a rigid-plate MuJoCo bounce), and a ball
swap draws another ball."""

from __future__ import annotations

import itertools
import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from app.constants import G
from app.plants import make_plant, params_model
from sim.hexapod import HexapodPlant
from sim.hexapod_model import AIR_DENSITY, BALL_RADIUS, contact_solref
from sim.hexapod_params import HexapodParams
from sim.hexapod_sensors import HexapodSensors, TrueSamples
from sim.hexapod_world import (
    BALL_CD_RANGE,
    BALL_COR_RANGE,
    BALL_MASS_RANGE,
    COR_FLOOR,
    JOINT_OFFSET_MAX,
    MASS_SPREAD,
    NOMINAL_BALL,
    STIFFNESS_SPREAD,
    Ball,
    World,
    contact_damping_for,
    draw_world,
)


# ---------------------------------------------------------------- the world's draws
def test_nominal_profile_is_the_ideal_world_whatever_the_seed() -> None:
    a = HexapodPlant(HexapodParams(profile="nominal", seed=0))
    b = HexapodPlant(HexapodParams(profile="nominal", seed=9))
    assert a.world.robot.ideal and a.world.ball == NOMINAL_BALL
    assert a.world.sample_jitter == 0.0 and a.world.qd_filter_hz is None
    assert a.mjcf == b.mjcf  # the seed picks only the sensor noise


def test_joint_offsets_move_the_platform_the_encoders_do_not_see() -> None:
    """At rest the servo holds the encoders at zero, so the cranks stand at their offsets
    and the platform at ``J^-1 offset`` (``qd = J xi``, app.tflex.kinematics), while the
    station's kinematics of the encoders says neutral."""
    from app.tflex.kinematics import jacobian

    plant = HexapodPlant(HexapodParams(profile="realistic", seed=3, torque_noise=0.0))
    b = plant.read()
    assert b.truth is not None
    offset = np.array(plant.world.robot.joint_offset)
    want = np.linalg.solve(jacobian(plant.desc, np.zeros(6)), offset)
    # the encoders: ~0 (the servo's error under the masses its feedforward does not know)
    assert np.abs(b.q).max() < 0.01 * np.abs(offset).max()
    got = b.truth.platform_pose[0]
    assert np.abs(got - want).max() < 0.05 * np.abs(want).max()


def test_a_seed_reproduces_its_world_and_two_seeds_differ() -> None:
    a = HexapodPlant(HexapodParams(profile="realistic", seed=4))
    b = HexapodPlant(HexapodParams(profile="realistic", seed=4))
    c = HexapodPlant(HexapodParams(profile="realistic", seed=5))
    assert a.world == b.world and a.mjcf == b.mjcf
    assert c.world.robot != a.world.robot and c.world.ball != a.world.ball
    assert c.mjcf != a.mjcf
    # the sensing keeps the nominal description: the plant's desc is the station's
    assert a.desc == c.desc == HexapodPlant().desc


def _in_range(world: World) -> None:
    r, b = world.robot, world.ball
    for s in (*r.crank_mass, *r.rod_mass, r.platform_mass):
        assert 1 - MASS_SPREAD <= s <= 1 + MASS_SPREAD
    for s in r.flex_stiffness:
        assert 1 - STIFFNESS_SPREAD <= s <= 1 + STIFFNESS_SPREAD
    assert max(abs(x) for x in r.joint_offset) <= JOINT_OFFSET_MAX
    assert BALL_MASS_RANGE[0] <= b.mass <= BALL_MASS_RANGE[1]
    assert BALL_COR_RANGE[0] <= b.cor <= BALL_COR_RANGE[1]
    assert BALL_CD_RANGE[0] <= b.cd <= BALL_CD_RANGE[1]
    # felt wear: the COR stays within 0.70-0.80 for the ball's whole life
    assert COR_FLOOR <= b.cor_at(1e9) <= b.cor_at(3600.0) <= b.cor


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), ball_draw=st.integers(0, 1000))
def test_every_draw_is_within_its_range(seed: int, ball_draw: int) -> None:
    _in_range(draw_world("realistic", seed, ball_draw))


def test_draws_cover_their_ranges() -> None:
    """Not all at one end: over 400 seeds each draw spans most of its range."""
    ws = [draw_world("realistic", s) for s in range(400)]
    masses = [w.ball.mass for w in ws]
    cors = [w.ball.cor for w in ws]
    offsets = [w.robot.joint_offset[0] for w in ws]
    span = BALL_MASS_RANGE[1] - BALL_MASS_RANGE[0]
    assert max(masses) - min(masses) > 0.9 * span
    assert max(cors) - min(cors) > 0.9 * (BALL_COR_RANGE[1] - BALL_COR_RANGE[0])
    assert max(offsets) - min(offsets) > 1.8 * JOINT_OFFSET_MAX


def test_profile_is_a_plant_parameter_of_the_registry() -> None:
    model = params_model("hexapod")
    assert {"profile", "seed", "ball_draw", "sample_jitter", "qd_filter_hz"} <= set(
        model.model_fields
    )
    plant = make_plant("hexapod", {"profile": "realistic", "seed": 11})
    assert isinstance(plant, HexapodPlant)
    assert plant.world == draw_world("realistic", 11)
    with pytest.raises(ValueError, match="profile"):
        model(profile="ideal")
    with pytest.raises(ValueError, match="contact_damping or ball_cor"):
        model(contact_damping=3.0, ball_cor=0.75)


def test_the_parameters_set_win_over_the_draw() -> None:
    p = HexapodPlant(HexapodParams(profile="realistic", seed=2, ball_mass=0.058, ball_cd=0.5))
    assert p.ball_now.mass == 0.058 and p.ball_now.cd == 0.5
    assert p.ball_now.cor == draw_world("realistic", 2).ball.cor


# ---------------------------------------------------------------- the drive's joint rates
def _sine_samples(j: np.ndarray, amp: float, f: float, tick: float) -> TrueSamples:
    """True joint samples of q = amp sin(2 pi f t) on every axis (phases apart)."""
    t = j * tick
    ph = np.arange(6) * 0.7
    w = 2 * math.pi * f
    q = amp * np.sin(w * t[:, None] + ph)
    qd = amp * w * np.cos(w * t[:, None] + ph)
    n = len(j)
    z = np.zeros((n, 3))
    return TrueSamples(j, np.zeros((n, 1)), q, qd, np.zeros((n, 6)), np.zeros(n), z, z, z)


@pytest.mark.parametrize("jitter", [0.0, 20e-6])
def test_joint_rate_from_the_quantised_encoders_is_near_the_true_rate(jitter: float) -> None:
    """A 5 Hz, 0.05 rad motion. The drive's rate is the true rate delayed by the
    filter's lag ``T/2 + a T / (1 - a)`` (module docstring) up to: the lag's curvature
    error (``|qddd| lag^2 / 2``), the quantisation (``2 res / T``) and the jitter (the
    rate latched at most ``3 sigma`` off its tick: ``3 sigma |qdd|``, with 5 % for the
    filtered slope)."""
    p = HexapodParams(profile="realistic", sample_jitter=jitter, qd_filter_hz=250.0)
    sens = HexapodSensors(p, HexapodPlant(p).desc, draw_world("realistic", 0))
    tick, amp, f = p.tick, 0.05, 5.0
    j = np.arange(2000)
    s = _sine_samples(j, amp, f, tick)
    batch = sens.measure(s.take(slice(1000, None)), s, ())
    assert batch.qd.shape == (1000, 6)
    a = math.exp(-2 * math.pi * 250.0 * tick)
    lag = tick / 2 + a * tick / (1 - a)
    late = _sine_samples(j[1000:], amp, f, tick)  # truth at t - lag
    w = 2 * math.pi * f
    t = j[1000:] * tick - lag
    truth = amp * w * np.cos(w * t[:, None] + np.arange(6) * 0.7)
    err = np.abs(batch.qd - truth)
    bound = amp * w**3 * lag**2 / 2 + 2 * 13e-9 / tick + 3 * jitter * amp * w**2 * 1.05 + 1e-4
    assert err.max() <= bound
    # and it is the delayed rate, not the exact one: the lag shows
    assert np.abs(batch.qd - late.qd).max() > 0.5 * amp * w**2 * lag


def test_joint_rates_are_the_same_in_paced_and_lookahead_reads() -> None:
    """The rate filter reads back the kept samples: a paced plant (one tick a read)
    and a lookahead one (whole stretches) report the same rates while the platform moves."""
    from app.plant import SetpointHorizon

    params = HexapodParams(profile="realistic", seed=7)
    hz = SetpointHorizon(
        np.array([0.05, 0.15, 0.25]),
        np.array([[0, 0, 0, 0, 0, 0], [0, 0, -0.01, 0, 0, 0.02], [0.0] * 6]),
    )
    paced, ahead = HexapodPlant(params), HexapodPlant(params, lookahead=True)
    paced.command(hz)
    ahead.command(hz)
    qd_p = np.concatenate([paced.read().qd for _ in range(300)])
    qd_a = np.concatenate([ahead.read(until=0.299).qd])
    assert qd_a.shape == qd_p.shape == (300, 6)
    assert np.abs(qd_p).max() > 0.01  # it moved
    np.testing.assert_array_equal(qd_p, qd_a)


# ---------------------------------------------------------------- the ball
def _first_contact(F: np.ndarray) -> tuple[int, int]:
    on = np.flatnonzero(np.diff((F > 0).astype(int)))
    return int(on[0]) + 1, int(on[1]) + 1


@pytest.mark.parametrize("seed, extra_cd", [(3, 0.0), (8, 4.0)])
def test_launched_ball_apex_against_scipy_with_quadratic_drag(seed: int, extra_cd: float) -> None:
    """The drawn ball bounces off the platform; from its true speed leaving the contact,
    its apex against scipy's integration of ``m z'' = -m g - 1/2 rho C_d A |z'| z'`` (the
    drawn mass and C_d), and the drag-free apex is clearly off (the check can fail).
    A 0.25 ms physics step keeps MuJoCo's semi-implicit Euler within ~0.4 mm
    (``v0 dt / 2``)."""
    p = HexapodParams(profile="realistic", seed=seed, tube_drag_cd=extra_cd, timestep=0.00025)
    plant = HexapodPlant(p, lookahead=True)
    plant.drop_ball(1.0)
    ts = [plant.read(until=t - 0.001).truth for t in (0.4, 0.8, 1.2, 1.6)]
    truth = [t for t in ts if t is not None]
    z = np.concatenate([t.ball_pos[:, 2] for t in truth])
    vz = np.concatenate([t.ball_vel[:, 2] for t in truth])
    F = np.concatenate([t.contact_force for t in truth])
    _, k1 = _first_contact(F)
    z0, v0 = z[k1], vz[k1]
    ball = plant.ball_now
    cd = ball.cd + extra_cd
    c = 0.5 * AIR_DENSITY * cd * math.pi * BALL_RADIUS**2 / ball.mass

    def rhs(_t: float, y: np.ndarray) -> list[float]:
        return [y[1], -G - c * abs(y[1]) * y[1]]

    def top(_t: float, y: np.ndarray) -> float:
        return float(y[1])

    top.terminal = True  # type: ignore[attr-defined]
    sol = solve_ivp(rhs, (0, 2), [z0, v0], events=top, rtol=1e-10, atol=1e-12)
    apex_true = float(sol.y_events[0][0][0])
    k_apex = k1 + int(np.argmax(vz[k1:] <= 0))
    apex_sim = float(z[k1 : k_apex + 2].max())
    assert apex_sim == pytest.approx(apex_true, abs=6e-4)
    drag_free = z0 + v0**2 / (2 * G)
    assert drag_free - apex_true > 5 * 6e-4  # the drag matters at this height


def _rigid_plate_cor(stiffness: float, damping: float, mass: float, dt: float) -> float:
    """A ball on a slide onto a fixed plate in MuJoCo with the plant's contact (the pair's
    solref and solimp, Euler, the step ``dt``), at 3 m/s over 8 contact onsets within a
    step: the mean of ``-v_out / v_in``."""
    xml = f"""<mujoco><option timestep="{dt}" integrator="Euler" gravity="0 0 -{G}">
      <flag warmstart="disable"/></option><worldbody>
      <geom name="plate" type="box" size="0.1 0.1 0.01" pos="0 0 -0.01" contype="0"
            conaffinity="0"/>
      <body name="ball" pos="0 0 {BALL_RADIUS}"><joint type="slide" axis="0 0 1"/>
      <geom name="ball" type="sphere" size="{BALL_RADIUS}" mass="{mass}" contype="0"
            conaffinity="0"/></body></worldbody>
      <contact><pair geom1="ball" geom2="plate" condim="1"
        solref="{contact_solref(stiffness, damping, mass)}"
        solimp="0.0001 0.0001 0.001 0.5 2"/></contact></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    v = 3.0
    out = []
    for i in range(8):
        mujoco.mj_resetData(m, d)
        d.qpos[0] = BALL_RADIUS + (i + 0.5) / 8 * v * dt
        d.qvel[0] = -v
        v_in = v_out = math.nan
        for _ in range(round(0.05 / dt)):
            before = float(d.qvel[0])
            mujoco.mj_step(m, d)
            if d.ncon and math.isnan(v_in):
                v_in = before  # the speed as the contact starts
            if not d.ncon and not math.isnan(v_in):
                v_out = float(d.qvel[0])  # and as it ends
                break
        out.append(-v_out / v_in)
    return float(np.mean(out))


@pytest.mark.parametrize("cor", [0.70, 0.75, 0.80])
def test_contact_damping_gives_the_drawn_cor_on_a_rigid_plate(cor: float) -> None:
    mass = 0.0575
    d = contact_damping_for(cor, 5000.0, mass)
    # the closed form lets the contact pull at its end, MuJoCo's does not: 0.003-0.011 high
    assert _rigid_plate_cor(5000.0, d, mass, 0.001) == pytest.approx(cor, abs=0.015)


def test_felt_wear_lowers_the_cor_in_steps_and_the_plant_follows() -> None:
    ball = Ball(mass=0.057, cor=0.78, wear=0.02, cd=0.55)
    assert ball.cor_at(0.0) == ball.cor
    cors = [ball.cor_at(h * 3600.0) for h in range(10)]
    assert all(a > b for a, b in itertools.pairwise(cors))
    assert cors[-1] > ball.cor - ball.wear
    plant = HexapodPlant(HexapodParams(profile="realistic", seed=1))
    plant._life.ball = ball  # a ball that wears fast, a wear step of 20 ms: the plant's stepping
    plant._life.wear_ticks = 20
    plant.read()
    solref0 = plant._m.pair_solref[0].copy()
    cor0 = plant.cor_now
    for _ in range(15):
        plant.read()
    assert plant.cor_now == cor0 and plant._m.pair_solref[0][1] == solref0[1]  # held
    for _ in range(10):
        plant.read()
    assert plant.cor_now < cor0
    assert plant._m.pair_solref[0][1] != solref0[1]  # the damping moved with the COR


def test_ball_swap_draws_another_ball_only_between_runs() -> None:
    plant = HexapodPlant(HexapodParams(profile="realistic", seed=6))
    first = plant.ball_now
    second = plant.swap_ball()
    assert second != first and second == draw_world("realistic", 6, 1).ball
    assert plant.ball_now == second and plant.cor_now == second.cor
    assert plant.swap_ball(0) == first  # the box's first ball again
    assert f'mass="{first.mass}"' in plant.mjcf
    plant.drop_ball(0.3)
    for _ in range(5):
        plant.read()
    with pytest.raises(ValueError, match="in play"):
        plant.swap_ball()
    plant.reset()
    plant.swap_ball(3)
    assert plant.ball_now == draw_world("realistic", 6, 3).ball


def test_the_builtin_scenarios_say_their_world() -> None:
    """Every built-in hexapod scenario names its profile; a plant that names none is a
    drawn world."""
    from app.headless.scenarios import BUILTIN_SCENARIOS

    assert HexapodParams().profile == "realistic"
    assert not HexapodPlant().world.robot.ideal
    hexapod = {n: s for n, s in BUILTIN_SCENARIOS.items() if s.plant == "hexapod"}
    profiles = {n: s.plant_params["profile"] for n, s in hexapod.items()}
    assert profiles == {
        "hexapod-1d": "nominal",
        "hexapod-2d": "nominal",
        "hexapod-3d": "nominal",
        "weights": "nominal",
        "hexapod-1d-realistic": "realistic",
        "hexapod-2d-realistic": "realistic",
    }
