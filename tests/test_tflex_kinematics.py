"""Kinematics of the stand-in T-Flex: IK/FK round trips, the Jacobian against finite
differences, the condition number over the whole workspace."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.tflex.description import TFLEX, limits
from app.tflex.kinematics import (
    compose,
    condition_number,
    fk,
    ik,
    jacobian,
    legs,
    matrix_to_rotvec,
    rotvec_to_matrix,
)

TILT = math.radians(10.0)


def workspace_grid() -> np.ndarray:
    """Corners of the +-50 mm cube with every 10 deg tilt direction, and the +-100 mm
    single-axis points with tilts about x and y."""
    pts = []
    s = (-0.05, 0.0, 0.05)
    dirs = [np.zeros(3)] + [
        TILT * np.array(v) / np.linalg.norm(v)
        for v in itertools.product((-1, 0, 1), repeat=3)
        if any(v)
    ]
    for x, y, z in itertools.product(s, s, s):
        for r in dirs:
            pts.append([x, y, z, *r])
    for ax in range(3):
        for v in (-0.1, 0.1):
            p = np.zeros(6)
            p[ax] = v
            pts.append(p)
            for r in itertools.product((-TILT, TILT), repeat=2):
                q = p.copy()
                q[3:5] = np.array(r) / math.sqrt(2)
                pts.append(q)
    return np.array(pts)


poses = st.tuples(
    *[st.floats(-0.05, 0.05) for _ in range(3)],
    st.floats(0, 1),
    st.floats(-1, 1),
    st.floats(-1, 1),
    st.floats(-1, 1),
).map(
    lambda v: np.array(
        [v[0], v[1], v[2], *(TILT * v[3] * np.array(v[4:]) / max(np.linalg.norm(v[4:]), 1e-9))]
    )
)


def test_neutral_is_zero_angles_and_symmetric() -> None:
    assert np.allclose(ik(TFLEX, np.zeros(6)), 0.0, atol=1e-12)
    # 120 deg about z maps the legs onto each other: the platform turned by 120 deg about
    # z is unreachable, but a translation rotated by 120 deg permutes the angles
    p = np.array([0.02, 0.01, 0.0, 0, 0, 0])
    c, s = math.cos(2 * math.pi / 3), math.sin(2 * math.pi / 3)
    p2 = np.array([c * p[0] - s * p[1], s * p[0] + c * p[1], 0, 0, 0, 0])
    assert np.allclose(np.roll(ik(TFLEX, p), 2), ik(TFLEX, p2), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(poses)
def test_fk_inverts_ik(pose: np.ndarray) -> None:
    th = ik(TFLEX, pose)
    assert np.all(np.isfinite(th))
    x = fk(TFLEX, th)
    assert np.allclose(x, pose, atol=1e-10)
    assert np.allclose(ik(TFLEX, x), th, atol=1e-11)


def test_fk_over_the_whole_workspace_from_neutral() -> None:
    W = workspace_grid()
    th = ik(TFLEX, W)
    assert np.all(np.isfinite(th)), "the stand-in must reach the whole workspace"
    assert np.allclose(fk(TFLEX, th), W, atol=1e-10)


@settings(max_examples=40, deadline=None)
@given(poses, st.integers(0, 5))
def test_jacobian_matches_finite_differences(pose: np.ndarray, k: int) -> None:
    """J = d theta / d xi with xi = [v, w] in world axes: move the pose by a small twist
    step (position + exp([w]) R) both ways."""
    h = 1e-6
    e = np.zeros(6)
    e[k] = h
    th_p = ik(TFLEX, compose(pose, e)[0])
    th_m = ik(TFLEX, compose(pose, -e)[0])
    fd = (th_p - th_m) / (2 * h)
    assert np.allclose(jacobian(TFLEX, pose)[:, k], fd, atol=1e-6, rtol=1e-6)


def test_condition_number_bounded_over_the_workspace() -> None:
    c = condition_number(TFLEX, workspace_grid())
    assert np.all(np.isfinite(c))
    assert c.max() < 4.0, f"stand-in geometry badly conditioned: {c.max():.2f}"


def test_transmission_angle_never_near_singular() -> None:
    """The rod never lines up with the crank tip's motion's normal (a crank singularity)."""
    st_ = legs(TFLEX, workspace_grid())
    tangent = np.cross(TFLEX.hinge_axes, st_.tips - TFLEX.base_points) / TFLEX.crank_length
    assert np.abs(np.sum(tangent * st_.rods, -1)).min() > 0.3


def test_rotation_helpers_round_trip() -> None:
    rng = np.random.default_rng(1)
    rv = rng.normal(size=(50, 3)) * 0.5
    rv[0] = 0.0
    rv[1] = [1e-9, 0, 0]
    R = rotvec_to_matrix(rv)
    assert np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-12)
    assert np.allclose(matrix_to_rotvec(R), rv, atol=1e-12)


def test_unreachable_pose_gives_nan_not_a_wrong_answer() -> None:
    assert np.all(np.isnan(ik(TFLEX, np.array([0, 0, 0.5, 0, 0, 0]))))
    assert np.all(np.isnan(fk(TFLEX, np.full(6, 3.0))))


def test_limits_are_the_t_flex_ones() -> None:
    lim = limits()
    assert lim.stroke == (0.05, 0.05, 0.05)
    assert lim.stroke_single == 0.1
    assert lim.tilt == pytest.approx(math.radians(10))
    assert lim.acceleration == pytest.approx(18 * 9.81)
