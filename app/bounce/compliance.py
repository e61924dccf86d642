"""The platform's tilt compliance under the ball's push, learnt online (sideways bouncing).

A platform held by servos of finite stiffness turns while the ball pushes it off centre:
on the simulated T-Flex a tennis ball landing 50 mm from the centre after a 0.5 m apex
turns the plate by about 1.7 mrad by the end of the contact (its moment, 2.6 N m at the
peak, against the servos' rotational stiffness). The contact is frictionless, so the
impulse follows the normal at each instant; its direction is that of the force-weighted
mean tilt ``θ̄`` (``Impact.tilt_mean``), not of the tilt at the contact start. Over the
flight to the next landing (about 0.64 s) 1 mrad of normal is 4 mm of landing.

Model (derived here; linear, as the servo's small deflections are; the thesis's robot
is silent on it): the
deflection the impulse sees is proportional to the moment impulse about the surface
centre,

.. math:: \\bar θ - θ_0 = C\\, H, \\qquad H = \\int M_{xy}\\, dt = (r × (-J n))_{xy},

with ``θ_0`` the tilt at the contact start, ``r`` the contact point relative to the
surface centre, ``J`` the impulse along the normal ``n``, and ``C`` a 2 x 2 matrix
(rad per N m s). ``C`` is estimated by a Kalman filter per row over the bounces (the
entries a random walk with standard deviation ``q`` per bounce, each bounce's measured
deflection with standard deviation ``noise``); an axis the bounces never excite keeps
its prior, zero. To land where the law wants, the tilt commanded for the window is the
wanted one less the deflection the predicted push will cause: ``θ_cmd = θ* - C Ĥ``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.plant import FloatArray


@dataclass(frozen=True, slots=True)
class ComplianceState:
    """Estimate of ``C`` (rows: rx, ry; columns: H_x, H_y) and its covariance per row
    (the rows share the regressor, so they share the covariance)."""

    C: FloatArray  # (2, 2) rad / (N m s)
    P: FloatArray  # (2, 2) covariance of each row of C
    n: int  # bounces used


def moment_impulse(r: FloatArray, impulse: FloatArray) -> FloatArray:
    """Moment impulse (x, y) on the platform about its surface centre, ``r × (-J)``, for
    the ball's impulse ``J`` (3,) at the contact point ``r`` (3,) relative to the surface
    centre (station axes)."""
    return np.asarray(np.cross(np.asarray(r, float), -np.asarray(impulse, float))[:2])


class TiltCompliance:
    """Online estimate of the tilt deflection during a contact (module docstring)."""

    def __init__(self, prior: float = 0.2, q: float = 0.005, noise: float = 1e-4) -> None:
        if not (prior > 0 and q >= 0 and noise > 0):
            raise ValueError(f"tilt compliance: prior {prior}, q {q}, noise {noise}")
        self.prior = prior
        self.q = q
        self.noise = noise

    def initial(self) -> ComplianceState:
        return ComplianceState(np.zeros((2, 2)), self.prior**2 * np.eye(2), 0)

    def update(
        self, state: ComplianceState, H: FloatArray, deflection: FloatArray
    ) -> ComplianceState:
        """One contact: moment impulse ``H`` (2,) and measured deflection ``θ̄ - θ_0``
        (2,). Non-finite inputs change nothing."""
        h = np.asarray(H, float)
        y = np.asarray(deflection, float)
        if not (np.all(np.isfinite(h)) and np.all(np.isfinite(y))):
            return state
        P = state.P + self.q**2 * np.eye(2)
        s = float(h @ P @ h) + self.noise**2
        K = P @ h / s
        C = state.C + np.outer(y - state.C @ h, K)
        P = P - np.outer(K, h @ P)
        return ComplianceState(C, 0.5 * (P + P.T), state.n + 1)

    @staticmethod
    def deflection(state: ComplianceState, H: FloatArray) -> FloatArray:
        """Predicted ``θ̄ - θ_0`` (rx, ry) for the moment impulse ``H``."""
        return np.asarray(state.C @ np.asarray(H, float))

    @staticmethod
    def command(
        state: ComplianceState, tilt: FloatArray, H: FloatArray, tilt_max: float
    ) -> tuple[FloatArray, bool]:
        """Tilt to command (rotation vector, (3,)) so that the impulse sees ``tilt``
        under the predicted push ``H``; its angle is kept within ``tilt_max`` (the flag
        says it was clipped)."""
        out = np.asarray(tilt, float).copy()
        out[:2] -= state.C @ np.asarray(H, float)
        ang = float(np.linalg.norm(out))
        if ang > tilt_max:
            return out * (tilt_max / ang), True
        return out, False


__all__ = ["ComplianceState", "TiltCompliance", "moment_impulse"]
