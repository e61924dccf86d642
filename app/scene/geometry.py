"""Pure geometry for the scene: platform pose to world transforms, the hexapod's cranks and
rods from its joint angles. No viser here, so it is testable on its own."""

from __future__ import annotations

import math

import numpy as np

from app.constants import G
from app.plant import FloatArray
from app.tflex.description import TFlexDescription
from app.tflex.kinematics import rotvec_to_matrix

BALL_RADIUS = 0.0335
"""Tennis ball, ITF type 2 (physics.md)."""


def rotvec_to_wxyz(r: FloatArray) -> FloatArray:
    """Unit quaternion (w, x, y, z) of a rotation vector: angle |r| about r/|r|."""
    angle = float(np.linalg.norm(r))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = np.asarray(r, dtype=float) / angle
    s = math.sin(angle / 2)
    return np.array([math.cos(angle / 2), *(axis * s)])


def platform_world(pose: FloatArray, neutral_height: float) -> tuple[FloatArray, FloatArray]:
    """World position and rotation matrix of the platform's top-surface frame for a pose
    ``[x, y, z, rx, ry, rz]`` relative to neutral (app/plant.py frames)."""
    p = np.array([pose[0], pose[1], neutral_height + pose[2]])
    return p, rotvec_to_matrix(np.asarray(pose[3:6]))


def ball_world(ball: FloatArray, neutral_height: float) -> FloatArray:
    """World ball centre: ``ball`` is relative to the centre's position when the ball
    touches the neutral platform, which is ``r_b`` above the top surface."""
    return np.array([ball[0], ball[1], neutral_height + BALL_RADIUS + ball[2]])


def flight_position(flight: tuple[float, float, float], t: float) -> FloatArray:
    """Ball centre on the estimated flight at plant time ``t``: z = z_o + v_o tau - g tau^2/2,
    tau = t - t_o (drag-free, physics.md "Estimation"), held at the surface (z = 0) once
    it would be below it, until the next contact's estimate arrives."""
    t_o, z_o, v_o = flight
    tau = max(0.0, t - t_o)
    return np.array([0.0, 0.0, max(0.0, z_o + v_o * tau - 0.5 * G * tau * tau)])


def hexapod_segments(
    desc: TFlexDescription, pose: FloatArray, joints: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Cranks (6, 2, 3): hinge b_i to tip c_i = b_i + a (cos th_i e1_i + sin th_i e2_i);
    rods (6, 2, 3): c_i to the platform anchor p + R s_i (description.py's frames)."""
    th = np.asarray(joints, dtype=float)[:, None]
    b = desc.base_points
    c = b + desc.crank_length * (np.cos(th) * desc.crank_e1 + np.sin(th) * desc.crank_e2)
    p, R = platform_world(pose, desc.neutral_height)
    s = p + desc.platform_anchors @ R.T
    return np.stack([b, c], axis=1), np.stack([c, s], axis=1)
