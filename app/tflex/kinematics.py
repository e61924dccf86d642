"""Kinematics of the 6-RUS hexapod, vectorised over samples.

Pose ``x = [x, y, z, rx, ry, rz]``: the platform's top surface centre relative to neutral
and a rotation vector (the contract in ``app.plant``). Twist ``xi = [v, w]``: the surface
centre's velocity and the platform's angular velocity, both in world axes. The Jacobian is
``J = d(theta)/d(xi)`` (6x6), so ``theta_dot = J xi`` and, by virtual work, a wrench ``w``
on the platform (about the surface centre) is balanced by actuator torques with
``J^T tau + w = 0``.

Rotations (rotation vector to matrix and back) are ``app.geometry``'s, shared with the
controller; ``rotvec_to_matrix`` and ``matrix_to_rotvec`` are importable from here too.

Inverse kinematics (closed form, derived): with ``w = P - b`` (anchor minus hinge), the rod
closure ``|w - a (cos th e1 + sin th e2)|^2 = l^2`` is
``A cos th + B sin th = C``, ``A = 2a w.e1``, ``B = 2a w.e2``, ``C = |w|^2 + a^2 - l^2``,
so ``th = atan2(B, A) +- acos(C / sqrt(A^2 + B^2))`` (the branch through neutral).

Jacobian row i (derived): the rod length is constant, so with the rod direction ``n``
``n . (v + w x r_i) = n . (u x (c - b)) th_dot``, i.e.
``J_i = [n, r_i x n] / (n . (u x (c - b)))``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.geometry import matrix_to_rotvec, rotvec_to_matrix
from app.plant import FloatArray
from app.tflex.description import TFLEX, TFlexDescription

_P = np.array([1, 2, 0])
_Q = np.array([2, 0, 1])


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a x b over the last axis (broadcasting), faster than np.cross for small arrays."""
    return np.asarray(a[..., _P] * b[..., _Q] - a[..., _Q] * b[..., _P])


def dot(a: FloatArray, b: FloatArray) -> FloatArray:
    """a . b over the last axis (broadcasting)."""
    return np.asarray((a * b).sum(-1))


@dataclass(frozen=True, slots=True)
class LegState:
    """Every leg's geometry at a batch of poses, (n, 6, 3) unless noted."""

    theta: FloatArray  # (n, 6)
    R: FloatArray  # (n, 3, 3) platform rotation
    anchors: FloatArray  # P_i, world
    arms: FloatArray  # r_i = R s_i, anchor relative to the surface centre, world
    tips: FloatArray  # c_i, crank tips, world
    rods: FloatArray  # n_i, unit rod directions, world


_LEG_FIELDS = ("theta", "R", "anchors", "arms", "tips", "rods")


def _as2d(pose: FloatArray) -> FloatArray:
    p = np.asarray(pose, dtype=np.float64)
    return p[None] if p.ndim == 1 else p


def legs(desc: TFlexDescription, pose: FloatArray) -> LegState:
    """Closed-form IK with every leg's geometry; unreachable legs give NaN angles."""
    x = _as2d(pose)
    R = rotvec_to_matrix(x[:, 3:])
    arms = np.einsum("nij,lj->nli", R, desc.platform_anchors)
    P = arms + (desc.neutral_position + x[:, None, :3])
    w = P - desc.base_points
    a, L = desc.crank_length, desc.rod_length
    A = np.einsum("nlk,lk->nl", w, 2 * a * desc.crank_e1)
    B = np.einsum("nlk,lk->nl", w, 2 * a * desc.crank_e2)
    C = np.einsum("nlk,nlk->nl", w, w) + (a * a - L * L)
    rho = np.sqrt(A * A + B * B)
    with np.errstate(invalid="ignore"):
        ac = np.arccos(C / rho)
    # the branch through neutral (its sign is a constant of the geometry)
    theta = np.arctan2(B, A) + desc.ik_branch * ac
    theta = np.where(theta > np.pi, theta - 2 * np.pi, theta)
    theta = np.where(theta <= -np.pi, theta + 2 * np.pi, theta)
    ct, st = np.cos(theta)[..., None], np.sin(theta)[..., None]
    tips = desc.base_points + a * (ct * desc.crank_e1 + st * desc.crank_e2)
    rods = (P - tips) / L
    return LegState(theta, R, P, arms, tips, rods)


def ik(desc: TFlexDescription, pose: FloatArray) -> FloatArray:
    """Pose (6,) or (n, 6) -> crank angles (6,) or (n, 6); NaN where unreachable."""
    th = legs(desc, pose).theta
    return th[0] if np.ndim(pose) == 1 else th


def jacobian_from_legs(desc: TFlexDescription, st: LegState) -> FloatArray:
    """J = d(theta)/d(xi), (n, 6, 6)."""
    n = st.rods
    lever = cross(desc.hinge_axes, st.tips - desc.base_points)
    den = dot(n, lever)[..., None]
    return np.concatenate([n, cross(st.arms, n)], axis=-1) / den


def jacobian(desc: TFlexDescription, pose: FloatArray) -> FloatArray:
    """J = d(theta)/d(xi) at pose (6,) -> (6, 6) or (n, 6) -> (n, 6, 6)."""
    J = jacobian_from_legs(desc, legs(desc, pose))
    return J[0] if np.ndim(pose) == 1 else J


LENGTH_SCALE = 0.12
"""Rotations are scaled by this length (the anchor radius) before taking the condition
number, so that metres and radians compare."""


def condition_number(
    desc: TFlexDescription, pose: FloatArray, length_scale: float = LENGTH_SCALE
) -> FloatArray:
    """cond(J diag(1, 1, 1, 1/L, 1/L, 1/L)): (n,) or scalar."""
    J = jacobian(desc, _as2d(pose))
    Js = J * np.array([1, 1, 1, 1 / length_scale, 1 / length_scale, 1 / length_scale])
    c = np.linalg.cond(Js)
    return c[0] if np.ndim(pose) == 1 else c


def compose(pose: FloatArray, dxi: FloatArray, R0: FloatArray | None = None) -> FloatArray:
    """Pose moved by a small twist step ``dxi`` (world axes): p + dv, exp([dw]) R
    (``R0``: the pose's rotation matrices, when the caller has them)."""
    x = _as2d(pose)
    d = _as2d(dxi)
    R = rotvec_to_matrix(d[:, 3:]) @ (rotvec_to_matrix(x[:, 3:]) if R0 is None else R0)
    return np.concatenate([x[:, :3] + d[:, :3], matrix_to_rotvec(R)], axis=1)


def fk_legs(
    desc: TFlexDescription,
    theta: FloatArray,
    guess: FloatArray | None = None,
    iterations: int = 12,
    tol: float = 1e-13,
) -> tuple[FloatArray, LegState, FloatArray]:
    """Forward kinematics by damped Newton on the closed-form IK, (n, 6) in:
    ``x <- x (+) s J(x)^-1 (theta - ik(x))``, the step ``s`` halved where it leaves the
    workspace or does not reduce the residual; quadratic convergence, 2-3 iterations
    from a pose within a few mm. Returns poses, their legs and the residual (rad)."""
    th = _as2d(theta)
    x = np.zeros((th.shape[0], 6)) if guess is None else _as2d(guess).copy()
    if x.shape[0] != th.shape[0]:
        x = np.broadcast_to(x[-1:], (th.shape[0], 6)).copy()
    st = legs(desc, x)
    err = np.max(np.abs(th - st.theta), axis=1)
    err = np.where(np.isfinite(err), err, np.inf)
    for _ in range(iterations):
        todo = err >= tol
        if not np.any(todo):
            break
        J = jacobian_from_legs(desc, st)
        dx = np.asarray(
            np.linalg.solve(J, np.nan_to_num(th - st.theta)[..., None])[..., 0], dtype=np.float64
        )
        step = np.where(todo, 1.0, 0.0)
        for _halving in range(8):
            xn = compose(x, dx * step[:, None])
            stn = legs(desc, xn)
            errn = np.max(np.abs(th - stn.theta), axis=1)
            errn = np.where(np.isfinite(errn), errn, np.inf)
            worse = todo & ~(errn < err)
            if not np.any(worse):
                break
            step[worse] *= 0.5
        better = errn < err
        if np.all(better | ~todo):
            x, st, err = xn, stn, np.where(todo, errn, err)
        else:
            x = np.where(better[:, None], xn, x)
            err = np.where(better, errn, err)
            st = legs(desc, x)
    return x, st, err


def fk_stream(
    desc: TFlexDescription,
    theta: FloatArray,
    x_prev: FloatArray | None,
    theta_prev: FloatArray | None,
    stride: int = 24,
    tol: float = 1e-10,
    J_prev: FloatArray | None = None,
) -> tuple[FloatArray, LegState, FloatArray]:
    """FK for a time series of crank angles (n, 6), fast: full Newton on every
    ``stride``-th sample (warm-started by the linear predictor from the previous sample
    ``x_prev``), then for the others the predictor from the nearest earlier anchor
    ``x_a + J_a^-1 (theta - theta_a)`` (second-order error) and one Newton step; rows
    still off by more than ``tol`` (rad; the encoders resolve 1.3e-8) get a second step,
    then the full damped Newton. Stride 24: a lookahead batch of 500 samples needs no
    anchors of anchors, and the FK costs 10 % less than at 16 (measured on hexapod-1d's
    batches; the same poses to 2e-11)."""
    th = _as2d(theta)
    n = th.shape[0]
    if n == 1 and x_prev is not None and theta_prev is not None and J_prev is not None:
        # the live path (one sample a tick): predictor and one Newton step
        x = _as2d(x_prev + np.linalg.solve(J_prev, th[0] - theta_prev))
        st = legs(desc, x)
        for _ in range(3):
            r = th - st.theta
            err = np.max(np.abs(r), axis=1)
            if err[0] < tol:
                return x, st, err
            if not err[0] < 1e-3:
                break
            # the Jacobian of the previous sample is close enough for a Newton step
            x = compose(x, _as2d(np.linalg.solve(J_prev, r[0])))
            st = legs(desc, x)
    idx = np.arange(0, n, stride)
    if len(idx) > stride:  # anchors of anchors: keep every predictor within a stride
        xa, sta, erra = fk_stream(desc, th[idx], x_prev, theta_prev, stride, tol, J_prev)
    else:
        if x_prev is None or theta_prev is None:
            guess = None
        else:
            J_p = jacobian_from_legs(desc, legs(desc, x_prev))[0] if J_prev is None else J_prev
            guess = x_prev + np.linalg.solve(J_p, (th[idx] - theta_prev).T).T
        xa, sta, erra = fk_legs(desc, th[idx], guess)
    if stride == 1 or n == 1:
        return xa, sta, erra
    k = np.arange(n) // stride
    Ja_inv = np.linalg.inv(jacobian_from_legs(desc, sta))[k]
    x = xa[k] + np.einsum("nij,nj->ni", Ja_inv, th - th[idx][k])
    st = legs(desc, x)
    J = jacobian_from_legs(desc, st)
    step = np.asarray(
        np.linalg.solve(J, np.nan_to_num(th - st.theta)[..., None])[..., 0], np.float64
    )
    x = compose(x, step, st.R)
    st = legs(desc, x)
    err = np.max(np.abs(th - st.theta), axis=1)
    bad = ~(err < tol)
    if np.any(bad):  # far from the anchor (a fast stretch): one more Newton step there
        sb = LegState(*(getattr(st, f)[bad] for f in _LEG_FIELDS))
        r = np.nan_to_num(th[bad] - sb.theta)
        xn = compose(x[bad], np.linalg.solve(jacobian_from_legs(desc, sb), r[..., None])[..., 0])
        stn = legs(desc, xn)
        en = np.max(np.abs(th[bad] - stn.theta), axis=1)
        ok = en < tol
        rows = np.flatnonzero(bad)[ok]
        x[rows] = xn[ok]
        err[rows] = en[ok]
        _set_rows(st, rows, stn, ok)
        bad[rows] = False
    if np.any(bad):
        xb, stb, eb = fk_legs(desc, th[bad], x[bad] if np.all(np.isfinite(x[bad])) else None)
        x[bad] = xb
        err[bad] = eb
        _set_rows(st, bad, stb)  # only those rows anew
    return x, st, err


def _set_rows(
    st: LegState, rows: FloatArray, src: LegState, pick: FloatArray | None = None
) -> None:
    """In place: rows ``rows`` of every field of ``st`` from ``src`` (its rows ``pick``)."""
    for f in _LEG_FIELDS:
        value = getattr(src, f)
        getattr(st, f)[rows] = value if pick is None else value[pick]


def fk(
    desc: TFlexDescription,
    theta: FloatArray,
    guess: FloatArray | None = None,
    tol: float = 1e-11,
) -> FloatArray:
    """Forward kinematics: crank angles (6,) or (n, 6) -> pose(s); ``guess`` default
    neutral. Rows that do not converge to ``tol`` (rad) are NaN."""
    x, _, err = fk_legs(desc, theta, guess)
    x = x.copy()
    x[~(err < tol)] = np.nan
    return x[0] if np.ndim(theta) == 1 else x


def twist_from_rates(J: FloatArray, qd: FloatArray) -> FloatArray:
    """xi = J^-1 theta_dot, (n, 6, 6), (n, 6) -> (n, 6)."""
    return np.asarray(np.linalg.solve(J, qd[..., None])[..., 0])


def neutral_angles(desc: TFlexDescription = TFLEX) -> FloatArray:
    """Crank angles at neutral (zero by construction of the description)."""
    return ik(desc, np.zeros(6))
