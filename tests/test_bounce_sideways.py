"""Sideways bouncing (modes 2d and 3d) in closed loop with the ideal-COR 3D ball plant of
``tests.support.bounce_sim``: landings on target, apex on reference, the tilt within its limit; the
thesis's 2D law on the same case for comparison. The sideways stages' geometry with fixed
inputs: the rotation of a rotation vector, the contact point from the moments."""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
import pytest

from app.bounce.bouncer import BounceEstimate, BounceParams, Bouncer, Lost
from app.bounce.sideways import contact_point, rotation_matrix
from app.geometry import rotvec_to_matrix
from app.plant import PlatformLimits
from tests.support.bounce_sim import IdealCorPlant3D, Loop
from tests.support.sideways import LIMITS, TILT, landing_errors, landings


def run(mode: Literal["2d", "3d"], drop_x: float, duration: float = 8.0, **params: Any) -> Loop:
    b = Bouncer(
        BounceParams(mode=mode, force_sample="instant", reference_height=0.75, **params),
        LIMITS,
        1e-3,
    )
    p = IdealCorPlant3D()
    b.arm(1.0)
    p.drop(1.0, drop_x, 0.0)
    loop = Loop(b, p)
    loop.run_until(duration)
    return loop


def test_2d_alternating_landings() -> None:
    """Table 4.1's pattern: dropped at x = 0.1 m, then ±0.05 m in turn (eq. 4.19)."""
    loop = run("2d", 0.1)
    lands, apex, est = landings(loop)
    assert not any(isinstance(e, Lost) for e in loop.events)
    err = landing_errors(lands, est)
    assert len(err) >= 8
    assert np.median(err[1:]) <= 0.005
    assert np.all(err[1:] <= 0.01)  # no intermediate bounces
    xs = lands[3:, 0]
    assert np.all(np.abs(np.abs(xs) - 0.05) < 0.01)
    # eq. 4.19 sends the ball across once it landed at or beyond ±0.05 m; a landing a
    # hair short of the point (the rule looks at the predicted landing) is repeated
    beyond = np.abs(xs[:-1]) >= 0.05 + 0.002
    assert np.all(xs[:-1][beyond] * xs[1:][beyond] < 0)
    assert np.sum(xs[:-1] * xs[1:] < 0) >= len(xs) // 2
    assert np.all(np.abs(apex[2:] - 0.75) <= 0.05 * 0.75)
    for pl in loop.plans:
        assert np.all(np.abs(pl.pose[:, 4]) <= TILT + 1e-9) and np.all(pl.pose[:, 3] == 0.0)
        assert np.all(pl.pose[:, 0] == 0.0)  # the derived law moves the plate vertically


def test_3d_circle_of_landings() -> None:
    """Five points on a 40 mm circle in turn, the location from both moments."""
    loop = run("3d", 0.0, landing="circle", circle_radius=0.04, circle_points=5)
    lands, apex, est = landings(loop)
    assert not any(isinstance(e, Lost) for e in loop.events)
    err = landing_errors(lands, est)
    assert np.median(err[1:]) <= 0.005
    assert np.all(np.abs(np.linalg.norm(lands[3:], axis=1) - 0.04) < 0.005)
    assert np.all(np.abs(apex[2:] - 0.75) <= 0.05 * 0.75)
    for pl in loop.plans:
        assert np.all(np.linalg.norm(pl.pose[:, 3:5], axis=1) <= TILT * 1.01)


def test_thesis_law_overshoots_where_the_derived_law_lands() -> None:
    """The same case with the thesis's eqs. 4.16-4.18: the apex overshoots and the ball
    misses its landing points (physics.md; the thesis's figure 4.7)."""
    derived = run("2d", 0.1, duration=8.0)
    thesis = run("2d", 0.1, duration=8.0, law="thesis")
    ld, ad, ed = landings(derived)
    lt, at, et = landings(thesis)
    assert np.median(landing_errors(lt, et)[1:]) > 5 * np.median(landing_errors(ld, ed)[1:])
    assert np.median(at[2:]) > 1.1 * 0.75 > np.median(ad[2:]) * 1.02


def test_sideways_needs_a_tilting_plant() -> None:
    flat = PlatformLimits(stroke=(0.0, 0.0, 0.1), tilt=0.0, velocity=2.0, acceleration=39.0)
    with pytest.raises(ValueError, match="tilts"):
        Bouncer(BounceParams(mode="2d"), flat, 1e-3)


def test_2d_batch_size_changes_nothing() -> None:
    def sig(loop: Loop) -> tuple[list[Any], list[Any]]:
        est = [
            (e.t_i, e.v_i_vec, e.v_o_vec, e.target_after, e.tilt)
            for e in loop.events
            if isinstance(e, BounceEstimate)
        ]
        return est, [(p.t.tolist(), p.pose.tolist()) for p in loop.plans]

    runs = []
    for batch in (1, None):
        b = Bouncer(BounceParams(mode="2d", force_sample="instant"), LIMITS, 1e-3)
        p = IdealCorPlant3D()
        b.arm(1.0)
        p.drop(1.0, 0.1, 0.0)
        loop = Loop(b, p, batch=batch)
        loop.run_until(2.4)
        runs.append(sig(loop))
    (e1, p1), (e2, p2) = runs
    assert len(e1) >= 3 and e2[: len(e1)] == e1 and p2[: len(p1)] == p1


# ------------------------------------------------------------------ stages, fixed inputs
ROTATIONS = [
    np.zeros(3),
    np.array([1e-16, 0.0, 0.0]),
    np.array([3e-7, -2e-7, 0.0]),
    np.array([0.0, TILT, 0.0]),
    np.array([-0.12, 0.08, 0.0]),
    np.array([0.3, -0.2, 0.5]),
]


@pytest.mark.parametrize("rv", ROTATIONS)
def test_rotation_is_the_robots(rv: np.ndarray) -> None:
    """The controller's rotation of one rotation vector (axis and angle) is the robot
    kinematics' (per element, a series near zero) up to rounding, and a rotation."""
    R = rotation_matrix(rv)
    assert np.allclose(R, rotvec_to_matrix(rv), rtol=0.0, atol=4e-16)
    assert np.allclose(R.T @ R, np.eye(3), rtol=0.0, atol=4e-16)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("rv", ROTATIONS[2:])
@pytest.mark.parametrize("spot", [(0.05, -0.03), (-0.08, 0.0), (0.0, 0.0)])
def test_contact_point_from_the_moments(rv: np.ndarray, spot: tuple[float, float]) -> None:
    """A push ``-f n`` on the plate at ``(ξ, η)`` in its own frame, its moment about the
    surface centre as measured: the ball centre and the normal come back."""
    xi, eta = spot
    f, r_b = 12.0, 0.0335
    R = rotvec_to_matrix(rv)
    n = R[:, 2]
    p = np.array([0.01, -0.02, 0.03])
    pose = np.concatenate([p, rv])
    r = R @ np.array([xi, eta, 0.0])
    moment = np.cross(r, -f * n)
    ball_force = f * n
    centre, normal = contact_point(pose, tuple(ball_force), tuple(moment), r_b)
    want = p + r + r_b * (n - np.array([0.0, 0.0, 1.0]))
    assert np.allclose(centre, want, rtol=0.0, atol=1e-15)
    assert np.allclose(normal, n, rtol=0.0, atol=1e-15)
