"""The contact wrench from the T-Flex's actuators: encoder angles and actuator torques ->
platform pose, twist and the contact wrench, through the robot's kinematics and its
nominal dynamics model.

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

Tare (the thesis's compensation of the tube and flange, thesis 5.5.2, done online): over
the first ``tare`` seconds of a run (the platform at rest, nothing on it but what is
mounted) the mean wrench is the static load the model does not know (a tube, a flange,
a model offset). From then on it is removed, and its vertical force, read as a mass
``m_p = -Fz / g``, is also removed under acceleration: the mounted load pushes with
``m_p (g - a)``, so ``w = w_raw - w_static + m_p a`` (force; ``a`` the platform's
acceleration from the encoders). A swaying (not rigid) load leaves its sway.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.constants import G
from app.plant import FloatArray, PlatformStates, SampleBatch
from app.tflex.description import TFLEX, TFlexDescription
from app.tflex.dynamics import TFlexDynamics, wrench_estimate
from app.tflex.kinematics import (
    LegState,
    fk_legs,
    fk_stream,
    jacobian_from_legs,
    legs,
)
from app.tflex.live_wrench import Legs, LiveWrench


class ActuatorWrenchSensing:
    """``SampleBatch -> PlatformStates`` for a plant with ``sensing == "joint"``."""

    def __init__(
        self,
        desc: TFlexDescription = TFLEX,
        dynamics: TFlexDynamics | None = None,
        tare: float = 0.1,
    ):
        if not (0.0 <= tare <= 10.0):
            raise ValueError(f"tare time {tare!r} s outside [0, 10]")
        self.desc = desc
        self.dynamics = dynamics if dynamics is not None else TFlexDynamics(desc)
        self.tare = tare
        self._live = LiveWrench(desc, self.dynamics)
        self.reset()

    def reset(self) -> None:
        # the last batches seen (references, newest last): a rewind starts inside them
        self._hist: list[tuple[Any, ...]] = []
        self._t_start: float | None = None
        self._tare_sum = np.zeros(6)
        self._tare_n = 0
        self.static_wrench = np.zeros(6)
        """the tare: static wrench of what is mounted (and model offsets), N, Nm"""
        self.payload_mass = 0.0
        """kg, from the tare's vertical force"""
        self.live_samples = 0
        """samples the live path took (one at a time, after the last one seen)"""

    def _previous(self, t0: float) -> tuple[Any, ...] | None:
        """(t, q, qd, pose, tau, twist, J, legs (1 row), J^-1) of the last sample seen
        before ``t0``."""
        for seg in reversed(self._hist):
            i = int(np.searchsorted(seg[0], t0 - 1e-9)) - 1
            if i >= 0:
                st: LegState | Legs = seg[7]
                if isinstance(st, Legs):  # a sample of the live path
                    row = LegState(*(getattr(st, f)[None] for f in _LEG))
                else:
                    row = LegState(*(getattr(st, f)[i : i + 1] for f in _LEG))
                return (*(a[i] for a in seg[:7]), row, seg[8][i])
        return None

    def __call__(self, batch: SampleBatch) -> PlatformStates:
        n = len(batch)
        if n == 0:
            z = np.zeros((0, 6))
            return PlatformStates(batch.t, z, z.copy(), z.copy())
        t, q, qd, tau = batch.t, batch.q, batch.qd, batch.tau
        if self._hist and t[0] < self._hist[0][0][0] - 1e-9:
            self.reset()  # the plant started over: time went back past any rewind
        if self._t_start is None:
            self._t_start = float(t[0])
        if n <= LIVE_MAX and self._hist and self._hist[-1][0][-1] < t[0] - 1e-9:
            live = self._live_samples(batch)
            if live is not None:  # else a jump: the batched FK from neutral below
                return live
        prev = self._previous(float(t[0]))
        # FK, warm-started by the linear predictor from the previous pose
        pose, st, err = fk_stream(
            self.desc,
            q,
            None if prev is None else prev[3],
            None if prev is None else prev[1],
            J_prev=None if prev is None else prev[6],
        )
        if np.any(err > 1e-9):  # far from any predictor (a jump): from neutral
            bad = err > 1e-9
            pose[bad], _, err_b = fk_legs(self.desc, q[bad])
            pose[bad] = np.where((err_b > 1e-9)[:, None], np.nan, pose[bad])
            st = legs(self.desc, pose)
        J = jacobian_from_legs(self.desc, st)
        # J^-1 once: the twist, the chain's accelerations and the torque projection need it
        Jinv = np.linalg.inv(J)
        twist = np.einsum("nij,nj->ni", Jinv, qd)
        # the wrench at the previous sample and at every sample of this batch but the last
        if prev is not None and n == 1:  # the live path: the previous sample alone
            st_m = prev[7]
            x_m, xi_m, J_m, tau_m = prev[3][None], prev[5][None], prev[6][None], prev[4][None]
            Ji_m = prev[8][None]
            qdd = (qd - prev[2]) / (t[0] - prev[0])
            first = 0
        elif prev is not None:
            st_p = prev[7]
            st_m = LegState(
                *(np.concatenate([getattr(st_p, f), getattr(st, f)[:-1]]) for f in _LEG)
            )
            x_m = np.concatenate([prev[3][None], pose[:-1]])
            xi_m = np.concatenate([prev[5][None], twist[:-1]])
            J_m = np.concatenate([prev[6][None], J[:-1]])
            Ji_m = np.concatenate([prev[8][None], Jinv[:-1]])
            tau_m = np.concatenate([prev[4][None], tau[:-1]])
            qdd = (
                np.diff(np.concatenate([prev[2][None], qd]), axis=0)
                / np.diff(np.concatenate([[prev[0]], t]))[:, None]
            )
            first = 0
        else:
            st_m = LegState(*(getattr(st, f)[:-1] for f in _LEG))
            x_m, xi_m, J_m, tau_m = pose[:-1], twist[:-1], J[:-1], tau[:-1]
            Ji_m = Jinv[:-1]
            qdd = np.diff(qd, axis=0) / np.diff(t)[:, None]
            first = 1
        wrench = np.zeros((n, 6))
        if len(x_m):
            tau_model, _, acc = self.dynamics.inverse_dynamics(
                x_m, xi_m, theta_dd=qdd, st=st_m, J=J_m, Jinv=Ji_m
            )
            raw = wrench_estimate(J_m, tau_m, tau_model)
            wrench[first:] = self._tared(
                raw, acc, np.concatenate([[prev[0]], t[:-1]]) if prev is not None else t[:-1]
            )
        self._hist = [*self._hist[-1:], (t, q, qd, pose, tau, twist, J, st, Jinv)]
        return PlatformStates(t, pose, twist, wrench)

    def _live_samples(self, batch: SampleBatch) -> PlatformStates | None:
        """A few samples after the last one seen (a robot's tick, or a late link's few),
        one at a time by the live path; None where one of them needs the batched FK (the
        block then stands where it stood)."""
        if len(batch) == 1:
            return self._live_sample(batch, self._hist[-1])
        hist, tare, k = self._hist, self._tare_state(), self.live_samples
        out = []
        for i in range(len(batch)):
            s = slice(i, i + 1)
            row = self._live_sample(
                SampleBatch(batch.t[s], batch.q[s], batch.qd[s], batch.tau[s]), self._hist[-1]
            )
            if row is None:
                self._hist, self.live_samples = hist, k
                self._tare_restore(tare)
                return None
            out.append(row)
        return PlatformStates(
            batch.t, *(np.concatenate([getattr(r, f) for r in out]) for f in _STATES)
        )

    def _tare_state(self) -> tuple[FloatArray, int, FloatArray, float]:
        return self._tare_sum.copy(), self._tare_n, self.static_wrench, self.payload_mass

    def _tare_restore(self, st: tuple[FloatArray, int, FloatArray, float]) -> None:
        self._tare_sum, self._tare_n, self.static_wrench, self.payload_mass = st

    def _live_sample(self, batch: SampleBatch, seg: tuple[Any, ...]) -> PlatformStates | None:
        """The live path (app.tflex.live_wrench): one sample after the last one seen."""
        t, th, thd = float(batch.t[0]), batch.q[0], batch.qd[0]
        t_p, th_p, thd_p, x_p, tau_p, xi_p, J_p = (a[-1] for a in seg[:7])
        Ji_p = seg[8][-1]
        fk = self._live.pose(th, x_p, th_p, Ji_p)
        if fk is None:
            return None
        x, lg = fk
        J = self._live.jacobian(lg)
        Jinv = np.linalg.inv(J)
        xi = Jinv @ thd
        lg_p = seg[7] if isinstance(seg[7], Legs) else _legs_row(seg[7])
        tau_model, xid = self._live.inverse_dynamics(
            x_p, xi_p, (thd - thd_p) / (t - t_p), lg_p, Ji_p
        )
        raw = -(J_p.T @ (tau_p - tau_model))  # wrench_estimate
        wrench = self._tared_sample(raw, xid, float(t_p))
        pose, twist = x[None], xi[None]
        # one segment a sample: keep as many samples as two batches of LIVE_MAX for a rewind
        self._hist = [
            *self._hist[1 - 2 * LIVE_MAX :],
            (batch.t, batch.q, batch.qd, pose, batch.tau, twist, J[None], lg, Jinv[None]),
        ]
        self.live_samples += 1
        return PlatformStates(batch.t, pose, twist, wrench[None])

    def _tared_sample(self, raw: FloatArray, acc: FloatArray, t: float) -> FloatArray:
        """:meth:`_tared` for one sample."""
        assert self._t_start is not None
        if t < self._t_start + self.tare - 1e-9:
            self._tare_sum += raw
            self._tare_n += 1
            self.static_wrench = self._tare_sum / self._tare_n
            self.payload_mass = max(0.0, -float(self.static_wrench[2]) / G)
            return raw
        if self._tare_n == 0:
            return raw
        out = raw - self.static_wrench
        out[:3] += self.payload_mass * acc[:3]
        return out

    def _tared(self, raw: FloatArray, acc: FloatArray, t: FloatArray) -> FloatArray:
        """Collect the tare over its window, then remove it (module docstring)."""
        assert self._t_start is not None
        end = self._t_start + self.tare
        inside = t < end - 1e-9
        if np.any(inside):
            self._tare_sum += raw[inside].sum(0)
            self._tare_n += int(inside.sum())
            self.static_wrench = self._tare_sum / self._tare_n
            self.payload_mass = max(0.0, -float(self.static_wrench[2]) / G)
            out = raw.copy()
            out[~inside] = self._compensate(raw[~inside], acc[~inside])
            return out
        if self._tare_n == 0:
            return raw
        return self._compensate(raw, acc)

    def _compensate(self, raw: FloatArray, acc: FloatArray) -> FloatArray:
        out = raw - self.static_wrench
        out[:, :3] += self.payload_mass * acc[:, :3]
        return out


_LEG = ("theta", "R", "anchors", "arms", "tips", "rods")
_STATES = ("pose", "twist", "wrench")

LIVE_MAX = 4
"""Batches of up to this many samples after the last one seen go one sample at a time
through the live path (cheaper than the batched path's fixed cost up to about here)."""


def _legs_row(st: LegState) -> Legs:
    """The last sample of a batch's legs."""
    return Legs(*(getattr(st, f)[-1] for f in _LEG))


def estimate_batch(batch: SampleBatch, desc: TFlexDescription = TFLEX) -> PlatformStates:
    """One-off estimate of a batch (a fresh block: no history)."""
    return ActuatorWrenchSensing(desc)(batch)


__all__ = ["ActuatorWrenchSensing", "FloatArray", "estimate_batch"]
