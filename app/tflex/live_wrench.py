"""The live path of the actuator wrench: one sample a tick (the robot's 1 kHz stream).

The same equations as the batched path (``app.tflex.kinematics``, ``app.tflex.dynamics``,
``app.tflex.wrench``), written for ONE sample on (6 legs, 3) arrays with the geometry's
constants prepared once, so that a sample costs tens of numpy calls and one pinocchio
``rnea`` instead of hundreds of calls on (1, 6, 3) arrays:

- pose: the linear predictor ``x_prev + J_prev^-1 (theta - theta_prev)``, then chord
  Newton steps ``x <- x (+) J_prev^-1 (theta - ik(x))`` on the closed-form IK until the
  residual is below 1e-10 rad (the batched FK's tolerance); the rotation is carried as a
  matrix (``exp([dw]) R``) and turned into the contract's rotation vector once;
- twist ``xi = J^-1 theta_dot``; the previous sample's wrench
  ``w = -J^T (tau_meas - J^-T G^T (rnea(q, v, a) + K q_flex))`` with the chain's joint
  rates and accelerations of :func:`app.tflex.dynamics.chain_state` (the forward
  difference of the drives' rates, as in the batched path).

The results equal the batched path's to rounding (sums and products in another order)
and to the FK's tolerance: ``tests/test_tflex_live.py`` bounds the difference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import numpy as np
import pinocchio as pin

from app.geometry import skew
from app.plant import FloatArray
from app.tflex.description import TFlexDescription
from app.tflex.dynamics import TFlexDynamics

FK_TOL = 1e-10
"""rad: the FK's residual, as the batched path's ``fk_stream``."""

_P = np.array([1, 2, 0])
_Q = np.array([2, 0, 1])
_ONES3 = np.ones(3)
_ONES6 = np.ones(6)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a x b over the last axis (broadcasting)."""
    out: FloatArray = a.take(_P, -1) * b.take(_Q, -1) - a.take(_Q, -1) * b.take(_P, -1)
    return out


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    """a . b over the last axis of (..., 3) arrays."""
    out: FloatArray = (a * b) @ _ONES3
    return out


def _apply(M: FloatArray, v: FloatArray) -> FloatArray:
    """``M[l] @ v[l]`` for every leg l: (6, i, j), (6, j) -> (6, i)."""
    out: FloatArray = (M @ v[:, :, None])[:, :, 0]
    return out


def rotation(rv: FloatArray) -> FloatArray:
    """Rotation vector (3,) -> matrix (Rodrigues, ``app.geometry.rotvec_to_matrix``'s
    formula and series, on floats)."""
    x, y, z = rv.tolist()
    xx, yy, zz = x * x, y * y, z * z
    th2 = xx + yy + zz
    th = math.sqrt(th2)
    if th < 1e-6:
        s, c = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        s, c = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    cxy, cxz, cyz = c * x * y, c * x * z, c * y * z
    sx, sy, sz = s * x, s * y, s * z
    return np.array(
        [
            [1.0 - c * (yy + zz), cxy - sz, cxz + sy],
            [cxy + sz, 1.0 - c * (xx + zz), cyz - sx],
            [cxz - sy, cyz + sx, 1.0 - c * (xx + yy)],
        ]
    )


def rotation_vector(R: FloatArray) -> list[float]:
    """Matrix -> rotation vector for rotations below pi
    (``app.geometry.matrix_to_rotvec``'s formula, on floats)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    th = math.acos(min(1.0, max(-1.0, (r00 + r11 + r22 - 1.0) / 2.0)))
    f = 0.5 + th * th / 12.0 if th < 1e-6 else th / (2.0 * math.sin(th))
    return [(r21 - r12) * f, (r02 - r20) * f, (r10 - r01) * f]


def quaternion_xyzw(R: FloatArray) -> list[float]:
    """Rotation matrix -> pinocchio's unit quaternion (x, y, z, w), as ``_quat_xyzw``."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    w = 0.5 * math.sqrt(max(1.0 + r00 + r11 + r22, 1e-300))
    return [(r21 - r12) / (4 * w), (r02 - r20) / (4 * w), (r10 - r01) / (4 * w), w]


@dataclass(frozen=True, slots=True)
class Legs:
    """Every leg's geometry at one pose, (6, 3) unless noted (``kinematics.LegState``'s
    fields for one sample)."""

    theta: FloatArray  # (6,)
    R: FloatArray  # (3, 3)
    anchors: FloatArray
    arms: FloatArray
    tips: FloatArray
    rods: FloatArray


class LiveWrench:
    """One sample's pose, twist, Jacobian and, for the sample before it, the inverse
    dynamics and the raw contact wrench (module docstring)."""

    def __init__(self, desc: TFlexDescription, dynamics: TFlexDynamics) -> None:
        a, L = desc.crank_length, desc.rod_length
        self._L = L
        self._b = desc.base_points
        self._s_T = np.ascontiguousarray(desc.platform_anchors)
        self._p0 = desc.neutral_position
        self._E12 = np.stack([2 * a * desc.crank_e1, 2 * a * desc.crank_e2], 1)  # (6, 2, 3)
        self._C0 = a * a - L * L
        self._branch = desc.ik_branch
        self._aE1, self._aE2 = a * desc.crank_e1, a * desc.crank_e2
        self._u = desc.hinge_axes
        self._U = skew(desc.hinge_axes)  # (6, 3, 3): U[l] @ v = u_l x v
        self._V, self._KV, self._KKV = desc.crank_frames
        self._k = np.array([0.0, desc.k_flex_u, desc.k_flex_u])
        self._model = dynamics.model
        self._data = dynamics.model.createData()
        # pinocchio's q, v, a of the tree, filled in place every sample
        self._Q = np.zeros(25)
        self._Vt = np.zeros(24)
        self._At = np.zeros(24)

    # ------------------------------------------------------------------ kinematics
    def legs(self, p: FloatArray, R: FloatArray) -> Legs:
        """Closed-form IK with every leg's geometry (``kinematics.legs``)."""
        arms = self._s_T @ R.T
        P = arms + (self._p0 + p)
        w = P - self._b
        AB = _apply(self._E12, w)
        A, B = AB[:, 0], AB[:, 1]
        C = (w * w) @ _ONES3 + self._C0
        with np.errstate(invalid="ignore"):
            ac = np.arccos(C / np.sqrt(A * A + B * B))
        theta = np.arctan2(B, A) + self._branch * ac
        if not np.abs(theta).max() <= math.pi:
            theta = np.where(theta > np.pi, theta - 2 * np.pi, theta)
            theta = np.where(theta <= -np.pi, theta + 2 * np.pi, theta)
        tips = self._b + (np.cos(theta)[:, None] * self._aE1 + np.sin(theta)[:, None] * self._aE2)
        return Legs(theta, R, P, arms, tips, (P - tips) / self._L)

    def jacobian(self, lg: Legs) -> FloatArray:
        """J = d(theta)/d(xi) (6, 6): rows ``[n, r x n] / (n . (u x (c - b)))``."""
        den = _dot(lg.rods, _apply(self._U, lg.tips - self._b))
        J = np.empty((6, 6))
        J[:, :3] = lg.rods
        J[:, 3:] = _cross(lg.arms, lg.rods)
        J /= den[:, None]
        return J

    def pose(
        self, theta: FloatArray, x_prev: FloatArray, theta_prev: FloatArray, Jinv_prev: FloatArray
    ) -> tuple[FloatArray, Legs] | None:
        """FK by the predictor and chord Newton steps (module docstring); None where the
        residual does not fall below ``FK_TOL`` in four steps (a jump: the batched FK)."""
        x = x_prev + Jinv_prev @ (theta - theta_prev)
        p, R = x[:3], rotation(x[3:])
        for _ in range(4):
            lg = self.legs(p, R)
            r = theta - lg.theta
            err = np.abs(r).max()
            if err < FK_TOL:
                return np.array([*p.tolist(), *rotation_vector(R)]), lg
            if not err < 1e-3:
                return None
            d = Jinv_prev @ r
            p, R = p + d[:3], rotation(d[3:]) @ R
        return None

    # ------------------------------------------------------------------ dynamics
    def inverse_dynamics(
        self,
        x: FloatArray,
        xi: FloatArray,
        theta_dd: FloatArray,
        lg: Legs,
        Jinv: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """Actuator torques (6,) of the nominal robot and the platform's twist rate (6,)
        for the motion (x, xi) with actuator accelerations ``theta_dd``:
        ``tau = J^-T G^T (rnea(q, v, a) + K q)`` (``TFlexDynamics.inverse_dynamics``)."""
        q, qd, qdd, rows, xid = self._chain(xi, theta_dd, lg, Jinv)
        Q, V, A = self._Q, self._Vt, self._At
        R = lg.R
        Q[:18] = q.ravel()
        Q[18:21] = x[:3]
        Q[21:] = quaternion_xyzw(R)
        # the platform's twist and twist rate in its own axes: rows of (v, w, v_dot, w_dot) R
        loc = np.concatenate((xi, xid)).reshape(4, 3) @ R
        V[:18] = qd.ravel()
        V[18:] = loc[:2].ravel()
        A[:18] = qdd.ravel()
        A[18:21] = loc[2] - _cross(loc[1], loc[0])
        A[21:] = loc[3]
        F = pin.rnea(self._model, self._data, Q, V, A)
        # tau = J^-T G^T (F + K q): each leg's joints, then the legs, then the platform
        g = (((F[:18].reshape(6, 3) + self._k * q)[:, None, :]) @ rows)[:, 0, :]
        Fxi = np.concatenate(
            (_ONES6 @ g + R @ F[18:21], _ONES6 @ _cross(lg.arms, g) + R @ F[21:24])
        )
        return Jinv.T @ Fxi, xid

    def _chain(
        self, xi: FloatArray, theta_dd: FloatArray, lg: Legs, Jinv: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """The legs' joint coordinates, rates and accelerations (6, 3), the rows that map
        an anchor's velocity to its leg's joint rates (6, 3, 3) and the twist rate (6,),
        by :func:`app.tflex.dynamics.chain_state`'s equations."""
        c = np.cos(lg.theta)[:, None, None]
        s = np.sin(lg.theta)[:, None, None]
        W = self._V + s * self._KV + (1.0 - c) * self._KKV  # a1, a2, n0 turned with the crank
        a1w, a2c, n0w = W[:, 0], W[:, 1], W[:, 2]
        nrm = lg.rods
        proj = _apply(W, nrm)  # n in the turned frame (a1, a2, n0): a unit vector
        p1, p2 = proj[:, 1], proj[:, 2]
        h = np.hypot(p1, p2)  # cos beta
        beta = np.arctan2(proj[:, 0], h)
        alpha = np.arctan2(-p1, p2)
        ca, sa = (p2 / h)[:, None], (-p1 / h)[:, None]
        a2w = a2c * ca + n0w * sa
        ln = self._L * nrm
        # the joints' columns [c0 c1 c2] = [u x (P - b), a1 x l n, a2 x l n] and their inverse
        X = _cross(W, ln[:, None, :])
        cols = np.empty((6, 3, 3))
        cols[:, :, 0] = _apply(self._U, lg.anchors - self._b)
        cols[:, :, 1] = X[:, 0]
        cols[:, :, 2] = ca * X[:, 1] + sa * X[:, 2]
        rows = cast(FloatArray, np.linalg.inv(cols))
        v, w = xi[:3], xi[3:]
        qd = _apply(rows, v + _cross(w, lg.arms))
        # the rod tip's velocity-product acceleration (dynamics._tip_bias): the rod's angular
        # velocity w3 = th_dot u + al_dot a1 + be_dot a2 and its rate at zero joint
        # accelerations th_dot u x w3 + al_dot be_dot a1 x a2 (a1 x a2 = cos a n0 - sin a a2c)
        axes = np.empty((6, 3, 3))
        axes[:, 0] = self._u
        axes[:, 1] = a1w
        axes[:, 2] = a2w
        w3 = (qd[:, None, :] @ axes)[:, 0]
        td = qd[:, 0:1]
        wdot3 = td * _apply(self._U, w3) + (qd[:, 1:2] * qd[:, 2:3]) * (ca * n0w - sa * a2c)
        bias = (
            -(td * td) * (lg.tips - self._b)
            + _cross(wdot3, ln)
            + w3 * _dot(w3, ln)[:, None]
            - ln * _dot(w3, w3)[:, None]
        )
        centripetal = w * _dot(w, lg.arms)[:, None] - lg.arms * float(w @ w)
        # J xi_dot = theta_dd - J_dot xi: the actuator's row of the inverse (n / (n . c0))
        # on both sides of the anchor's acceleration
        xid = Jinv @ (theta_dd - _dot(rows[:, 0], centripetal - bias))
        acc = xid[:3] + _cross(xid[3:], lg.arms) + centripetal - bias
        q = np.empty((6, 3))
        q[:, 0] = lg.theta
        q[:, 1] = alpha
        q[:, 2] = beta
        return q, qd, _apply(rows, acc), rows, xid
