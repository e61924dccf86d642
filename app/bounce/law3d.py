"""Sideways bouncing (2D and 3D): reference outgoing velocity, the impact law and its
inverse, the thesis's 2D law for comparison, and the landing references (thesis chapter
4; physics.md, "Control (2D sideways, and 3D)").

Impact law (derived; frictionless, no spin, platform much heavier than the ball): with
``n`` the platform normal, the tangential velocity is kept and the normal one restituted
relative to the platform,

.. math:: v_o = v_i + (1 + e) (u - v_i \\cdot n) n, \\qquad u = v_p \\cdot n .

So ``v_o - v_i`` is parallel to ``n``. Inverse, for a wanted ``v_o*``:

.. math:: n = \\frac{v_o^* - \\hat v_i}{|v_o^* - \\hat v_i|}, \\qquad
          u = \\frac{v_o^* \\cdot n + e \\hat v_i \\cdot n}{1 + e}

(in 1D, ``n = z`` and ``u = (v_ref + e v_i)/(1 + e)``, the 1D law). Only the normal speed
matters; the platform moves vertically, ``v_p = (0, 0, u / n_z)``, and the tilt is the
rotation taking ``z`` to ``n`` (rotation vector ``z × n`` scaled to the angle).

Gravity during the contact (derived): over a contact of duration ``T`` the ball gains
``J n / m`` from the platform and loses ``g T`` to gravity, so ``v_o - v_i = s n - g T z``
and the normal is that of ``v_o* - v̂_i + g T z``, not of ``v_o* - v̂_i``: without the
term the tilt is too large by the fraction ``g T / (v_oz - v_iz)`` (1.8 % for an 11 ms
contact at a 0.5 m apex, 1.8 mm of a 100 mm step). The normal component keeps the
apparent COR's relation ``(v_o - v_i)·n = (1 + e)(u - v_i·n)`` (the COR filter measures
``e`` from the same velocities, gravity included).

Tilt limit: when the wanted ``n`` is tilted more than ``tilt_max``, the normal keeps its
azimuth and is tilted by ``tilt_max``, and ``u`` keeps the wanted vertical outgoing
speed (the apex). For that apex the reachable horizontal outgoing velocities form a disc
around ``v_i``'s, of radius ``(v_oz - v_iz) tan(tilt_max)``; the kept azimuth is the
point of the disc nearest the wanted one, so the ball lands as near the target as any
reachable command with the wanted apex can make it.

The thesis's 2D law (eqs. 4.16-4.18), selectable for comparison: ``|v_p| = |v_o|/e -
|v_i|``, ``θ = (γ + β - π)/2``, the platform moving at ``|v_p|`` along its normal
``(-sin θ, cos θ)`` in the x-z plane (the thesis's eq. 4.4 has a sign slip in one of its
two directions; this is the sign with which its equal-angle rule aims at the target). It
does not reduce to the 1D law (physics.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from app.bounce.ballistics import arrival, horizontal_flight, launch_speed_for_rise
from app.plant import FloatArray


@dataclass(frozen=True, slots=True)
class ImpactCommand:
    """What the platform must do at the impact."""

    normal: FloatArray  # (3,) unit platform normal
    tilt: FloatArray  # (3,) rotation vector of the platform (rx, ry, 0)
    v_p: FloatArray  # (3,) platform velocity
    u: float  # platform speed along the normal
    v_o: FloatArray  # (3,) the outgoing velocity this command gives (impact law)
    clipped: bool  # the wanted tilt exceeded the limit


def impact_outgoing(v_i: FloatArray, v_p: FloatArray, n: FloatArray, e: float) -> FloatArray:
    """The impact law: outgoing ball velocity for incoming ``v_i`` on a platform with
    normal ``n`` moving at ``v_p``."""
    n = n / np.linalg.norm(n)
    return v_i + (1.0 + e) * (float(v_p @ n) - float(v_i @ n)) * n


def rotation_to(n: FloatArray) -> FloatArray:
    """Rotation vector taking z to the unit vector ``n``."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, n)
    s = float(np.linalg.norm(axis))
    ang = math.atan2(s, float(n[2]))
    return np.zeros(3) if s < 1e-15 else axis / s * ang


def normal_of(tilt: FloatArray) -> FloatArray:
    """The platform normal for a rotation vector (Rodrigues applied to z)."""
    ang = float(np.linalg.norm(tilt))
    z = np.array([0.0, 0.0, 1.0])
    if ang < 1e-15:
        return z
    k = tilt / ang
    return (
        z * math.cos(ang) + np.cross(k, z) * math.sin(ang) + k * float(k @ z) * (1 - math.cos(ang))
    )


@dataclass(frozen=True, slots=True)
class Law3DInput:
    v_ref: FloatArray  # (3,) wanted outgoing velocity
    v_i_pred: FloatArray  # (3,) predicted incoming velocity
    e: float
    gravity_dv: float = 0.0  # gravity's velocity change over the contact, g T, m/s


class Law3D:
    """Inverse of the impact law with the tilt limit (see the module docstring)."""

    def __init__(self, tilt_max: float, law: Literal["derived", "thesis"] = "derived") -> None:
        if not 0.0 <= tilt_max < math.pi / 2:
            raise ValueError(f"tilt limit {tilt_max} rad outside [0, pi/2)")
        self.tilt_max = tilt_max
        self.law = law

    def step(self, inp: Law3DInput) -> ImpactCommand:
        if self.law == "thesis":
            return self._thesis(inp)
        v_o, v_i, e = np.asarray(inp.v_ref, float), np.asarray(inp.v_i_pred, float), inp.e
        gz = np.array([0.0, 0.0, inp.gravity_dv])
        d = v_o - v_i + gz
        n = d / np.linalg.norm(d)
        clipped = False
        if math.acos(min(1.0, float(n[2]))) > self.tilt_max + 1e-12:
            clipped = True
            h = n[:2] / np.linalg.norm(n[:2])
            n = np.array([h[0] * math.sin(self.tilt_max), h[1] * math.sin(self.tilt_max), 0.0])
            n[2] = math.cos(self.tilt_max)
            # keep the wanted vertical outgoing speed: v_oz = v_iz + s n_z - g T
            s = (v_o[2] - v_i[2] + inp.gravity_dv) / n[2]
            u = (s - inp.gravity_dv * n[2]) / (1.0 + e) + float(v_i @ n)
        else:
            u = (float(v_o @ n) + e * float(v_i @ n)) / (1.0 + e)
        v_p = np.array([0.0, 0.0, u / n[2]])
        # the impact law, and gravity's tangential part over the contact
        out = impact_outgoing(v_i, v_p, n, e) - (gz - float(gz @ n) * n)
        return ImpactCommand(n, rotation_to(n), v_p, u, out, clipped)

    def _thesis(self, inp: Law3DInput) -> ImpactCommand:
        """Thesis eqs. 4.9, 4.16-4.18, in the x-z plane (y ignored)."""
        v_o, v_i, e = np.asarray(inp.v_ref, float), np.asarray(inp.v_i_pred, float), inp.e
        gamma = math.atan2(v_o[2], v_o[0])  # angle of departure from the horizontal
        beta = math.pi / 2 - math.atan(v_i[0] / v_i[2])  # eq. 4.9
        speed = math.hypot(v_o[0], v_o[2]) / e - math.hypot(v_i[0], v_i[2])  # eq. 4.16
        theta = (gamma + beta - math.pi) / 2  # eq. 4.17
        clipped = abs(theta) > self.tilt_max
        theta = max(-self.tilt_max, min(self.tilt_max, theta))
        # eq. 4.4's two platform directions, (sin θ, cos θ) and (cos θ, sin θ), are not
        # perpendicular; the equal-angle rule reflects towards the target only with the
        # normal (-sin θ, cos θ) (θ > 0 tilts it towards -x). Eq. 4.18 moves the platform
        # along that normal.
        n = np.array([-math.sin(theta), 0.0, math.cos(theta)])
        v_p = speed * n  # eq. 4.18, |v_p| along the normal
        out = impact_outgoing(v_i, v_p, n, e)
        return ImpactCommand(n, rotation_to(n), v_p, float(v_p @ n), out, clipped)


@dataclass(frozen=True, slots=True)
class Reference3DInput:
    z_ref: float  # wanted apex, m
    target: FloatArray  # (2,) wanted landing point (x, y), m
    launch: FloatArray  # (3,) where the ball will leave (x, y on the platform, z)
    z_land: float = 0.0  # height of the landing (the platform at neutral)


class Reference3D:
    """Wanted outgoing velocity for the apex and the landing point (CRV of thesis figure
    4.3). Vertical: the launch speed that reaches ``z_ref``; horizontal: the distance to
    the target over the flight time to ``z_land``. With launch and landing at the same
    height this is appendix D's ``Δz/Δx = tan(γ)/4``, ``|v_o| = sqrt(2 g Δz)/sin γ``
    (eqs. 4.13-4.15); here the heights may differ. With drag the horizontal time is
    ``∫ exp(-k s) dt`` over the flight (``ballistics.horizontal_flight``)."""

    def __init__(self, g: float, v_t: float = math.inf) -> None:
        self.g = g
        self.v_t = v_t

    def step(self, inp: Reference3DInput) -> FloatArray:
        v_z = launch_speed_for_rise(inp.z_ref - float(inp.launch[2]), self.g, self.v_t)
        tau = arrival(float(inp.launch[2]), v_z, inp.z_land, self.g, self.v_t).tau
        # drag slows the horizontal motion too: the distance is v_h0 times this time
        d = np.asarray(inp.target, float) - np.asarray(inp.launch[:2], float)
        tau_h = tau
        for _ in range(2):  # the path depends on the horizontal speed weakly
            v_h = float(np.linalg.norm(d)) / tau_h
            tau_h = horizontal_flight(v_z, tau, self.g, self.v_t, v_h).time
        return np.array([d[0] / tau_h, d[1] / tau_h, v_z])


@dataclass(frozen=True, slots=True)
class LandingState:
    target: FloatArray  # (2,)
    index: int


class LandingReference:
    """Where the next landing should be.

    - ``"alternate"``: thesis eq. 4.19, ``x_ref = -A`` once the ball landed at
      ``x >= A``, ``+A`` once it landed at ``x < -A``, else unchanged;
    - ``"fixed"``: always ``(x, y)``;
    - ``"circle"``: ``points`` points on a circle of ``radius`` in turn, one per bounce.
    """

    def __init__(
        self,
        mode: Literal["alternate", "fixed", "circle"],
        amplitude: float = 0.05,
        fixed: tuple[float, float] = (0.0, 0.0),
        radius: float = 0.04,
        points: int = 5,
    ) -> None:
        self.mode = mode
        self.A = amplitude
        self.fixed = np.array(fixed, float)
        self.radius = radius
        self.points = points

    def initial(self) -> LandingState:
        if self.mode == "alternate":
            return LandingState(np.array([self.A, 0.0]), 0)
        if self.mode == "fixed":
            return LandingState(self.fixed.copy(), 0)
        return LandingState(self._circle(0), 0)

    def _circle(self, k: int) -> FloatArray:
        a = 2 * math.pi * (k % self.points) / self.points
        return np.array([self.radius * math.cos(a), self.radius * math.sin(a)])

    def step(self, state: LandingState, landed: FloatArray) -> LandingState:
        """The target after a landing at ``landed`` (x, y)."""
        if self.mode == "alternate":
            x = float(landed[0])
            if x >= self.A:
                return LandingState(np.array([-self.A, 0.0]), state.index + 1)
            if x < -self.A:
                return LandingState(np.array([self.A, 0.0]), state.index + 1)
            return state
        if self.mode == "fixed":
            return state
        k = state.index + 1
        return LandingState(self._circle(k), k)
