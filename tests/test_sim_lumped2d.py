"""The thesis's lumped 2D plant (sim/lumped2d.py): impact location from the moment, the
frictionless impact on a tilted plate, paced == lookahead, limits, parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from app.plant import Plant, SampleBatch, SetpointHorizon
from sim.lumped import PARK_HEIGHT, G, LumpedParams, LumpedPlant1D
from sim.lumped2d import Lumped2DParams, LumpedPlant2D

Plate = LumpedPlant1D | LumpedPlant2D


def concat(parts: list[SampleBatch]) -> SampleBatch:
    return SampleBatch.concat(parts)


def read_all(plant: Plate, until: float) -> SampleBatch:
    parts: list[SampleBatch] = []
    while plant.t < until - 0.5 * plant.spec.tick:
        parts.append(plant.read(until=until))
    return concat(parts)


def hold(plant: Plate, x: float = 0.0, z: float = 0.0, tilt: float = 0.0) -> None:
    pose = np.zeros((2, 6))
    pose[:, [0, 2, 4]] = [x, z, tilt]
    plant.command(SetpointHorizon(np.array([plant.t + plant.spec.tick, 100.0]), pose))


def first_contact(b: SampleBatch) -> slice:
    assert b.truth is not None
    f = b.truth.contact_force
    i0 = int(np.argmax(f > 0))
    return slice(i0, i0 + int(np.argmax(f[i0:] == 0)))


@pytest.mark.parametrize("x_drop", [0.1, -0.05, 0.0])
def test_impact_location_from_the_moment(x_drop: float) -> None:
    """thesis table 4.1's drop (1.5 m at x = 0.1 m): the moment about the surface centre
    over the force gives the ball's contact point; within 0.5 mm (the plate tilts by
    ~0.2 deg under the off-centre impact, and the contact point lies half the penetration
    below the surface)."""
    plant = LumpedPlant2D(lookahead=True)
    hold(plant)
    plant.drop_ball(1.5, x=x_drop)
    b = plant.read(until=0.7)
    assert b.truth is not None
    c = first_contact(b)
    fz = -b.tau[c, 2]
    assert np.all(fz > 0)
    x_moment = b.tau[c, 4] / fz
    np.testing.assert_allclose(x_moment, b.truth.ball_pos[c, 0], atol=5e-4)
    assert float(np.sum(b.tau[c, 4]) / np.sum(fz)) == pytest.approx(x_drop, abs=5e-4)
    np.testing.assert_array_equal(b.tau[:, [1, 3, 5]], 0.0)
    # the truth force is the normal force; on the (nearly) flat plate it is -Fz
    np.testing.assert_allclose(b.truth.contact_force[c], fz, rtol=1e-4)
    plant.close()


def test_tilted_plate_frictionless_impact() -> None:
    """On a still plate tilted by theta the ball's momentum change (gravity during the
    contact removed) is along the plate normal n = (sin th, 0, cos th): the tangential
    velocity is kept (physics.md, "Control (2D sideways)"). The wrench is -f n."""
    theta = 0.15
    plant = LumpedPlant2D(Lumped2DParams(d_s=100.0), lookahead=True)
    hold(plant, tilt=theta)
    read_all(plant, 2.0)  # the plate settles to the tilt
    th_p = float(plant.read(until=2.001).q[-1, 4])
    assert th_p == pytest.approx(theta, abs=2e-3)
    plant.drop_ball(0.5, x=0.0)
    b = plant.read(until=3.0)
    assert b.truth is not None
    c = first_contact(b)
    v = b.truth.ball_vel
    dv = v[c.stop] - v[c.start]
    n = c.stop - c.start
    dv[2] += G * n * plant.spec.tick  # remove gravity during the contact
    assert dv[0] / dv[2] == pytest.approx(math.tan(th_p), rel=0.02)
    t_hat = np.array([math.cos(th_p), 0.0, -math.sin(th_p)])  # along the plate
    assert abs(float(dv @ t_hat)) < 2e-3 * float(np.linalg.norm(dv))  # tangential kept
    fx, fz = b.tau[c, 0], b.tau[c, 2]
    np.testing.assert_allclose(fx / fz, math.tan(th_p), rtol=0.02)
    impulse = np.sum(b.truth.contact_force[c]) * plant.spec.tick
    assert impulse == pytest.approx(0.057 * math.hypot(dv[0], dv[2]), rel=1e-6)
    plant.close()


def test_centre_drop_equals_the_1d_plant() -> None:
    """At x = 0 on the flat plate the 2D plant is the 1D plant with both edge springs in
    parallel (k_s -> 2 k_s, d_s -> 2 d_s); only the integrator of the plate's damping
    differs (implicitfast, Euler)."""
    p2 = Lumped2DParams(k_c=3000.0, d_c=3.0, k_s=1000.0, d_s=10.0)
    p1 = LumpedParams(k_c=3000.0, d_c=3.0, k_s=2000.0, d_s=20.0)
    runs = []
    plant: Plate
    for plant in (LumpedPlant2D(p2, lookahead=True), LumpedPlant1D(p1, lookahead=True)):
        hold(plant)
        plant.drop_ball(1.0)
        runs.append(plant.read(until=1.05))  # the first bounce and its flight
        plant.close()
    b2, b1 = runs
    assert b1.truth is not None and b2.truth is not None
    np.testing.assert_allclose(b2.truth.contact_force, b1.truth.contact_force, atol=0.05)
    np.testing.assert_allclose(b2.truth.ball_pos, b1.truth.ball_pos, atol=1e-4)
    np.testing.assert_allclose(b2.tau[:, 2], b1.tau[:, 2], atol=0.05)
    assert np.count_nonzero(b1.truth.contact_force) > 10


def _scripted(lookahead: bool) -> SampleBatch:
    plant = LumpedPlant2D(lookahead=lookahead)
    h = plant.spec.tick
    t1 = (np.arange(1, 2001) * h).astype(np.float64)
    pose1 = np.zeros((len(t1), 6))
    pose1[:, 0] = 0.02 * np.sin(2 * np.pi * t1)
    pose1[:, 2] = 0.01 * np.sin(2 * np.pi * 1.3 * t1)
    pose1[:, 4] = 0.05 * np.sin(2 * np.pi * 0.7 * t1)
    plant.command(SetpointHorizon(t1, pose1))
    parts: list[SampleBatch] = [plant.read(until=0.03) for _ in range(1 if lookahead else 30)]
    plant.drop_ball(1.0, x=0.05)
    t_cmd = 0.5
    while True:
        b = plant.read()
        if b.t[-1] >= t_cmd - h / 2:
            parts.append(b.head(int(np.searchsorted(b.t, t_cmd + h / 2))))
            break
        parts.append(b)
    t2 = (t_cmd + np.arange(1, 301) * h).astype(np.float64)
    pose2 = np.zeros((len(t2), 6))
    pose2[:, 0] = -0.04 * (t2 - t_cmd) / 0.3
    pose2[:, 4] = -0.1 * (t2 - t_cmd) / 0.3
    plant.command(SetpointHorizon(t2, pose2))
    parts.append(read_all(plant, 1.2))
    plant.close()
    return concat(parts)


def test_lookahead_equals_paced_with_rewind() -> None:
    paced, ahead = _scripted(False), _scripted(True)
    assert len(paced) == len(ahead) == 1200
    for name in ("t", "q", "qd", "tau"):
        np.testing.assert_allclose(getattr(ahead, name), getattr(paced, name), rtol=0, atol=1e-12)
    assert ahead.truth is not None and paced.truth is not None
    np.testing.assert_allclose(ahead.truth.ball_pos, paced.truth.ball_pos, rtol=0, atol=1e-12)
    assert np.count_nonzero(paced.truth.contact_force) > 10
    assert paced.q[-1, 4] < -0.05  # the second plan tilted the plate


def test_limits_clamp_and_report() -> None:
    p = Lumped2DParams(d_s=200.0)
    plant = LumpedPlant2D(p)
    hold(plant, x=0.2, tilt=0.4)
    b = read_all(plant, 1.5)
    codes = {f.code for f in b.faults}
    assert codes == {"limit.stroke", "limit.tilt"}
    assert b.q[-1, 0] == pytest.approx(0.1, abs=1e-5)  # the stiff x link
    assert b.q[-1, 4] == pytest.approx(p.tilt, abs=2e-3)
    plant.close()


def test_x_link_follows_the_middle_plate() -> None:
    """The stiff x link (the thesis's plates do not slide against each other): a 4 g
    bang-bang move of 0.1 m is followed within 0.5 mm."""
    plant = LumpedPlant2D(lookahead=True)
    h = plant.spec.tick
    t = (np.arange(1, 1001) * h).astype(np.float64)
    a = 4 * G
    acc = np.zeros_like(t)
    acc[(t > 0.1) & (t <= 0.15)] = a
    acc[(t > 0.15) & (t <= 0.25)] = -a
    acc[(t > 0.25) & (t <= 0.3)] = a
    vel = np.cumsum(acc) * h
    pose = np.zeros((len(t), 6))
    pose[:, 0] = np.cumsum(vel) * h
    twist = np.zeros_like(pose)
    twist[:, 0] = vel
    plant.command(SetpointHorizon(t, pose, twist))
    b = plant.read(until=1.0)
    assert float(np.max(pose[:, 0])) > 0.09
    assert float(np.max(np.abs(b.q[:, 0] - pose[:, 0]))) < 5e-4
    assert b.faults == ()


def test_rest_at_neutral_and_spec() -> None:
    for lookahead in (False, True):
        plant = LumpedPlant2D(lookahead=lookahead)
        assert isinstance(plant, Plant)
        b = read_all(plant, 0.5)
        assert b.truth is not None
        assert np.max(np.abs(b.q)) < 1e-12 and np.max(np.abs(b.tau)) == 0.0
        assert np.all(b.truth.ball_pos[:, 2] == PARK_HEIGHT)
        plant.close()
    s = LumpedPlant2D().spec
    assert (s.name, s.dofs, s.sensing) == ("lumped-2d", ("x", "z", "ry"), "wrench")
    assert s.limits.stroke == (0.1, 0.0, 0.1)
    assert s.limits.tilt == pytest.approx(math.radians(11.5))


def test_parameters_and_bad_input() -> None:
    p = Lumped2DParams()
    assert (p.k_c, p.d_c, p.k_s, p.d_s, p.m_p) == (1500.0, 1.0, 1000.0, 10.0, 10.0)  # table 4.1
    with pytest.raises(ValidationError, match="tilt"):
        Lumped2DParams(tilt=1.0)
    with pytest.raises(ValidationError, match="d_c"):
        Lumped2DParams(d_c=-1.0)
    plant = LumpedPlant2D()
    with pytest.raises(ValueError, match="drop x"):
        plant.drop_ball(1.0, x=0.5)
    with pytest.raises(ValueError, match="y = 0"):
        plant.drop_ball(1.0, y=0.01)
    b = plant.read()
    assert b.truth is not None and b.truth.ball_pos[0, 2] == PARK_HEIGHT


def _normal_speed_at_touch(b: SampleBatch, i: int, r_b: float, after: bool) -> float:
    """The ball's speed relative to the plate along its normal n = (sin th, cos th) where
    the gap crosses 0, extrapolated from the free-flight sample ``i`` under gravity (the
    plate's own acceleration over < 1 ms neglected)."""
    assert b.truth is not None
    th = b.q[i, 4]
    n = np.array([math.sin(th), math.cos(th)])
    c = np.array([b.truth.ball_pos[i, 0], b.truth.ball_pos[i, 2] + r_b])
    gap = float((c - b.q[i, [0, 2]]) @ n) - r_b
    vn = float((b.truth.ball_vel[i, [0, 2]] - b.qd[i, [0, 2]]) @ n)
    a = -G * math.cos(th)
    taus = np.roots([a / 2, vn, gap]).real
    # in: the next crossing; out: the nearest (the force ends with the ball still in
    # the surface, so the gap may cross 0 just after the sample)
    tau = taus[np.argmin(np.abs(taus))] if after else taus[taus > 0].min()
    return vn + a * float(tau)


def _tilted_cor(p: Lumped2DParams, drop: float, theta: float) -> float:
    """Normal COR -v_n,out / v_n,in of a drop on the still plate tilted by ``theta``."""
    plant = LumpedPlant2D(p, lookahead=True)
    hold(plant, tilt=theta)
    read_all(plant, 1.5)  # the plate settles to the tilt
    plant.drop_ball(drop, x=0.0)
    b = plant.read(until=plant.t + 0.6)
    plant.close()
    c = first_contact(b)
    v_in = _normal_speed_at_touch(b, c.start - 1, p.r_b, after=False)
    v_out = _normal_speed_at_touch(b, c.stop, p.r_b, after=True)
    return -v_out / v_in


def test_tilted_contact_cor_does_not_depend_on_the_contact_phase() -> None:
    """As the 1D plant's test: 20 drops of 0.45-0.55 m on the plate tilted by 0.15 rad
    (the ball's normal approach differs by 1 % from the 1D drop) touch at phases spread
    over the 1 ms grid; table 3.1's k_c 5000 / d_c 4 contact. The normal COR's spread
    < 0.2 % with the contact substeps, > 2 % without (measured 0.09 % and 7.1 %); the
    mean equals the flat plate's normal COR within 0.5 % (frictionless: the tilt changes
    only the approach speed along the normal)."""
    heights = np.linspace(0.45, 0.55, 20)
    p = Lumped2DParams(k_c=5000.0, d_c=4.0, d_s=100.0)
    spreads = {}
    for cs in (10, 1):
        cors = np.array(
            [_tilted_cor(p.model_copy(update={"contact_substeps": cs}), h, 0.15) for h in heights]
        )
        spreads[cs] = float(np.ptp(cors) / np.mean(cors))
        if cs == 10:
            mean_cor = float(np.mean(cors))
    assert spreads[10] < 2e-3
    assert spreads[1] > 2e-2
    flat = _tilted_cor(p, 0.5, 0.0)
    assert mean_cor == pytest.approx(flat, rel=5e-3)
