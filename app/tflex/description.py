"""One description of the T-Flex: everything else (MuJoCo model, pinocchio model, scene) is
generated from it; no dimension is typed twice.

The T-Flex is a 6-RUS flexure hexapod: six stationary direct-drive rotary actuators at the
base (R), crank arms, rods with a flexure universal joint at the crank tip (U) and a flexure
spherical joint at the end-effector (S). The lab's exact dimensions are not public: this is a
STAND-IN geometry, chosen well conditioned over the thesis's workspace (+-50 mm in x, y, z
together, +-100 mm along one axis, +-10 deg; ``tests/test_tflex_kinematics.py`` bounds the
Jacobian's condition number over it). What is taken from the thesis (section 5.1): the
end-effector mass 0.91 kg, the neutral pose 0.29 m above the base centre, the actuators'
torque resolution (6 Nmm), noise (18.5 Nmm) and encoder resolution (13 nrad).

What the sensors mean at the end-effector for this stand-in (J = d theta / d x at
neutral, |dtheta/dz| = 4.6 rad/m per actuator): 6 Nmm on one actuator is 0.028 N of Fz;
18.5 Nmm RMS of independent noise on all six is 0.21 N RMS of Fz per sample (0.005 N over
2 s of averaging). The thesis quotes 0.00314 N and 0.00968 N for its robot, which would
need ~2 m of lever per actuator; the sensed forces here are noisier per sample than the
thesis's figures suggest, and the weights scenario averages accordingly.

Frames: world z up, origin at the base centre (the thesis's frame F). The platform frame
(the thesis's F') sits at the centre of the end-effector's top surface; at neutral it is at
``(0, 0, neutral_height)`` with no rotation. Leg i: hinge at ``b_i`` with axis ``u_i``;
crank tip ``c_i = b_i + a (cos th e1_i + sin th e2_i)``; the rod (length ``l``) ends at the
platform anchor ``s_i`` (platform frame). All joint angles are zero at neutral.

Modelling choices (the thesis is silent):
- the crank's body includes the actuator's rotor (inertia about the hinge axis);
- the U flexure is two orthogonal hinges at the crank tip, both perpendicular to the rod at
  neutral, each with rotational stiffness ``k_flex_u``; the S flexure's rotational stiffness
  is small against the U's on the T-Flex and is lumped into ``k_flex_u`` (the rod's closure
  at the platform is an ideal ball joint), which keeps the chain at exactly 6 DOF;
- the platform is a disc; the ball-contact plate is its top surface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from app.constants import G
from app.plant import FloatArray, PlatformLimits


@dataclass(frozen=True)
class RigidBody:
    """Mass (kg), centre of mass (m, body frame) and principal inertia (kg m^2) about the
    COM along the body axes (all bodies are world-aligned at neutral)."""

    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float]


@dataclass(frozen=True)
class TFlexDescription:
    """The hexapod's geometry, masses, flexures, sensors and servo (SI units, radians)."""

    # --- geometry (stand-in) ---
    base_radius: float = 0.125
    """Radius of the hinge points on the base plane (z = 0)."""
    base_pair_half_angle: float = math.radians(9.0)
    """Hinges sit in pairs at 120 deg k +- this angle."""
    platform_radius: float = 0.12
    """Radius of the rods' anchors on the end-effector."""
    platform_pair_half_angle: float = math.radians(52.0)
    """Anchors sit in pairs at 120 deg k +- this angle."""
    anchor_depth: float = 0.012
    """Anchors below the top surface (the end-effector's thickness)."""
    crank_length: float = 0.165
    crank_elevation: float = math.radians(29.0)
    """Crank's angle above the horizontal (pointing radially outward) at neutral."""
    neutral_height: float = 0.29
    """Top surface centre above the base centre at neutral (thesis 5.1)."""

    # --- masses ---
    end_effector_mass: float = 0.91
    """Thesis 5.1: 0.91 kg."""
    platform_disc_radius: float = 0.13
    crank_mass: float = 0.25
    rotor_inertia: float = 2.0e-3
    """Actuator rotor inertia about its axis, kg m^2 (a 133 mm frameless torque motor)."""
    rod_mass: float = 0.04
    rod_radius: float = 0.004

    # --- flexures ---
    k_flex_u: float = 3.0
    """Rotational stiffness of each U-flexure axis, Nm/rad (leaf-spring cross flexure)."""

    # --- sensors (thesis 5.1) ---
    encoder_resolution: float = 13e-9
    torque_resolution: float = 6e-3
    torque_noise_rms: float = 18.5e-3

    # --- servo emulation (drives plus the T-Flex's controller) ---
    servo_bandwidth_hz: float = 60.0
    """PD bandwidth per joint on the joint's own inertia; model feedforward on top."""
    servo_damping_ratio: float = 0.7

    # --- workspace (issue 3 / thesis 5.1) ---
    stroke: float = 0.05
    stroke_single: float = 0.1
    tilt: float = math.radians(10.0)
    max_velocity: float = 1.0
    """m/s: the bouncing needs <= 0.6 m/s (0.5 m -> 1 m); 1 m/s keeps margin."""
    max_acceleration: float = 18.0 * G
    """The T-Flex's potential acceleration (issue 3: 18 g)."""

    # ------------------------------------------------------------------ derived geometry
    @cached_property
    def hinge_angles(self) -> FloatArray:
        k = np.repeat(np.arange(3), 2) * (2 * np.pi / 3)
        sgn = np.tile([-1.0, 1.0], 3)
        return np.asarray(k + sgn * self.base_pair_half_angle, dtype=np.float64)

    @cached_property
    def anchor_angles(self) -> FloatArray:
        # anchors pair up across neighbouring base pairs (the classic hexapod crossing)
        k = np.repeat(np.arange(3), 2) * (2 * np.pi / 3)
        sgn = np.tile([-1.0, 1.0], 3)
        return np.asarray(k + sgn * self.platform_pair_half_angle, dtype=np.float64)

    @cached_property
    def base_points(self) -> FloatArray:
        """b_i, (6, 3), world."""
        p = self.hinge_angles
        return np.stack([np.cos(p), np.sin(p), np.zeros(6)], axis=1) * self.base_radius

    @cached_property
    def hinge_axes(self) -> FloatArray:
        """u_i = radial x z (positive crank angle lifts the tip), (6, 3)."""
        p = self.hinge_angles
        return np.stack([np.sin(p), -np.cos(p), np.zeros(6)], axis=1)

    @cached_property
    def crank_e1(self) -> FloatArray:
        """Crank direction at neutral (theta = 0), (6, 3)."""
        p, g = self.hinge_angles, self.crank_elevation
        return np.stack(
            [np.cos(g) * np.cos(p), np.cos(g) * np.sin(p), np.full(6, np.sin(g))], axis=1
        )

    @cached_property
    def crank_e2(self) -> FloatArray:
        """u x e1: the crank direction at theta = +90 deg, (6, 3)."""
        return np.cross(self.hinge_axes, self.crank_e1)

    @cached_property
    def platform_anchors(self) -> FloatArray:
        """s_i in the platform frame (origin at the top surface centre), (6, 3)."""
        q = self.anchor_angles
        r = self.platform_radius
        return np.stack([r * np.cos(q), r * np.sin(q), np.full(6, -self.anchor_depth)], axis=1)

    @cached_property
    def neutral_position(self) -> FloatArray:
        return np.array([0.0, 0.0, self.neutral_height])

    @cached_property
    def crank_tips0(self) -> FloatArray:
        return self.base_points + self.crank_length * self.crank_e1

    @cached_property
    def rod_length(self) -> float:
        """Chosen so that all joint angles are zero at the neutral pose."""
        d = self.neutral_position + self.platform_anchors - self.crank_tips0
        lengths = np.linalg.norm(d, axis=1)
        if np.ptp(lengths) > 1e-12:
            raise ValueError("legs are not symmetric: rod lengths differ")
        return float(lengths[0])

    @cached_property
    def ik_branch(self) -> FloatArray:
        """Per leg +1 or -1: the IK solution ``atan2(B, A) +- acos(C / rho)`` that passes
        through neutral (theta = 0), i.e. the sign of ``-atan2(B, A)`` there."""
        w = self.neutral_position + self.platform_anchors - self.base_points
        a = self.crank_length
        A = 2 * a * np.sum(w * self.crank_e1, 1)
        B = 2 * a * np.sum(w * self.crank_e2, 1)
        return np.where(np.arctan2(B, A) <= 0, 1.0, -1.0)

    @cached_property
    def rod_dirs0(self) -> FloatArray:
        d = self.neutral_position + self.platform_anchors - self.crank_tips0
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    @cached_property
    def flex_axes(self) -> tuple[FloatArray, FloatArray]:
        """The U flexure's two axes at neutral, both perpendicular to the rod: a1 is the
        hinge axis made perpendicular to the rod, a2 = n0 x a1."""
        n0, u = self.rod_dirs0, self.hinge_axes
        a1 = u - n0 * np.sum(u * n0, axis=1, keepdims=True)
        a1 = a1 / np.linalg.norm(a1, axis=1, keepdims=True)
        a2 = np.cross(n0, a1)
        return a1, a2

    @cached_property
    def crank_frames(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Per leg the vectors a1, a2, n0 stacked (6, 3, 3), and K v, K^2 v with
        K = [u]x: a vector fixed to crank i turns to ``v + sin th K v + (1 - cos th) K^2 v``."""
        a1, a2 = self.flex_axes
        V = np.stack([a1, a2, self.rod_dirs0], 1)
        u = self.hinge_axes[:, None, :]
        KV = np.cross(u, V)
        return V, KV, np.cross(u, KV)

    # ------------------------------------------------------------------ bodies
    def crank_com(self) -> FloatArray:
        """Crank COM relative to its hinge (world, neutral), (6, 3): a uniform bar."""
        return 0.5 * self.crank_length * self.crank_e1

    def crank_inertia_world(self) -> FloatArray:
        """Crank + rotor inertia about the crank's COM, world axes at neutral, (6, 3, 3)."""
        m, a = self.crank_mass, self.crank_length
        e1, u = self.crank_e1, self.hinge_axes
        # slender bar about axes perpendicular to it, plus the rotor about the hinge axis
        eye = np.eye(3)[None]
        bar = m * a**2 / 12.0 * (eye - e1[:, :, None] * e1[:, None, :])
        # the rotor as a disc about the hinge axis (its other axes never turn)
        uu = u[:, :, None] * u[:, None, :]
        rotor = self.rotor_inertia * (uu + 0.5 * (eye - uu))
        return np.asarray(bar + rotor + 1e-7 * eye)

    def rod_com(self) -> FloatArray:
        """Rod COM relative to the crank tip (world, neutral), (6, 3)."""
        return 0.5 * self.rod_length * self.rod_dirs0

    def rod_inertia_world(self) -> FloatArray:
        """Rod inertia about its COM, world axes at neutral, (6, 3, 3): a slender rod."""
        m, L, r = self.rod_mass, self.rod_length, self.rod_radius
        n = self.rod_dirs0
        eye = np.eye(3)[None]
        perp = m * (3 * r**2 + L**2) / 12.0
        axial = 0.5 * m * r**2
        nn = n[:, :, None] * n[:, None, :]
        return np.asarray(perp * (eye - nn) + axial * nn)

    @cached_property
    def platform_body(self) -> RigidBody:
        """The end-effector: a disc, frame at its top surface centre."""
        m, r, h = self.end_effector_mass, self.platform_disc_radius, self.anchor_depth
        ixx = m * (3 * r**2 + h**2) / 12.0
        return RigidBody(m, (0.0, 0.0, -0.5 * h), (ixx, ixx, 0.5 * m * r**2))

    # ------------------------------------------------------------------ servo
    def joint_inertia_neutral(self) -> float:
        """Inertia one actuator sees at neutral: rotor + crank + its share of platform and
        rods, reflected through the Jacobian (used only to set the servo gains)."""
        from app.tflex.kinematics import jacobian

        J = jacobian(self, np.zeros(6))
        Jinv = np.linalg.inv(J)
        m = self.end_effector_mass + 3 * self.rod_mass
        M_x = np.diag([m, m, m, 0.0, 0.0, 0.0])
        M_th = Jinv.T @ M_x @ Jinv
        own = self.rotor_inertia + self.crank_mass * self.crank_length**2 / 3.0
        return float(own + np.mean(np.diag(M_th)))

    def servo_gains(self) -> tuple[float, float]:
        """(kp Nm/rad, kd Nms/rad) from the bandwidth and damping ratio."""
        return self.servo_gains_at(self.servo_bandwidth_hz)

    def servo_gains_at(self, bandwidth_hz: float) -> tuple[float, float]:
        """kp = I w^2, kd = 2 zeta I w on the joint's inertia at neutral."""
        inertia = self.joint_inertia_neutral()
        w = 2 * np.pi * bandwidth_hz
        return inertia * w**2, 2 * self.servo_damping_ratio * inertia * w

    def limits(self) -> PlatformLimits:
        return PlatformLimits(
            stroke=(self.stroke, self.stroke, self.stroke),
            tilt=self.tilt,
            velocity=self.max_velocity,
            acceleration=self.max_acceleration,
            stroke_single=self.stroke_single,
            angular_velocity=self.max_angular_velocity,
            angular_acceleration=self.max_angular_acceleration,
        )

    @property
    def max_angular_velocity(self) -> float:
        """Rotation-rate limit (rad/s): ``v_max / r_p``. A platform turning at w moves its
        rod anchors (at ``platform_radius``) at up to w r_p, so at this rate the anchors
        and the actuators move no faster than in a translation at the velocity limit."""
        return self.max_velocity / self.platform_radius

    @property
    def max_angular_acceleration(self) -> float:
        """Rotational acceleration limit (rad/s^2): ``a_max / r_p``, the anchors'
        acceleration at the translational limit (the same reasoning as the rate)."""
        return self.max_acceleration / self.platform_radius


TFLEX = TFlexDescription()
"""The default robot: the stand-in geometry above."""


def limits(desc: TFlexDescription = TFLEX) -> PlatformLimits:
    """The T-Flex's limits: stroke +-50 mm in x, y, z together (+-100 mm along one axis),
    tilt 10 deg, 1 m/s, 18 g; rotation 8.3 rad/s and 1470 rad/s^2 (v_max and a_max at the
    platform's anchor radius, 0.12 m)."""
    return desc.limits()
