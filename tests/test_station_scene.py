"""The scene's geometry against the robot's own kinematics, and the scene on a real
viser server: nodes created once, then only moved."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np
import pytest
import viser
from hypothesis import given, settings
from hypothesis import strategies as st

from app.scene import HexapodShape, PlateShape, StationScene
from app.scene.geometry import BALL_RADIUS, ball_world, hexapod_segments, rotvec_to_wxyz
from app.station.runtime import StationRuntime
from app.tflex.description import TFLEX
from app.tflex.kinematics import ik, rotvec_to_matrix
from tests.conftest import ScriptedLoop, lumped_like_spec

poses = st.tuples(
    *(st.floats(-0.03, 0.03) for _ in range(3)), *(st.floats(-0.08, 0.08) for _ in range(3))
)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@settings(max_examples=60, deadline=None)
@given(poses)
def test_rods_keep_their_length_with_angles_from_the_inverse_kinematics(pose) -> None:
    pose = np.asarray(pose)
    theta = ik(TFLEX, pose)
    assert np.all(np.isfinite(theta))
    cranks, rods = hexapod_segments(TFLEX, pose, theta)
    crank_len = np.linalg.norm(cranks[:, 1] - cranks[:, 0], axis=1)
    rod_len = np.linalg.norm(rods[:, 1] - rods[:, 0], axis=1)
    np.testing.assert_allclose(crank_len, TFLEX.crank_length, rtol=1e-12)
    np.testing.assert_allclose(rod_len, TFLEX.rod_length, rtol=1e-9)
    np.testing.assert_allclose(cranks[:, 1], rods[:, 0])  # rods start at the crank tips


@settings(max_examples=60, deadline=None)
@given(poses)
def test_quaternion_is_the_rotation_of_the_rotation_vector(pose) -> None:
    r = np.asarray(pose[3:])
    q = rotvec_to_wxyz(r)
    assert abs(np.linalg.norm(q) - 1) < 1e-12
    np.testing.assert_allclose(quat_to_matrix(q), rotvec_to_matrix(r), atol=1e-12)


def test_ball_touching_the_neutral_platform_sits_one_radius_above_it() -> None:
    b = ball_world(np.zeros(3), TFLEX.neutral_height)
    assert abs(b[2] - BALL_RADIUS - TFLEX.neutral_height) < 1e-12 and b[0] == b[1] == 0


def test_scene_creates_nodes_once_and_moves_them() -> None:
    loop = ScriptedLoop(lumped_like_spec())
    rt = StationRuntime(loop, loop.spec)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    server2 = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        hexa = StationScene(server, rt, HexapodShape())
        plate = StationScene(server2, rt, PlateShape(0.8, 0.4, 0.01))
        loop.z, loop.v = 0.5, 0.0
        rt.tick_once()
        snap = dataclasses.replace(
            rt.snapshot(),
            platform_pose=(0.0, 0.0, 0.02, 0.0, 0.05, 0.0),
            joints=tuple(ik(TFLEX, np.array([0.0, 0.0, 0.02, 0.0, 0.05, 0.0]))),
        )
        hexa.update(snap)
        plate.update(snap)
        np.testing.assert_allclose(hexa._platform.position, (0, 0, TFLEX.neutral_height + 0.02))
        assert hexa._ball.visible
        ball_z = float(hexa._ball.position[2])
        assert abs(ball_z - (TFLEX.neutral_height + BALL_RADIUS + loop.z)) < 1e-6
        _, rods = hexapod_segments(TFLEX, np.asarray(snap.platform_pose), np.asarray(snap.joints))
        np.testing.assert_allclose(hexa._rods.points, rods, atol=1e-6)
        # the reference marker sits at the reference apex of the ball's lowest point
        ref_z = float(hexa._ref.position[2])
        assert abs(ref_z - (TFLEX.neutral_height + snap.settings.reference_height)) < 1e-9
        assert hexa._tube.visible and not hexa._target.visible  # 1D
        two_d = dataclasses.replace(
            snap, settings=dataclasses.replace(snap.settings, mode="2d", x_target=0.05)
        )
        hexa.update(two_d)
        assert hexa._target.visible and not hexa._tube.visible
        assert float(hexa._target.position[0]) == 0.05
        assert hexa.frames == 2 and plate.frames == 1
    finally:
        server.stop()
        server2.stop()


def test_estimated_flight_rises_to_its_apex_and_rests_on_the_surface() -> None:
    from app.scene.geometry import G, flight_position

    v_o = 3.0
    t_apex = v_o / G
    apex = flight_position((1.0, 0.0, v_o), 1.0 + t_apex)[2]
    assert abs(apex - v_o**2 / (2 * G)) < 1e-12  # energy: v_o^2 / 2g
    assert flight_position((1.0, 0.0, v_o), 1.0 + 3 * t_apex)[2] == 0.0
    assert flight_position((1.0, 0.02, v_o), 0.5)[2] == 0.02  # before launch: at z_o


@pytest.fixture
def hexapod_scene() -> Iterator[tuple[StationScene, StationRuntime]]:
    """A hexapod scene on a real viser server around a scripted runtime, ticked once."""
    loop = ScriptedLoop(lumped_like_spec())
    rt = StationRuntime(loop, loop.spec)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        scene = StationScene(server, rt, HexapodShape())
        rt.tick_once()
        yield scene, rt
    finally:
        server.stop()


def test_scene_shows_the_estimated_ball_without_simulator_truth(
    hexapod_scene: tuple[StationScene, StationRuntime],
) -> None:
    scene, rt = hexapod_scene
    snap = dataclasses.replace(
        rt.snapshot(), ball_position=None, ball_flight=(0.0, 0.0, 2.0), plant_time=0.1
    )
    scene.update(snap)
    expected = TFLEX.neutral_height + BALL_RADIUS + 2.0 * 0.1 - 0.5 * 9.81 * 0.01
    assert scene._ball.visible and abs(float(scene._ball.position[2]) - expected) < 1e-6
    scene.update(dataclasses.replace(snap, ball_flight=None))
    assert not scene._ball.visible


def test_a_replay_shows_the_estimated_flight_beside_the_true_ball(
    hexapod_scene: tuple[StationScene, StationRuntime],
) -> None:
    scene, rt = hexapod_scene
    snap = dataclasses.replace(
        rt.snapshot(), ball_position=(0.0, 0.0, 0.30), ball_flight=(0.0, 0.0, 2.0), plant_time=0.1
    )
    scene.update(snap)
    assert scene._ball.visible and not scene._estimate.visible  # the booth: truth only
    scene.show_estimate = True
    scene.update(snap)
    h = TFLEX.neutral_height + BALL_RADIUS
    assert abs(float(scene._ball.position[2]) - (h + 0.30)) < 1e-6
    est = h + 2.0 * 0.1 - 0.5 * 9.81 * 0.01
    assert scene._estimate.visible and abs(float(scene._estimate.position[2]) - est) < 1e-6
    scene.update(dataclasses.replace(snap, ball_flight=None))
    assert not scene._estimate.visible
