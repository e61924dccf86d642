"""Closed-chain inverse dynamics (pinocchio) against MuJoCo's actuator torques, the leg
closure against MuJoCo's joints, and a known static load recovered from the torques."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from app.tflex.description import TFLEX
from app.tflex.dynamics import (
    TFlexDynamics,
    chain_state,
    impact_location,
    wrench_estimate,
)
from app.tflex.kinematics import ik, jacobian, matrix_to_rotvec
from sim.hexapod_model import ModelOptions, build_mjcf


def _fast_motion(amp: float, duration: float = 0.3, every: int = 10) -> dict[str, np.ndarray]:
    """Drive the MuJoCo model (servo PD, no feedforward) along a fast 6-DOF sinusoid and
    record its exact state, accelerations and actuator torques."""
    kp, kd = TFLEX.servo_gains()
    ts = 0.0005
    m = mujoco.MjModel.from_xml_string(build_mjcf(TFLEX, ModelOptions(timestep=ts, kp=kp, kd=kd)))
    d = mujoco.MjData(m)
    pq = m.joint("platform").qposadr[0]
    pv = m.joint("platform").dofadr[0]
    pb = m.body("platform").id
    rec: dict[str, list[np.ndarray]] = {
        k: [] for k in ("pose", "tw", "tr", "tau", "q", "qd", "qdd", "legq", "legqd")
    }
    w = 2 * np.pi * np.array([3.0, 4.0, 5.0, 3.0, 2.0, 4.0])
    a = amp * np.array([0.03, 0.02, 0.04, 0.1, 0.05, 0.1])
    for k in range(round(duration / ts)):
        d.ctrl[:6] = ik(TFLEX, a * np.sin(w * k * ts))
        mujoco.mj_step(m, d)
        if k % every:
            continue
        mujoco.mj_forward(m, d)
        R = d.xmat[pb].reshape(3, 3)
        rec["pose"].append(np.r_[d.qpos[pq : pq + 3] - TFLEX.neutral_position, matrix_to_rotvec(R)])
        rec["tw"].append(np.r_[d.qvel[pv : pv + 3], R @ d.qvel[pv + 3 : pv + 6]])
        rec["tr"].append(np.r_[d.qacc[pv : pv + 3], R @ d.qacc[pv + 3 : pv + 6]])
        rec["tau"].append(d.qfrc_actuator[:18:3].copy())
        rec["q"].append(d.qpos[:18:3].copy())
        rec["qd"].append(d.qvel[:18:3].copy())
        rec["qdd"].append(d.qacc[:18:3].copy())
        rec["legq"].append(d.qpos[:18].copy())
        rec["legqd"].append(d.qvel[:18].copy())
    return {k: np.array(v) for k, v in rec.items()}


@pytest.fixture(scope="module")
def dyn() -> TFlexDynamics:
    return TFlexDynamics(TFLEX)


@pytest.fixture(scope="module")
def fast() -> dict[str, np.ndarray]:
    return _fast_motion(0.2)


def test_leg_closure_matches_mujoco_joints(fast: dict[str, np.ndarray]) -> None:
    cs = chain_state(TFLEX, fast["pose"], fast["tw"], fast["tr"])
    n = len(fast["pose"])
    assert np.abs(cs.q.reshape(n, 18) - fast["legq"]).max() < 2e-4  # the chain's compliance
    scale = np.abs(fast["legqd"]).max()
    assert np.abs(cs.qd.reshape(n, 18) - fast["legqd"]).max() < 1e-3 * scale


def test_inverse_dynamics_matches_mujoco_during_a_fast_motion(
    dyn: TFlexDynamics, fast: dict[str, np.ndarray]
) -> None:
    """Platform at up to ~25 m/s^2 and ~40 rad/s^2: pinocchio's closed-chain torques
    against the torques MuJoCo's actuators delivered (soft closure constraints ~5 um)."""
    tau, _ = dyn.tau_from_motion(fast["pose"], fast["tw"], fast["tr"])
    assert np.abs(fast["tau"]).max() > 2.0  # a real dynamic load, not statics
    assert np.abs(tau - fast["tau"]).max() < 5e-3
    # from the actuators alone (FK, J^-1 qd, the actuators' accelerations)
    tau_j = dyn.tau_model(fast["q"], fast["qd"], fast["qdd"])
    assert np.abs(tau_j - fast["tau"]).max() < 1e-2


def test_joint_space_model_matches_mujoco_during_a_fast_motion(
    dyn: TFlexDynamics, fast: dict[str, np.ndarray]
) -> None:
    """The servo feedforward's affine model ``tau = A theta_dd + b`` (one chain state per
    pose) gives MuJoCo's actuator torques from the actuators' accelerations, as the full
    inverse dynamics does."""
    from app.tflex.kinematics import twist_from_rates

    xi = twist_from_rates(jacobian(TFLEX, fast["pose"]), fast["qd"])
    A, b = dyn.joint_space(fast["pose"], xi)
    tau = (A @ fast["qdd"][..., None])[..., 0] + b
    assert np.abs(tau - fast["tau"]).max() < 1e-2
    ref, _ = dyn.tau_from_motion(fast["pose"], xi, theta_dd=fast["qdd"])
    assert np.abs(tau - ref).max() < 1e-9 * max(1.0, float(np.abs(ref).max()))


def test_wrench_sign_and_location_helpers() -> None:
    # a 10 N push down at (x, y) = (0.05, -0.02) on the neutral platform
    F = np.array([0.0, 0.0, -10.0])
    r = np.array([0.05, -0.02, 0.0])
    w = np.r_[F, np.cross(r, F)]
    J = jacobian(TFLEX, np.zeros(6))
    # the actuators balance it: J^T dtau + w = 0
    dtau = np.asarray(-np.linalg.solve(J.T, w), dtype=np.float64)
    est = wrench_estimate(J, dtau, np.zeros(6))
    assert np.allclose(est, w)
    assert np.allclose(impact_location(est), r[:2])
    assert np.all(np.isnan(impact_location(np.zeros(6))))
