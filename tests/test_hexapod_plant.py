"""The MuJoCo T-Flex plant in its nominal profile (the controller's own model): servo,
sensors, ball, drag, the lookahead rewind, and each plant fault changing what it should and
nothing else. The drawn world: tests/test_hexapod_world.py."""

from __future__ import annotations

import math

import numpy as np
import pydantic
import pytest

from app.bounce.ballistics import fall
from app.constants import G
from app.plant import Plant, SampleBatch, SetpointHorizon
from app.tflex.wrench import ActuatorWrenchSensing
from sim.hexapod import HexapodPlant
from sim.hexapod_model import AIR_DENSITY, BALL_MASS, BALL_RADIUS
from sim.hexapod_params import HexapodParams

QUIET = {"torque_noise": 0.0, "torque_resolution": 0.0, "encoder_resolution": 0.0}


def cat(batches: list[SampleBatch]) -> dict[str, np.ndarray]:
    out = {k: np.concatenate([getattr(b, k) for b in batches]) for k in ("t", "q", "qd", "tau")}
    for k in ("ball_pos", "ball_vel", "contact_force", "platform_pose"):
        out[k] = np.concatenate([getattr(b.truth, k) for b in batches])
    return out


def run(
    params: dict | None = None, T: float = 1.0, drop: float | None = None, chunk: float = 0.25
) -> tuple[dict[str, np.ndarray], HexapodPlant]:
    plant = HexapodPlant(HexapodParams(**{"profile": "nominal", **(params or {})}), lookahead=True)
    if drop is not None:
        plant.drop_ball(drop)
    bs = []
    chunk = min(chunk, T)
    t = chunk
    while t <= T + 1e-9:
        bs.append(plant.read(until=t - 0.001))
        t += chunk
    return cat(bs), plant


def wrench(r: dict[str, np.ndarray]) -> np.ndarray:
    b = SampleBatch(r["t"], r["q"], r["qd"], r["tau"])
    return ActuatorWrenchSensing()(b).wrench


def contacts(F: np.ndarray) -> list[tuple[int, int]]:
    on = (F > 0).astype(int)
    e = np.flatnonzero(np.diff(on))
    return [(a + 1, b + 1) for a, b in zip(e[::2], e[1::2], strict=False)]


@pytest.fixture(scope="module")
def nominal() -> dict[str, np.ndarray]:
    return run(drop=0.3, T=1.0)[0]


def test_is_a_plant_with_joint_sensing() -> None:
    p = HexapodPlant(HexapodParams(profile="nominal"))
    assert isinstance(p, Plant)
    assert p.spec.sensing == "joint" and p.spec.can_drop_ball


def test_servo_holds_neutral_within_micrometres() -> None:
    r, _ = run(T=0.5)
    late = r["platform_pose"][r["t"] > 0.2]
    assert np.abs(late[:, :3]).max() < 3e-6
    assert np.abs(late[:, 3:]).max() < 1e-5


def test_model_matches_the_plant_at_rest() -> None:
    r, _ = run(QUIET, T=0.5)
    w = wrench(r)[r["t"] > 0.2]
    assert np.abs(w[:, :3]).max() < 0.03  # N, of a 9 N platform weight
    assert np.abs(w[:, 3:]).max() < 0.003  # Nm


def test_known_static_load_recovered_from_the_torques() -> None:
    plant = HexapodPlant(HexapodParams(profile="nominal", **QUIET), lookahead=True)
    sens = ActuatorWrenchSensing()
    s0 = sens(plant.read(until=0.199))
    w0 = s0.wrench[s0.t > 0.1].mean(0)
    plant.place_load(0.2, 0.05, -0.03)
    s1 = sens(plant.read(until=0.6))
    s = sens(plant.read(until=1.0))
    assert s1.t[0] == pytest.approx(0.2) and s.t[-1] == pytest.approx(1.0)
    late = s.wrench[s.t > 0.8].mean(0) - w0
    assert -late[2] / G == pytest.approx(0.2, rel=5e-3)
    x, y = -late[4] / late[2], late[3] / late[2]
    assert math.hypot(x - 0.05, y + 0.03) < 5e-4


def test_sensors_are_quantised() -> None:
    r, _ = run(T=0.1)
    q = r["q"] / 13e-9
    tau = r["tau"] / 6e-3
    assert np.allclose(q, np.round(q), atol=1e-6)
    assert np.allclose(tau, np.round(tau), atol=1e-6)
    # torque noise about 18.5 mNm RMS around the slowly varying holding torque
    assert np.std(np.diff(r["tau"], axis=0)) / math.sqrt(2) == pytest.approx(18.5e-3, rel=0.15)


def test_ball_bounce_cor_contact_time_and_impulse(nominal: dict[str, np.ndarray]) -> None:
    r = nominal
    a, b = contacts(r["contact_force"])[0]
    v_in, v_out = r["ball_vel"][a - 1, 2], r["ball_vel"][b, 2]
    assert v_in == pytest.approx(-math.sqrt(2 * G * 0.3), rel=0.02)
    assert 0.70 < -v_out / v_in < 0.80
    assert 5 <= b - a <= 14  # ms: a contact of ~10 ms
    J_true = r["contact_force"][a:b].sum() * 0.001
    assert J_true == pytest.approx(
        BALL_MASS * (v_out - v_in) + BALL_MASS * G * (b - a) * 1e-3, rel=0.05
    )
    # through the motors alone (the estimate lags one tick)
    J_est = -wrench(r)[a - 2 : b + 4, 2].sum() * 0.001
    assert J_est == pytest.approx(J_true, rel=0.03)


@pytest.mark.parametrize("extra_cd", [0.0, 3.0])
def test_air_drag_in_the_tube(extra_cd: float) -> None:
    """The arrival speed after a 1 m fall against the closed form with quadratic drag."""
    r, _ = run({"tube_drag_cd": extra_cd}, T=0.6, drop=1.0, chunk=0.3)
    a, _ = contacts(r["contact_force"])[0] if contacts(r["contact_force"]) else (None, None)
    z = r["ball_pos"][:, 2]
    k = int(np.argmax(z < 0.2)) if a is None else a - 1
    cd = 0.55 + extra_cd
    v_t = math.sqrt(BALL_MASS * G / (0.5 * AIR_DENSITY * cd * math.pi * BALL_RADIUS**2))
    _, v = fall(1.0 - z[k], G, v_t)
    assert r["ball_vel"][k, 2] == pytest.approx(v, rel=2e-3)


def test_paced_and_lookahead_see_the_same_samples_after_a_rewind() -> None:
    params = HexapodParams(profile="nominal", seed=3)
    t0 = 0.3
    hz = SetpointHorizon(
        np.array([t0, 0.4, 0.5]),
        np.array([[0, 0, 0, 0, 0, 0], [0, 0, -0.01, 0, 0, 0], [0, 0, 0, 0, 0, 0.0]]),
    )
    paced = HexapodPlant(params)
    paced.drop_ball(0.2)
    pb = []
    while not pb or pb[-1].t[-1] < t0 - 0.0015:
        pb.append(paced.read())
    paced.command(hz)
    while pb[-1].t[-1] < 0.6 - 0.0005:
        pb.append(paced.read())
    ahead = HexapodPlant(params, lookahead=True)
    ahead.drop_ball(0.2)
    first = ahead.read(until=0.6)
    ahead.command(hz)  # samples from t0 on are recomputed under the new setpoints
    second = ahead.read(until=0.6)
    assert second.t[0] == pytest.approx(t0)
    a = cat([first.head(int(np.searchsorted(first.t, t0 - 1e-9))), second])
    p = cat(pb)
    assert np.array_equal(a["t"], p["t"])
    for k in ("q", "qd", "tau", "ball_pos", "contact_force"):
        assert np.array_equal(a[k], p[k]), k
    assert p["platform_pose"][p["t"] > 0.42, 2].min() < -0.005  # the new setpoints acted


def test_fault_impulse_gain_scales_only_the_contact(nominal: dict[str, np.ndarray]) -> None:
    r, _ = run({"impulse_gain": 0.69}, drop=0.3, T=1.0)
    for k in ("q", "qd", "ball_pos", "contact_force"):
        assert np.array_equal(r[k], nominal[k]), k
    F = nominal["contact_force"]
    near = np.convolve(F > 0, np.ones(3), "same") > 0
    assert np.array_equal(r["tau"][~near], nominal["tau"][~near])
    a, b = contacts(F)[0]
    J0 = -wrench(nominal)[a - 2 : b + 4, 2].sum()
    J1 = -wrench(r)[a - 2 : b + 4, 2].sum()
    ratio = J1 / J0
    assert ratio == pytest.approx(0.69, abs=0.01)


def test_fault_latency_delays_the_sensors_only(nominal: dict[str, np.ndarray]) -> None:
    r, _ = run({"latency": 0.005}, drop=0.3, T=1.0)
    assert np.array_equal(r["ball_pos"], nominal["ball_pos"])
    assert np.array_equal(r["q"][5:], nominal["q"][:-5])
    # the torque noise belongs to the sample time, the torque itself is 5 ms old
    d = r["tau"][5:] - nominal["tau"][:-5]
    assert np.abs(d).max() < 0.2 and np.std(d) < 0.04


def test_fault_model_drift_moves_the_sensed_force_slowly(nominal: dict[str, np.ndarray]) -> None:
    r, _ = run({"model_drift": 0.2}, drop=0.3, T=1.0)
    for k in ("q", "qd", "ball_pos", "contact_force"):
        assert np.array_equal(r[k], nominal[k]), k
    dF = wrench(r)[:, 2] - wrench(nominal)[:, 2]
    slope = np.polyfit(r["t"][1:], dF[1:], 1)[0]
    assert slope == pytest.approx(0.2, rel=0.03)


def test_fault_tube_mass_is_an_unmodelled_load_the_tare_absorbs() -> None:
    r, _ = run({**QUIET, "tube_mass": 0.3}, T=0.8)
    b = SampleBatch(r["t"], r["q"], r["qd"], r["tau"])
    raw = ActuatorWrenchSensing(tare=0.0)(b).wrench[r["t"] > 0.5]
    assert -raw[:, 2].mean() / G == pytest.approx(0.3, rel=0.02)  # the model does not know it
    assert np.abs(r["platform_pose"][r["t"] > 0.5, :3]).max() < 3e-5  # servo still holds
    sens = ActuatorWrenchSensing()
    w = sens(b).wrench[r["t"] > 0.5]
    assert sens.payload_mass == pytest.approx(0.3, rel=0.02)
    assert np.abs(w[:, 2].mean()) < 0.01


def test_tare_removes_the_mounted_mass_under_acceleration() -> None:
    """A 0.3 kg tube on the platform moving at up to 7 m/s^2: the raw estimate shows
    m a (2 N), the tared one only the tube's sway."""
    plant = HexapodPlant(HexapodParams(profile="nominal", **QUIET, tube_mass=0.3), lookahead=True)
    t = np.arange(0.2, 1.2, 0.001)
    pose = np.zeros((len(t), 6))
    pose[:, 2] = 0.02 * (1 - np.cos(2 * np.pi * 3 * (t - 0.2)))
    plant.command(SetpointHorizon(t, pose))
    bs = [plant.read(until=0.499), plant.read(until=0.999), plant.read(until=1.199)]
    r = cat(bs)
    b = SampleBatch(r["t"], r["q"], r["qd"], r["tau"])
    late = r["t"] > 0.4
    raw = ActuatorWrenchSensing(tare=0.0)(b).wrench[late, 2]
    tared = ActuatorWrenchSensing()(b).wrench[late, 2]
    assert np.ptp(raw) > 3.0
    assert np.abs(tared).max() < 0.3 * np.abs(raw - raw.mean()).max()


def test_bad_input_is_refused_and_changes_nothing() -> None:
    a, b = (
        HexapodPlant(HexapodParams(profile="nominal", seed=1)),
        HexapodPlant(HexapodParams(profile="nominal", seed=1)),
    )
    for bad in (-1.0, 0.0, 2.5, float("nan")):
        with pytest.raises(ValueError, match="drop height"):
            a.drop_ball(bad)
    with pytest.raises(ValueError, match="axis"):
        a.drop_ball(0.5, x=0.01)
    for _ in range(5):
        ra, rb = a.read(), b.read()
        assert np.array_equal(ra.tau, rb.tau) and np.array_equal(
            ra.truth.ball_pos, rb.truth.ball_pos
        )
    with pytest.raises(ValueError, match="multiple"):
        HexapodPlant(HexapodParams(profile="nominal", timestep=0.0007))
    with pytest.raises(pydantic.ValidationError):
        HexapodParams(profile="nominal", impulse_gain=0.0)
    with pytest.raises(pydantic.ValidationError):
        HexapodParams(profile="nominal", no_such_field=1.0)  # type: ignore[call-arg]


def test_reset_returns_to_the_start() -> None:
    p = HexapodPlant(HexapodParams(profile="nominal"))
    first = p.read()
    p.drop_ball(0.5)
    for _ in range(50):
        p.read()
    p.reset()
    again = p.read()
    assert np.array_equal(first.t, again.t) and np.array_equal(first.tau, again.tau)
    assert again.truth.ball_pos[0, 2] > 2.0  # parked, no ball


def test_open_plate_impact_location_from_the_moments() -> None:
    """A ball on the open plate at (40, -30) mm: the location from the sensed moments."""
    from app.tflex.dynamics import impact_location

    plant = HexapodPlant(
        HexapodParams(profile="nominal", ball="plate", torque_noise=0.0), lookahead=True
    )
    sens = ActuatorWrenchSensing()
    sens(plant.read(until=0.1))
    plant.drop_ball(0.4, x=0.04, y=-0.03)
    b = plant.read(until=0.6)
    s = sens(b)
    k = np.flatnonzero(b.truth.contact_force > 0)
    assert len(k) >= 5
    w = s.wrench[k[0] + 1 : k[-1] + 2].sum(0)  # the estimate lags one tick
    x, y = impact_location(w)
    assert math.hypot(x - 0.04, y + 0.03) < 5e-4
    with pytest.raises(ValueError, match="outside the plate"):
        plant.drop_ball(0.4, x=0.2, y=0.0)


def test_servo_tracks_a_fast_motion_with_the_model_feedforward() -> None:
    """3 Hz, 40 mm peak to peak (7 m/s^2): the feedforward keeps the error to tens of um."""
    plant = HexapodPlant(HexapodParams(profile="nominal"), lookahead=True)
    t = np.arange(0.0, 1.0, 0.001)
    pose = np.zeros((len(t), 6))
    pose[:, 2] = 0.02 * (1 - np.cos(2 * np.pi * 3 * t))
    plant.command(SetpointHorizon(t, pose))
    got = np.concatenate(
        [plant.read(until=0.5).truth.platform_pose, plant.read(until=0.999).truth.platform_pose]
    )
    assert np.abs(got[100:, 2] - pose[100:, 2]).max() < 50e-6
    assert np.abs(got[:, [0, 1]]).max() < 5e-6  # and nothing else moves


def test_late_setpoints_are_reported_not_silently_dropped() -> None:
    paced = HexapodPlant(HexapodParams(profile="nominal"))
    for _ in range(20):
        paced.read()
    paced.command(SetpointHorizon(np.array([0.005, 0.05]), np.zeros((2, 6))))
    assert any(f.code == "command.late" for f in paced.read().faults)
    ahead = HexapodPlant(HexapodParams(profile="nominal", lookahead_max=0.1), lookahead=True)
    for k in range(1, 5):
        ahead.read(until=0.1 * k)
    ahead.command(SetpointHorizon(np.array([0.01, 0.5]), np.zeros((2, 6))))
    assert any(f.code == "command.late" for f in ahead.read(until=0.5).faults)


def test_sensing_follows_a_rewind_and_a_reset_like_one_fresh_stream() -> None:
    """Overlapping batches (a lookahead rewind) and a plant reset give the same states
    as a fresh block on the same samples."""
    plant = HexapodPlant(HexapodParams(profile="nominal", seed=5), lookahead=True)
    plant.drop_ball(0.3)
    a = plant.read(until=0.4)
    ref = ActuatorWrenchSensing()(a)
    sens = ActuatorWrenchSensing()
    sens(a)  # everything once, then again from t = 0.25 (a rewind's overlap)
    k = int(np.searchsorted(a.t, 0.25))
    again = sens(SampleBatch(a.t[k:], a.q[k:], a.qd[k:], a.tau[k:]))
    assert np.allclose(again.wrench, ref.wrench[k:], atol=1e-9)
    assert np.allclose(again.pose, ref.pose[k:], atol=1e-12)
    plant.reset()
    b = plant.read(until=0.2)
    assert np.allclose(sens(b).wrench, ActuatorWrenchSensing()(b).wrench, atol=1e-9)


def test_sensing_one_sample_at_a_time_equals_batches() -> None:
    """The live path (one sample a call) and the headless path (batches) agree."""
    plant = HexapodPlant(HexapodParams(profile="nominal"), lookahead=True)
    plant.drop_ball(0.3)
    b = plant.read(until=0.45)
    ref = ActuatorWrenchSensing()(b)
    sens = ActuatorWrenchSensing()
    rows = [
        sens(SampleBatch(b.t[i : i + 1], b.q[i : i + 1], b.qd[i : i + 1], b.tau[i : i + 1]))
        for i in range(len(b))
    ]
    assert np.abs(np.concatenate([r.wrench for r in rows]) - ref.wrench).max() < 1e-6
    assert np.abs(np.concatenate([r.pose for r in rows]) - ref.pose).max() < 1e-9
