"""The platform's tilt bias: the fixed tilt the encoders cannot see (sideways bouncing).

A crank whose encoder zero is off by a few mrad (the T-Flex's joint offsets) leaves the
platform tilted by a fixed ``b`` (rx, ry) against the pose the kinematics give: the
ball leaves along the true normal ``n = R(θ + b) z``, not the sensed one. A frictionless
impact of vertical velocity change ``Δv_n = J_z / m`` then gives the ball a sideways
velocity error ``δv_h = Δv_n δn_h`` with ``δn_h = (b_y, -b_x)`` (first order in ``b``),
and the ball lands ``δv_h T`` from where it was predicted (``T`` the flight time).

Estimate, once a bounce: the predicted landing ``x̂`` (at the previous contact, with the
estimate ``b̂`` already in the normal) against the landing measured from the moments
``x``:

.. math:: δb = \\frac{1}{Δv_n T} (-(x - x̂)_y, (x - x̂)_x), \\qquad
          b̂ ← \\mathrm{clip}(b̂ + κ δb, |b̂| ≤ b_{max})

(an integrator: the landing error goes to zero on average, whatever else scatters it).

2D plans no y: the ball is predicted to land at its last y, so ``δb_x`` is the tilt that
the ball's whole y velocity stands for, and the integrator alone (the y velocity the
integral of ``b - b̂``) would oscillate. The command then also takes out the y velocity
of the last flight, ``rx -= d δb_x`` (``damping`` d; a PI loop on the y velocity, stable
with the one-bounce delay for κ = 0.2, d = 0.5: the y velocity settles in ~15 bounces).
A ``δb`` over ``gate`` (a merged or false contact, a ball knocked away) is left out. The
plausibility limit ``b_max``: joint offsets of ±3 mrad tilt the T-Flex's platform by up
to ~6 mrad; an estimate pinned at the limit for ``reset_after`` bounces is taken as wrong
(something else moves the ball sideways) and starts again from zero.

The station applies ``b̂`` where the tilt enters: the normal the impulse saw
(:meth:`app.bounce.sideways.Sideways.locate`) is ``R(θ̄ + b̂) z``, the commanded tilt is
``θ* - b̂`` (:meth:`~app.bounce.sideways.Sideways.tilt`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from app.plant import FloatArray


@dataclass(frozen=True, slots=True)
class TiltBiasState:
    """The estimate ``b̂`` (rx, ry, rad), the previous contact's prediction (its end time,
    predicted landing (x, y) and ``Δv_n``, m/s) and how many updates in a row it has been
    pinned at the limit."""

    bias: tuple[float, float]
    prediction: tuple[float, float, float, float] | None
    pinned: int
    updates: int
    damping: float = 0.0
    """2D: the extra rx that cancels the ball's sideways (y) velocity, rad."""

    @staticmethod
    def initial() -> TiltBiasState:
        return TiltBiasState((0.0, 0.0), None, 0, 0, 0.0)

    @property
    def vector(self) -> FloatArray:
        """``b̂`` as a rotation vector (3,), rz 0: what the platform stands off the
        sensed pose."""
        return np.array([self.bias[0], self.bias[1], 0.0])

    @property
    def correction(self) -> FloatArray:
        """What the tilt command is less (3,): ``b̂``, and in 2D the damping."""
        return np.array([self.bias[0] + self.damping, self.bias[1], 0.0])


class TiltBias:
    """The integrator of the module docstring: ``gain`` κ, ``limit`` b_max (rad), ``gate``
    (rad, the largest single ``δb`` taken), ``reset_after`` (bounces pinned at the limit).
    Both tilts in 2D too: a bias about x drives the ball off the x axis there (it drifted
    by 0.1 m in 5 s on hexapod-2d-realistic, seed 0), and the level rx command takes it out."""

    def __init__(
        self,
        gain: float,
        limit: float,
        gate: float,
        reset_after: int,
        planar: bool = False,
        damping: float = 0.5,
    ) -> None:
        if not (0.0 <= gain <= 1.0 and 0.0 <= damping <= 1.0):
            raise ValueError(f"tilt bias: gain {gain} or damping {damping} not in [0, 1]")
        if not (limit >= 0.0 and gate > 0.0 and reset_after >= 1):
            raise ValueError(
                f"tilt bias: limit {limit} rad, gate {gate} rad or reset_after "
                f"{reset_after} not positive"
            )
        self.gain = gain
        self.planar = planar
        self.damping = damping
        self.limit = limit
        self.gate = gate
        self.reset_after = reset_after

    def predict(
        self, state: TiltBiasState, t_end: float, landing: FloatArray, dv_n: float
    ) -> TiltBiasState:
        """Keep this contact's predicted landing and its ``Δv_n`` for the next update."""
        pred = (t_end, float(landing[0]), float(landing[1]), float(dv_n))
        return dataclasses.replace(state, prediction=pred)

    def forget(self, state: TiltBiasState) -> TiltBiasState:
        """No prediction to compare the next landing with (a new drop, a lost ball)."""
        return dataclasses.replace(state, prediction=None, damping=0.0)

    def update(self, state: TiltBiasState, t_start: float, landed: FloatArray) -> TiltBiasState:
        """A landing at ``landed`` (x, y) at ``t_start``: the step of the module docstring."""
        pred = state.prediction
        if pred is None or self.gain == 0.0:
            return self.forget(state)
        t0, px, py, dv_n = pred
        T = t_start - t0
        if T <= 0.0 or dv_n <= 0.0:
            return self.forget(state)
        ex, ey = float(landed[0]) - px, float(landed[1]) - py
        db = np.array([-ey, ex]) / (dv_n * T)
        if float(np.linalg.norm(db)) > self.gate:
            return self.forget(state)
        b = np.asarray(state.bias, float) + self.gain * db
        norm = float(np.linalg.norm(b))
        pinned = 0
        if norm > self.limit:
            b *= self.limit / norm
            pinned = state.pinned + 1
            if pinned >= self.reset_after:  # implausible: start again
                b, pinned = np.zeros(2), 0
        damp = self.damping * float(db[0]) if self.planar else 0.0
        return TiltBiasState((float(b[0]), float(b[1])), None, pinned, state.updates + 1, damp)
