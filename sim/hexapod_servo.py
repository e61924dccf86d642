"""The simulated T-Flex servo's reference: the commanded setpoints, their closed-form IK
``theta_ref`` per control tick with its history for the backward differences, and the
nominal model's inverse dynamics as feedforward (``tau_ff = A theta_ref_dd + b``).

Per tick ``j`` the setpoint pose is the linear interpolation of the commanded setpoints
(held outside them), ``theta_ref`` its IK, ``theta_ref_dot`` and ``theta_ref_dd`` backward
differences over the two ticks before. Everything is deterministic per tick, so a
lookahead run that rewinds and recomputes gets the same as a paced run
(:mod:`sim.hexapod`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.plant import FloatArray, SetpointHorizon
from app.tflex.description import TFlexDescription
from app.tflex.dynamics import TFlexDynamics
from app.tflex.kinematics import LegState, jacobian_from_legs, legs

_LEG_FIELDS = ("theta", "R", "anchors", "arms", "tips", "rods")


@dataclass(frozen=True)
class ServoCommand:
    """The servo's command for a run of ticks: ``theta_ref`` (n, 6), its backward
    difference rate ``theta_ref_dot`` (n, 6), the feedforward torque ``tau_ff`` (n, 6),
    and whether some setpoint was outside the workspace (held at the last good one)."""

    theta_ref: FloatArray
    theta_ref_dot: FloatArray
    tau_ff: FloatArray
    unreachable: bool


class ServoReference:
    """The setpoint schedule, the ``theta_ref`` history and the held feedforward of one
    simulated T-Flex; ``back`` is how many ticks of ``theta_ref`` a rewind can need."""

    def __init__(
        self,
        desc: TFlexDescription,
        dyn: TFlexDynamics,
        tick: float,
        ff_every: int,
        back: int,
    ) -> None:
        self.desc = desc
        self._dyn = dyn
        self._tick = tick
        self._ff_every = ff_every
        self._back = back
        self.reset()

    def reset(self) -> None:
        """No setpoints, no history: the servo holds neutral."""
        self._sp_t = np.zeros(0)
        self._sp_pose = np.zeros((0, 6))
        self._ref_j = np.zeros(0, dtype=np.int64)  # theta_ref history (backward differences)
        self._ref_th = np.zeros((0, 6))
        A0, b0 = self._dyn.joint_space(np.zeros((1, 6)), np.zeros((1, 6)))
        self._ff0 = (A0[0], b0[0])  # A and b holding neutral
        self._ff_j = np.zeros(0, dtype=np.int64)
        self._ff_A = np.zeros((0, 6, 6))
        self._ff_b = np.zeros((0, 6))
        self._last_ref: tuple[FloatArray, FloatArray] | None = None

    def accept(self, horizon: SetpointHorizon, oldest: float) -> None:
        """Take the setpoints of ``horizon`` in place of those from its first time on;
        forget the ones no interpolation can reach any more (one before ``oldest``, the
        oldest time a rewind can return to, stays)."""
        t0 = float(horizon.t[0])
        keep = self._sp_t < t0 - 1e-12
        keep[: max(int(np.searchsorted(self._sp_t, oldest)) - 1, 0)] = False
        self._sp_t = np.concatenate([self._sp_t[keep], horizon.t])
        self._sp_pose = np.concatenate([self._sp_pose[keep], horizon.pose])

    def command_at(self, js: np.ndarray) -> ServoCommand:
        """The servo's command for ticks ``js`` (consecutive), stored for the ticks after."""
        tick = self._tick
        n = len(js)
        pose_ref = self._reference((js * tick).astype(np.float64))
        st_ref: LegState | None = None
        if n == 1 and self._last_ref is not None and np.array_equal(pose_ref, self._last_ref[0]):
            th_ref = self._last_ref[1]  # holding a pose: same IK
        else:
            st_ref = legs(self.desc, pose_ref)
            th_ref = st_ref.theta
        self._last_ref = (pose_ref[-1:], th_ref[-1:])
        bad = ~np.all(np.isfinite(th_ref), axis=1)
        hist = np.concatenate([self._ref_before(int(js[0])), th_ref])
        unreachable = bool(np.any(bad))
        if unreachable:
            for i in np.flatnonzero(bad):
                hist[i + 2] = hist[i + 1]
                pose_ref[i] = pose_ref[i - 1] if i > 0 else 0.0
            th_ref = hist[2:]
            st_ref = None  # the poses changed
        ff = self._feedforward(js, pose_ref, hist, st_ref)
        thd_ref = (th_ref - hist[1:-1]) / tick
        self._ref_store(js, th_ref)
        return ServoCommand(th_ref, thd_ref, ff, unreachable)

    def _reference(self, t: FloatArray) -> FloatArray:
        """Setpoint poses at times t: linear interpolation, held outside."""
        if len(self._sp_t) == 0:
            return np.zeros((len(t), 6))
        out = np.empty((len(t), 6))
        for a in range(6):
            out[:, a] = np.interp(t, self._sp_t, self._sp_pose[:, a])
        return out

    def _feedforward(
        self,
        js: np.ndarray,
        pose_ref: FloatArray,
        hist: FloatArray,
        st_ref: LegState | None = None,
    ) -> FloatArray:
        """The nominal model's torque at the reference (the T-Flex's non-adaptive
        feedforward): ``tau_ff = A theta_ref_dd + b`` with the joint-space inertia ``A``
        and the bias ``b`` (gravity, flexures, velocity terms) of the inverse dynamics at
        every ``ff_every``-th tick (``TFlexDynamics.joint_space``), held until
        the next, while the reference acceleration is applied every tick (it changes in
        milliseconds, A and b with the configuration). Rates by backward differences of
        theta_ref; ``hist`` (n + 2, 6): theta_ref at the two ticks before and at each
        tick; ``st_ref``: the legs at ``pose_ref`` when the caller has them. Deterministic
        per tick, so paced and lookahead runs compute the same."""
        tick, N = self._tick, self._ff_every
        th = hist[2:]
        th1 = hist[1:-1]
        thdd = (th - 2 * th1 + hist[:-2]) / tick**2
        idx = np.flatnonzero(js % N == 0)
        keep = self._ff_j < js[0]
        if len(idx):
            thd = (th[idx] - th1[idx]) / tick
            st = (
                legs(self.desc, pose_ref[idx])
                if st_ref is None
                else LegState(*(getattr(st_ref, f)[idx] for f in _LEG_FIELDS))
            )
            J = jacobian_from_legs(self.desc, st)
            xi = np.asarray(np.linalg.solve(J, thd[..., None])[..., 0], dtype=np.float64)
            A_new, b_new = self._dyn.joint_space(pose_ref[idx], xi, st=st, J=J)
            self._ff_j = np.concatenate([self._ff_j[keep], js[idx]])[-64:]
            self._ff_A = np.concatenate([self._ff_A[keep], A_new])[-64:]
            self._ff_b = np.concatenate([self._ff_b[keep], b_new])[-64:]
        elif not np.all(keep):
            self._ff_j, self._ff_A, self._ff_b = (
                self._ff_j[keep],
                self._ff_A[keep],
                self._ff_b[keep],
            )
        # the hold for each tick: the last A, b computed at or before it
        k = np.searchsorted(self._ff_j, js, side="right") - 1
        if np.any(k < 0):  # before any (the start): holding neutral
            A0, b0 = self._ff0
            A = np.where((k < 0)[:, None, None], A0, self._ff_A[np.maximum(k, 0)])
            b = np.where((k < 0)[:, None], b0, self._ff_b[np.maximum(k, 0)])
        else:
            A, b = self._ff_A[k], self._ff_b[k]
        return np.asarray((A @ thdd[..., None])[..., 0] + b)

    def _ref_store(self, js: np.ndarray, th: FloatArray) -> None:
        """theta_ref per tick, kept as far back as a rewind can reach."""
        back = self._back
        keep = self._ref_j < js[0]
        self._ref_j = np.concatenate([self._ref_j[keep], js])[-back - len(js) :]
        self._ref_th = np.concatenate([self._ref_th[keep], th])[-back - len(js) :]

    def _ref_before(self, j: int) -> FloatArray:
        """theta_ref at ticks j-2, j-1 (zeros = neutral before the first tick)."""
        out = np.zeros((2, 6))
        for k, jj in enumerate((j - 2, j - 1)):
            i = int(np.searchsorted(self._ref_j, jj))
            if i < len(self._ref_j) and self._ref_j[i] == jj:
                out[k] = self._ref_th[i]
            elif k == 1:
                out[k] = out[0]
        return out
