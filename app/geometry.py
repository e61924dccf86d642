"""Rotations shared by every layer (the bottom of the stack, beside ``app.plant``).

Pure numpy, vectorised over leading axes. The platform's orientation is a rotation
vector ``r = θ u`` (the contract in ``app.plant``); both the controller (the platform
normal at a contact) and the robot's kinematics turn it into a matrix here.
"""

from __future__ import annotations

import numpy as np

from app.plant import FloatArray


def skew(v: FloatArray) -> FloatArray:
    """The cross-product matrix ``[v]x`` (``[v]x w = v x w``) of v (..., 3) -> (..., 3, 3)."""
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def axis_rotation(axis: FloatArray, angle: FloatArray | float) -> FloatArray:
    """Rotations by ``angle`` (...) about unit axes (..., 3) -> (..., 3, 3), Rodrigues'
    formula ``R = I + sin θ [u]x + (1 - cos θ) [u]x²``."""
    K = skew(np.broadcast_to(axis, (*np.shape(angle), 3)))
    s = np.sin(angle)[..., None, None]
    c = (1.0 - np.cos(angle))[..., None, None]
    return np.asarray(np.eye(3) + s * K + c * (K @ K))


def rotvec_to_matrix(rv: FloatArray) -> FloatArray:
    """Rodrigues: (..., 3) -> (..., 3, 3),
    ``R = (1 - c th^2) I + s [v]x + c v v^T`` with ``s = sin th / th``,
    ``c = (1 - cos th) / th^2`` (series below 1e-6 rad); written out per element."""
    rv = np.asarray(rv, dtype=np.float64)
    x, y, z = rv[..., 0], rv[..., 1], rv[..., 2]
    xx, yy, zz = x * x, y * y, z * z
    th2 = xx + yy + zz
    th = np.sqrt(th2)
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    s = np.where(small, 1.0 - th2 / 6.0, np.sin(ths) / ths)
    c = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / (ths * ths))
    out = np.empty((*rv.shape[:-1], 3, 3))
    cxy, cxz, cyz = c * x * y, c * x * z, c * y * z
    sx, sy, sz = s * x, s * y, s * z
    out[..., 0, 0] = 1.0 - c * (yy + zz)
    out[..., 1, 1] = 1.0 - c * (xx + zz)
    out[..., 2, 2] = 1.0 - c * (xx + yy)
    out[..., 0, 1] = cxy - sz
    out[..., 1, 0] = cxy + sz
    out[..., 0, 2] = cxz + sy
    out[..., 2, 0] = cxz - sy
    out[..., 1, 2] = cyz - sx
    out[..., 2, 1] = cyz + sx
    return out


def matrix_to_rotvec(R: FloatArray) -> FloatArray:
    """Inverse of :func:`rotvec_to_matrix` for rotations below pi: (..., 3, 3) -> (..., 3)."""
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    th = np.arccos(cos)
    v = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        -1,
    )
    s = np.sin(th)
    small = th < 1e-6
    f = np.where(small, 0.5 + th**2 / 12.0, th / (2.0 * np.where(small, 1.0, s)))
    return np.asarray(v * f[..., None])
