"""Closed-chain inverse dynamics of the T-Flex with pinocchio, the contact-wrench estimate
from the actuators, and the impact location from its moments.

The pinocchio model is built from the same description as the simulator (a tree: per leg
the actuator hinge, the U flexure's two hinges and the rod; the platform a free flyer), so
no dimension is typed twice. The chain is closed by projection (derived, the
Lagrange-d'Alembert principle): every tree velocity is a linear map of the platform twist,
``v = G(x) xi``, with ``G`` from the rod closures, so

    J^T tau = G^T (rnea(q, v, a) + K q_flex)        (J = d theta / d xi = the theta rows of G)

where ``K q_flex`` is the U flexures' spring torque the actuators must supply. With the
measured actuator torque ``tau_meas`` and an external wrench ``w`` on the platform (about
its top surface centre, world axes), ``J^T tau_meas + w = J^T tau_model``, hence

    w = -J^T (tau_meas - tau_model)                 (stack-notes; the thesis's eq. 5.2)

A ball pressing down gives ``Fz < 0``. For a normal force on a point ``r`` of the surface,
``M = r x F``: ``x = -My / Fz``, ``y = Mx / Fz`` (thesis eq. 5.3, signs derived).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from app.plant import FloatArray
from app.tflex.description import TFLEX, TFlexDescription
from app.tflex.kinematics import (
    LegState,
    cross,
    dot,
    fk,
    jacobian_from_legs,
    legs,
)


def build_pinocchio(desc: TFlexDescription) -> pin.Model:
    """The tree model (nq 25, nv 24): legs i = joints act{i}, flex{i}a, flex{i}b (q index
    3i, 3i+1, 3i+2), then the platform's free flyer (q 18..24, v 18..23)."""
    model = pin.Model()
    model.name = "tflex"
    a1, a2 = desc.flex_axes
    ci, ri = desc.crank_inertia_world(), desc.rod_inertia_world()
    eye = np.eye(3)
    for i in range(6):
        jc = model.addJoint(
            0,
            pin.JointModelRevoluteUnaligned(*desc.hinge_axes[i]),
            pin.SE3(eye, desc.base_points[i]),
            f"act{i}",
        )
        model.appendBodyToJoint(
            jc, pin.Inertia(desc.crank_mass, desc.crank_com()[i], ci[i]), pin.SE3.Identity()
        )
        ja = model.addJoint(
            jc,
            pin.JointModelRevoluteUnaligned(*a1[i]),
            pin.SE3(eye, desc.crank_length * desc.crank_e1[i]),
            f"flex{i}a",
        )
        jb = model.addJoint(
            ja, pin.JointModelRevoluteUnaligned(*a2[i]), pin.SE3.Identity(), f"flex{i}b"
        )
        model.appendBodyToJoint(
            jb, pin.Inertia(desc.rod_mass, desc.rod_com()[i], ri[i]), pin.SE3.Identity()
        )
    jp = model.addJoint(
        0, pin.JointModelFreeFlyer(), pin.SE3(eye, desc.neutral_position), "platform"
    )
    pb = desc.platform_body
    model.appendBodyToJoint(
        jp, pin.Inertia(pb.mass, np.array(pb.com), np.diag(pb.inertia)), pin.SE3.Identity()
    )
    return model


@dataclass(frozen=True, slots=True)
class ChainState:
    """The closed chain at a batch of samples: leg joint coordinates and the maps."""

    legs: LegState
    J: FloatArray  # (n, 6, 6) d theta / d xi
    q: FloatArray  # (n, 6, 3) per leg (theta, alpha, beta)
    qd: FloatArray  # (n, 6, 3)
    qdd: FloatArray  # (n, 6, 3)
    rows: FloatArray  # (n, 6, 3, 3): row k maps the anchor velocity to joint k's rate
    twist_rate: FloatArray  # (n, 6)
    Jinv: FloatArray | None = None  # (n, 6, 6) J^-1, when the caller gave it


def chain_state(
    desc: TFlexDescription,
    pose: FloatArray,
    twist: FloatArray,
    twist_rate: FloatArray | None = None,
    theta_dd: FloatArray | None = None,
    st: LegState | None = None,
    J: FloatArray | None = None,
    Jinv: FloatArray | None = None,
) -> ChainState:
    """Every leg's joint positions, rates and accelerations for platform motion
    (pose, twist, twist rate), derived from the rod closures:
    ``[u x (P - b), a1 x l n, a2 x l n] (th, al, be)_dot = v + w x r``; the accelerations
    add the velocity-product terms of the serial leg and of the platform point.
    Give either ``twist_rate`` or the actuators' ``theta_dd`` (then the twist rate follows
    from ``J xi_dot = theta_dd - (J_dot xi)``, the rod-direction projection of the same).
    The U angles: ``n_c = cos b cos a n0 - cos b sin a a2 + sin b a1`` in the crank frame.
    ``st``, ``J`` and ``Jinv`` (the legs, the Jacobian and its inverse at ``pose``), when
    the caller has them."""
    if st is None:
        st = legs(desc, pose)
    if J is None:
        J = jacobian_from_legs(desc, st)
    u = desc.hinge_axes
    V, KV, KKV = desc.crank_frames
    # a1, a2, n0 turned with the crank (Rodrigues: v + sin K v + (1 - cos) K^2 v)
    c = np.cos(st.theta)[..., None, None]
    s = np.sin(st.theta)[..., None, None]
    W = V + s * KV + (1.0 - c) * KKV  # (n, 6, 3 vectors, 3)
    a1w, a2c, n0w = W[..., 0, :], W[..., 1, :], W[..., 2, :]
    nrm = st.rods
    proj = np.einsum("nlij,nlj->nli", W, nrm)  # n . (a1w, a2c, n0w)
    beta = np.arcsin(np.clip(proj[..., 0], -1.0, 1.0))
    alpha = np.arctan2(-proj[..., 1], proj[..., 2])
    a2w = a2c * np.cos(alpha)[..., None] + n0w * np.sin(alpha)[..., None]
    ln = desc.rod_length * nrm
    c0 = cross(u, st.anchors - desc.base_points)
    c1 = cross(a1w, ln)
    c2 = cross(a2w, ln)
    # inverse of the column matrix [c0 c1 c2]: rows (c1 x c2, c2 x c0, c0 x c1) / det
    r0 = cross(c1, c2)
    det = dot(c0, r0)[..., None, None]
    rows = np.stack([r0, cross(c2, c0), cross(c0, c1)], -2) / det
    xi = np.asarray(twist, dtype=np.float64).reshape(-1, 6)
    v, w = xi[:, None, :3], xi[:, None, 3:]
    va = v + cross(w, st.arms)
    qd = np.einsum("nlij,nlj->nli", rows, va)
    bias = _tip_bias(desc, st, qd, (c, s), alpha, (a1w, a2c, n0w, a2w), ln)
    centripetal = w * dot(w, st.arms)[..., None] - st.arms * dot(w, w)[..., None]
    if twist_rate is None:
        if theta_dd is None:
            raise ValueError("chain_state: give twist_rate or theta_dd")
        # n . P_dd on both sides; the alpha, beta columns are perpendicular to n
        jdot_xi = -dot(nrm, bias - centripetal) / dot(nrm, c0)
        rhs = np.asarray(theta_dd, dtype=np.float64).reshape(-1, 6) - jdot_xi
        if Jinv is not None:
            xid = np.einsum("nij,nj->ni", Jinv, rhs)
        else:
            xid = np.asarray(np.linalg.solve(J, rhs[..., None])[..., 0], dtype=np.float64)
    else:
        xid = np.asarray(twist_rate, dtype=np.float64).reshape(-1, 6)
    xid = np.asarray(xid, dtype=np.float64)
    acc = xid[:, None, :3] + cross(xid[:, None, 3:], st.arms) + centripetal - bias
    qdd = np.einsum("nlij,nlj->nli", rows, acc)
    q = np.stack([st.theta, alpha, beta], -1)
    return ChainState(st, J, q, qd, qdd, rows, xid, Jinv)


def _tip_bias(
    desc: TFlexDescription,
    st: LegState,
    qd: FloatArray,
    cos_sin: tuple[FloatArray, FloatArray],
    alpha: FloatArray,
    frame: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    ln: FloatArray,
) -> FloatArray:
    """Velocity-product acceleration of the rod tip (q_dd = 0), derived in
    :func:`chain_state`'s docstring: ``w1 x (w1 x cb) = -th_dot^2 cb`` (u is a unit vector
    normal to the crank), and the cross products of the turned frame vectors follow from
    those of the fixed ones: ``u x (Rc v) = Rc (u x v) = cos K v + sin K^2 v``,
    ``a1 x a2 = n0``, ``a1 x n0 = -a2``."""
    c, s = cos_sin
    a1w, a2c, n0w, a2w = frame
    _V, KV, KKV = desc.crank_frames
    u = desc.hinge_axes
    td, ad, bd = qd[..., 0:1], qd[..., 1:2], qd[..., 2:3]
    UW = c * KV + s * KKV  # u x (a1w, a2c, n0w)
    ca, sa = np.cos(alpha)[..., None], np.sin(alpha)[..., None]
    u_a2w = ca * UW[..., 1, :] + sa * UW[..., 2, :]
    a1w_a2w = ca * n0w - sa * a2c
    wdot3 = ad * td * UW[..., 0, :] + bd * (td * u_a2w + ad * a1w_a2w)
    w3 = td * u + ad * a1w + bd * a2w
    cb = st.tips - desc.base_points
    bias: FloatArray = (
        -(td * td) * cb
        + cross(wdot3, ln)
        + w3 * dot(w3, ln)[..., None]
        - ln * dot(w3, w3)[..., None]
    )
    return bias


class TFlexDynamics:
    """Inverse dynamics of the nominal T-Flex (pinocchio), vectorised over samples
    (pinocchio's batched ``rnea`` on one thread, the rest in numpy)."""

    def __init__(self, desc: TFlexDescription = TFLEX) -> None:
        self.desc = desc
        self.model = build_pinocchio(desc)
        self.data = self.model.createData()
        # the batch in one C++ call (``rneaInParallel`` on one thread: the same rnea per
        # column, without a Python round trip per sample; 2.7 instead of 3.9 us a sample)
        self._pool = pin.ModelPool(self.model, 1)
        self._k = np.array([0.0, desc.k_flex_u, desc.k_flex_u])

    def tau_from_motion(
        self,
        pose: FloatArray,
        twist: FloatArray,
        twist_rate: FloatArray | None = None,
        theta_dd: FloatArray | None = None,
        st: LegState | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """Actuator torques (n, 6) of the nominal robot for the platform motion, and J.
        ``J^T tau = G^T (rnea + K q)`` (module docstring)."""
        tau, J, _ = self.inverse_dynamics(pose, twist, twist_rate, theta_dd, st)
        return tau, J

    def inverse_dynamics(
        self,
        pose: FloatArray,
        twist: FloatArray,
        twist_rate: FloatArray | None = None,
        theta_dd: FloatArray | None = None,
        st: LegState | None = None,
        J: FloatArray | None = None,
        Jinv: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """As :meth:`tau_from_motion`, also returning the platform's twist rate (n, 6);
        ``st``, ``J`` and ``Jinv`` (J^-1) at ``pose`` when the caller has them."""
        cs = chain_state(self.desc, pose, twist, twist_rate, theta_dd, st, J, Jinv)
        Q, V, A = self._tree_motion(cs, pose, twist)
        F = self._rnea(Q, V, A)
        R = cs.legs.R
        tau = self._project(F, cs.q, cs.rows, cs.legs.arms, R, cs.J, Jinv)
        return tau, cs.J, cs.twist_rate

    def joint_space(
        self,
        pose: FloatArray,
        twist: FloatArray,
        st: LegState | None = None,
        J: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """The actuators' torque as an affine map of their accelerations at (pose, twist):
        ``tau = A theta_dd + b``, A (n, 6, 6), b (n, 6). The tree's accelerations are affine
        in ``theta_dd``: ``a = a_0 + D theta_dd`` with ``D = G J^-1`` (``xi_dot = J^-1
        (theta_dd - J_dot xi)``, chain_state; G maps the platform's twist to the tree's
        velocities), and the torque projection is ``J^-T G^T = D^T``, so b is the inverse
        dynamics at ``theta_dd = 0`` and ``A = D^T M D`` with the tree's mass matrix M
        (pinocchio's crba; derived)."""
        x = np.asarray(pose, dtype=np.float64).reshape(-1, 6)
        n = x.shape[0]
        cs = chain_state(self.desc, x, twist, theta_dd=np.zeros((n, 6)), st=st, J=J)
        Q, V, A0 = self._tree_motion(cs, x, twist)
        b = self._project(self._rnea(Q, V, A0), cs.q, cs.rows, cs.legs.arms, cs.legs.R, cs.J)
        # D's columns: the tree's accelerations per unit actuator acceleration
        Xd = np.swapaxes(np.linalg.inv(cs.J), 1, 2)  # (n, i, 6): J^-1 e_i
        dacc = Xd[:, :, None, :3] + cross(Xd[:, :, None, 3:], cs.legs.arms[:, None])
        dqdd = np.einsum("nlab,nilb->nila", cs.rows, dacc)  # (n, i, leg, 3)
        Rt = np.swapaxes(cs.legs.R, 1, 2)
        dal = np.einsum("nab,nib->nia", Rt, Xd[:, :, :3])
        dwl = np.einsum("nab,nib->nia", Rt, Xd[:, :, 3:])
        D = np.concatenate([dqdd.reshape(n, 6, 18), dal, dwl], 2)  # (n, i, 24) = D^T
        M = np.empty((n, 24, 24))
        model, data, crba = self.model, self.data, pin.crba
        for k in range(n):
            M[k] = crba(model, data, Q[:, k])
        A = D @ M @ np.swapaxes(D, 1, 2)
        return A, b

    def _tree_motion(
        self, cs: ChainState, pose: FloatArray, twist: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The tree's q, v, a (columns: samples) for pinocchio, from the chain state."""
        xid = cs.twist_rate
        n = cs.q.shape[0]
        x = np.asarray(pose, dtype=np.float64).reshape(-1, 6)
        xi = np.asarray(twist, dtype=np.float64).reshape(-1, 6)
        R = cs.legs.R
        Rt = np.swapaxes(R, 1, 2)
        quat = _quat_xyzw(R)
        vl = (Rt @ xi[:, :3, None])[..., 0]
        wl = (Rt @ xi[:, 3:, None])[..., 0]
        al = (Rt @ xid[:, :3, None])[..., 0] - cross(wl, vl)
        wdl = (Rt @ xid[:, 3:, None])[..., 0]
        Q = _sample_columns(cs.q.reshape(n, 18), x[:, :3], quat)
        V = _sample_columns(cs.qd.reshape(n, 18), vl, wl)
        A = _sample_columns(cs.qdd.reshape(n, 18), al, wdl)
        return Q, V, A

    def _rnea(self, Q: FloatArray, V: FloatArray, A: FloatArray) -> FloatArray:
        """rnea per column, (24, n) -> (n, 24)."""
        Ft = np.empty((24, Q.shape[1]), order="F")
        pin.rneaInParallel(1, self._pool, Q, V, A, Ft)
        return Ft.T

    def _project(
        self,
        F: FloatArray,
        q: FloatArray,
        rows: FloatArray,
        arms: FloatArray,
        R: FloatArray,
        J: FloatArray,
        Jinv: FloatArray | None = None,
    ) -> FloatArray:
        """``tau = J^-T G^T (F + K q)``: the tree's joint forces onto the actuators."""
        n = F.shape[0]
        f_leg = F[:, :18].reshape(n, 6, 3) + self._k * q
        # G_k = [row_k, r x row_k]: sum over each leg's joints, then over the legs
        g = np.einsum("nlk,nlkj->nlj", f_leg, rows)  # (n, 6, 3)
        force = g.sum(1) + (R @ F[:, 18:21, None])[..., 0]
        moment = cross(arms, g).sum(1) + (R @ F[:, 21:24, None])[..., 0]
        Fxi = np.concatenate([force, moment], 1)
        if Jinv is not None:
            return np.asarray(np.einsum("nji,nj->ni", Jinv, Fxi))
        return np.asarray(np.linalg.solve(np.swapaxes(J, 1, 2), Fxi[..., None])[..., 0])

    def tau_model(
        self, q: FloatArray, qd: FloatArray, qdd: FloatArray, guess: FloatArray | None = None
    ) -> FloatArray:
        """tau_model(q, qd, qdd): actuator torques of the nominal robot from actuator
        angles, rates and accelerations, (6,) or (n, 6). Pose by FK, twist = J^-1 qd."""
        one = np.ndim(q) == 1
        th = np.atleast_2d(q)
        pose = fk(self.desc, th, guess)
        st = legs(self.desc, pose)
        J = jacobian_from_legs(self.desc, st)
        xi = np.asarray(np.linalg.solve(J, np.atleast_2d(qd)[..., None])[..., 0], np.float64)
        tau, _ = self.tau_from_motion(pose, xi, theta_dd=np.atleast_2d(qdd), st=st)
        return tau[0] if one else tau


def _sample_columns(*blocks: FloatArray) -> FloatArray:
    """Per-sample blocks (n, k_i) side by side as ONE Fortran-ordered (sum k_i, n) array:
    column j is sample j, what pinocchio's batched ``rneaInParallel`` reads without a copy."""
    out = np.empty((sum(b.shape[1] for b in blocks), blocks[0].shape[0]), order="F")
    row = 0
    for b in blocks:
        out[row : row + b.shape[1]] = b.T
        row += b.shape[1]
    return out


def _quat_xyzw(R: FloatArray) -> FloatArray:
    """Rotation matrices (n, 3, 3) -> unit quaternions (n, 4), pinocchio's x, y, z, w."""
    w = 0.5 * np.sqrt(np.maximum(1.0 + R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2], 1e-300))
    x = (R[:, 2, 1] - R[:, 1, 2]) / (4 * w)
    y = (R[:, 0, 2] - R[:, 2, 0]) / (4 * w)
    z = (R[:, 1, 0] - R[:, 0, 1]) / (4 * w)
    return np.stack([x, y, z, w], 1)  # rotations here stay far below 180 deg


def wrench_estimate(J: FloatArray, tau_meas: FloatArray, tau_model: FloatArray) -> FloatArray:
    """w = -J^T (tau_meas - tau_model): the wrench the ball exerts on the platform,
    [Fx, Fy, Fz, Mx, My, Mz] about the top surface centre (derived; module doc)."""
    d = np.asarray(tau_meas) - np.asarray(tau_model)
    return np.asarray(-np.einsum("...ji,...j->...i", J, d))


def impact_location(wrench: FloatArray, min_force: float = 0.5) -> FloatArray:
    """(x, y) of a normal load on the surface from the moments: x = -My/Fz, y = Mx/Fz;
    NaN where |Fz| < ``min_force`` (N). (..., 6) -> (..., 2)."""
    w = np.asarray(wrench, dtype=np.float64)
    fz = w[..., 2]
    ok = np.abs(fz) >= min_force
    safe = np.where(ok, fz, 1.0)
    xy = np.stack([-w[..., 4] / safe, w[..., 3] / safe], -1)
    return np.where(ok[..., None], xy, np.nan)
