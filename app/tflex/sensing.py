"""Sensing on the T-Flex: encoder angles and actuator torques -> platform pose, twist and
the contact wrench, through the robot's kinematics and its nominal dynamics model.

Per sample k (vectorised over a batch):
- pose: FK (Newton on the closed-form IK), warm-started from the previous pose by the
  linear predictor ``x_prev + J^-1 (theta - theta_prev)``;
- twist: ``xi = J^-1 theta_dot``;
- actuator accelerations by the forward difference ``(qd_{k+1} - qd_k) / dt`` of the
  drives' rates (the encoders resolve 13 nrad, so this is clean). During an impact the
  contact force changes by tens of newtons per tick; a backward difference is then half
  a tick late and the platform's inertia shows as a 20 N overshoot (measured), while the
  forward difference is the acceleration that the torque at t_k produced (exactly so in
  MuJoCo's semi-implicit Euler step). The commanded trajectory is not the motion during
  an impact, which is what matters. Hence:
- wrench: ``w = -J^T (tau_meas - tau_model(q, qd, qdd))`` (app.tflex.dynamics), and row
  k of ``PlatformStates.wrench`` is the estimate for the PREVIOUS sample (t_{k-1}): the
  force stream lags the pose by one tick (1 ms), the same in paced and lookahead runs.

A lookahead plant may hand over samples again after a rewind: the block keeps the last
samples it saw by time and restarts the differences from the right one.
"""

from __future__ import annotations

import numpy as np

from app.plant import FloatArray, PlatformStates, SampleBatch
from app.tflex.description import TFLEX, TFlexDescription
from app.tflex.dynamics import TFlexDynamics, wrench_estimate
from app.tflex.kinematics import fk_legs, jacobian_from_legs, legs, twist_from_rates

_KEEP = 8


class TFlexSensing:
    """``SampleBatch -> PlatformStates`` for a plant with ``sensing == "joint"``."""

    def __init__(self, desc: TFlexDescription = TFLEX, dynamics: TFlexDynamics | None = None):
        self.desc = desc
        self.dynamics = dynamics if dynamics is not None else TFlexDynamics(desc)
        self._t = np.zeros(0)
        self._q = np.zeros((0, 6))
        self._qd = np.zeros((0, 6))
        self._pose = np.zeros((0, 6))
        self._tau = np.zeros((0, 6))
        self._J = np.zeros((0, 6, 6))

    def reset(self) -> None:
        self.__init__(self.desc, self.dynamics)  # type: ignore[misc]

    def __call__(self, batch: SampleBatch) -> PlatformStates:
        n = len(batch)
        if n == 0:
            z = np.zeros((0, 6))
            return PlatformStates(batch.t, z, z.copy(), z.copy())
        t, q, qd = batch.t, batch.q, batch.qd
        # history before this batch (drop what a rewind superseded)
        keep = self._t < t[0] - 1e-9
        ht, hq, hqd, hpose = self._t[keep], self._q[keep], self._qd[keep], self._pose[keep]
        htau = self._tau[keep]
        # FK, warm-started by the linear predictor from the previous pose
        if len(ht):
            q_prev, x_prev = hq[-1], hpose[-1]
            J_prev = jacobian_from_legs(self.desc, legs(self.desc, x_prev))[0]
            guess = x_prev + np.linalg.solve(J_prev, (q - q_prev).T).T
        else:
            guess = None
        pose, st, err = fk_legs(self.desc, q, guess)
        if np.any(err > 1e-9):  # far from the predictor (a jump): from neutral
            bad = err > 1e-9
            pose[bad], _, _err_b = fk_legs(self.desc, q[bad])
            pose[bad & (err > 1e-9)] = np.nan
            st = legs(self.desc, pose)
        J = jacobian_from_legs(self.desc, st)
        twist = twist_from_rates(J, qd)
        # the wrench at the previous sample and at every sample but the last
        if len(ht):
            tt = np.concatenate([ht[-1:], t])
            x_all = np.concatenate([hpose[-1:], pose])
            qd_all = np.concatenate([hqd[-1:], qd])
            tau_all = np.concatenate([htau[-1:], batch.tau])
            J_all = np.concatenate([self._J[keep][-1:], J])
        else:
            tt, x_all, qd_all, tau_all, J_all = t, pose, qd, batch.tau, J
        m = len(tt) - 1
        wrench = np.zeros((n, 6))
        if m > 0:
            dt = np.diff(tt)
            qdd = (qd_all[1:] - qd_all[:-1]) / dt[:, None]
            xi = twist_from_rates(J_all[:m], qd_all[:m])
            st_m = legs(self.desc, x_all[:m])
            tau_model, _ = self.dynamics.tau_from_motion(x_all[:m], xi, theta_dd=qdd, st=st_m)
            w = wrench_estimate(J_all[:m], tau_all[:m], tau_model)
            wrench[n - m :] = w
        # remember the last samples
        self._t = np.concatenate([ht, t])[-_KEEP:]
        self._q = np.concatenate([hq, q])[-_KEEP:]
        self._qd = np.concatenate([hqd, qd])[-_KEEP:]
        self._pose = np.concatenate([hpose, pose])[-_KEEP:]
        self._tau = np.concatenate([htau, batch.tau])[-_KEEP:]
        self._J = np.concatenate([self._J[keep], J])[-_KEEP:]
        return PlatformStates(t, pose, twist, wrench)


def sense(batch: SampleBatch, desc: TFlexDescription = TFLEX) -> PlatformStates:
    """One-off sensing of a batch (a fresh block: no history)."""
    return TFlexSensing(desc)(batch)


__all__ = ["FloatArray", "TFlexSensing", "sense"]
