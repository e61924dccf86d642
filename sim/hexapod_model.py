"""The MuJoCo model of the T-Flex, generated from ``app.tflex.description`` (one robot
description; no dimension typed here).

Structure (MJCF, world-aligned body frames, all joint angles zero at neutral):
- ``crank{i}``: hinge ``act{i}`` (the actuator) at the base point, crank + rotor inertia;
- ``rod{i}``: two hinges ``flex{i}a``, ``flex{i}b`` at the crank tip (the U flexure, with
  rotational stiffness), a slender rod;
- ``platform``: free body at the top surface centre (the end-effector, 0.91 kg), the
  contact plate its top surface; six ``<connect>`` equalities close the legs at the anchors
  (the S flexures);
- optional ``tube``: a mass on the platform, on a stiff ball joint (it sways), unknown to the
  station's dynamics model (a plant fault);
- ``ball``: a tennis ball, either on a world-fixed vertical slide (the 1D tube; the platform
  moves only vertically in 1D) or free (the open plate); parked by an equality while absent.

Solver warm-start is off: a rewound lookahead rollout then reproduces a paced run bit for
bit (the warm-start is not part of MuJoCo's physics state); it costs nothing measurable.

Servo: per actuator a PD (``servo{i}``, ``<general>`` affine bias: kp (ref - q) - kd qd) and
a feedforward motor (``ff{i}``: model torque + kd * ref rate), so the drive's torque is
``kp (ref - q) + kd (ref_rate - qd) + tau_ff``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from app.constants import G
from app.tflex.description import TFlexDescription
from sim.hexapod_world import NOMINAL_ROBOT, Robot

BallMode = Literal["tube", "plate"]

BALL_MASS = 0.057
"""ITF type 2 pressureless tennis ball (physics.md)."""
BALL_RADIUS = 0.0335
AIR_DENSITY = 1.204
"""kg/m^3, 20 deg C at sea level."""
PARK_HEIGHT = 3.0
"""Where an absent ball waits, above the platform at neutral (m)."""


@dataclass(frozen=True)
class ModelOptions:
    """What the generated model needs beyond the robot description."""

    timestep: float = 0.0005
    ball: BallMode = "tube"
    contact_stiffness: float = 5000.0
    contact_damping: float = 3.15
    ball_cd: float = 0.55
    tube_mass: float = 0.0
    tube_sway_hz: float = 6.0
    tube_sway_damping: float = 0.05
    kp: float = 1000.0
    kd: float = 5.0
    ball_mass: float = BALL_MASS
    robot: Robot = NOMINAL_ROBOT
    """The real robot against the description (masses, flexures, joint offsets)."""


def _v(x: np.ndarray | list[float] | tuple[float, ...]) -> str:
    return " ".join(f"{float(c):.12g}" for c in np.ravel(x))


def _full(inertia: np.ndarray) -> str:
    i = inertia
    return _v([i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])


def blunt_drag_coefficient(cd: float) -> float:
    """MuJoCo's ellipsoid model's blunt drag is ``F = -c rho A |v| v`` (A the projected
    area; mujoco computation/fluid), the textbook drag ``F = -1/2 rho C_d A |v| v``:
    so ``c = C_d / 2``. Checked in tests/test_hexapod_plant.py against a free fall."""
    return 0.5 * cd


NOFLUID = 'fluidshape="ellipsoid" fluidcoef="0 0 0 0 0"'
"""No fluid force on a geom (the robot's bodies)."""
VISUAL = 'contype="0" conaffinity="0" density="0"'
"""A geom that only shows: no collision, no mass."""


def _legs(desc: TFlexDescription, robot: Robot = NOMINAL_ROBOT) -> str:
    """The six legs: crank ``crank{i}`` on its actuated hinge, rod ``rod{i}`` on the two
    U-flexure hinges at the crank tip; ``robot`` scales each link's mass (and its inertia
    with it) and each flexure's stiffness (its joint offsets act in the servo and the
    encoders, ``sim.hexapod``)."""
    a1, a2 = desc.flex_axes
    L = desc.rod_length
    vis, nofluid = VISUAL, NOFLUID
    legs = []
    for i in range(6):
        sc, sr = robot.crank_mass[i], robot.rod_mass[i]
        dc = desc if sc == 1.0 else replace(desc, crank_mass=desc.crank_mass * sc)
        dr = desc if sr == 1.0 else replace(desc, rod_mass=desc.rod_mass * sr)
        ci = dc.crank_inertia_world()
        ri = dr.rod_inertia_world()
        ka = desc.k_flex_u * robot.flex_stiffness[2 * i]
        kb = desc.k_flex_u * robot.flex_stiffness[2 * i + 1]
        b = desc.base_points[i]
        tip = desc.crank_length * desc.crank_e1[i]
        legs.append(
            f"""
    <body name="crank{i}" pos="{_v(b)}">
      <joint name="act{i}" type="hinge" axis="{_v(desc.hinge_axes[i])}"/>
      <inertial pos="{_v(desc.crank_com()[i])}" mass="{dc.crank_mass:.9g}"
                fullinertia="{_full(ci[i])}"/>
      <geom type="capsule" fromto="0 0 0 {_v(tip)}" size="0.012" rgba="0.3 0.3 0.35 1"
            {vis} {nofluid}/>
      <body name="rod{i}" pos="{_v(tip)}">
        <joint name="flex{i}a" type="hinge" axis="{_v(a1[i])}" stiffness="{ka}"/>
        <joint name="flex{i}b" type="hinge" axis="{_v(a2[i])}" stiffness="{kb}"/>
        <inertial pos="{_v(desc.rod_com()[i])}" mass="{dr.rod_mass:.9g}"
                  fullinertia="{_full(ri[i])}"/>
        <geom type="capsule" fromto="0 0 0 {_v(L * desc.rod_dirs0[i])}"
              size="{desc.rod_radius}" rgba="0.8 0.8 0.85 1" {vis} {nofluid}/>
      </body>
    </body>"""
        )
    return "".join(legs)


def _tube(opt: ModelOptions) -> str:
    """The tube on the platform (a plant fault), swaying on a stiff ball joint; empty
    without ``tube_mass``."""
    if opt.tube_mass <= 0:
        return ""
    # a 1 m tube (80 mm inner diameter) on a flange: a thin shell, COM at mid height
    m, r, H = opt.tube_mass, 0.042, 1.0
    ixx = m * (r**2 / 2 + H**2 / 12)
    i_pivot = ixx + m * (H / 2) ** 2
    w = 2 * np.pi * opt.tube_sway_hz
    k = i_pivot * w**2
    c = 2 * opt.tube_sway_damping * i_pivot * w
    return f"""
      <body name="tube" pos="0 0 0">
        <joint name="tube_sway" type="ball" stiffness="{k:.9g}" damping="{c:.9g}"/>
        <inertial pos="0 0 {H / 2}" mass="{m:.9g}"
                  diaginertia="{ixx:.9g} {ixx:.9g} {m * r**2:.9g}"/>
        <geom type="cylinder" size="{r} {H / 2}" pos="0 0 {H / 2}" rgba="0.7 0.85 1 0.25"
              {VISUAL} {NOFLUID}/>
      </body>"""


def _ball(desc: TFlexDescription, opt: ModelOptions) -> tuple[str, str]:
    """The ball's body (on the tube's slide, or free on the plate) and the equality that
    holds it parked while absent."""
    z_contact = desc.neutral_height + BALL_RADIUS
    cd_coef = blunt_drag_coefficient(opt.ball_cd)
    mb = opt.ball_mass
    if opt.ball == "tube":
        ball_body = f"""
    <body name="ball" pos="0 0 {z_contact:.12g}">
      <joint name="ball_z" type="slide" axis="0 0 1"/>
      <geom name="ball" type="sphere" size="{BALL_RADIUS}" mass="{mb}" rgba="0.8 0.9 0.1 1"
            contype="0" conaffinity="0" fluidshape="ellipsoid" fluidcoef="{cd_coef:.9g} 0 0 0 0"/>
      <site name="ball_touch" type="sphere" size="{1.2 * BALL_RADIUS}"/>
    </body>"""
        hold = f'<joint name="ball_hold" joint1="ball_z" polycoef="{PARK_HEIGHT} 0 0 0 0"/>'
    else:
        ball_body = f"""
    <body name="ball" pos="0 0 {z_contact + PARK_HEIGHT:.12g}">
      <freejoint name="ball_free"/>
      <geom name="ball" type="sphere" size="{BALL_RADIUS}" mass="{mb}" rgba="0.8 0.9 0.1 1"
            contype="0" conaffinity="0" fluidshape="ellipsoid" fluidcoef="{cd_coef:.9g} 0 0 0 0"/>
      <site name="ball_touch" type="sphere" size="{1.2 * BALL_RADIUS}"/>
    </body>"""
        hold = '<weld name="ball_hold" body1="ball"/>'
    return ball_body, hold


def _connects(desc: TFlexDescription, opt: ModelOptions) -> str:
    """The six ``<connect>`` equalities that close the legs at the platform's anchors."""
    eq_solref = f"{2 * opt.timestep:.6g} 1"
    eq_solimp = "0.9999 0.9999 0.001 0.5 2"
    L = desc.rod_length
    return "\n    ".join(
        f'<connect body1="rod{i}" body2="platform" anchor="{_v(L * desc.rod_dirs0[i])}" '
        f'solref="{eq_solref}" solimp="{eq_solimp}"/>'
        for i in range(6)
    )


def _actuators(opt: ModelOptions) -> str:
    """Per actuated hinge the servo's PD and its feedforward motor."""
    return (
        "\n    ".join(
            f'<general name="servo{i}" joint="act{i}" gainprm="{opt.kp:.9g}" '
            f'biasprm="0 {-opt.kp:.9g} {-opt.kd:.9g}" biastype="affine"/>'
            for i in range(6)
        )
        + "\n    "
        + "\n    ".join(f'<motor name="ff{i}" joint="act{i}" gear="1"/>' for i in range(6))
    )


def contact_solref(stiffness: float, damping: float, ball_mass: float) -> str:
    """The ball-plate pair's solref: stiffness and damping per unit effective mass (the
    platform is ~25x heavier than the ball: the ball's mass; stack-notes)."""
    return f"{-stiffness / ball_mass:.9g} {-damping / ball_mass:.9g}"


def build_mjcf(desc: TFlexDescription, opt: ModelOptions) -> str:
    """The hexapod's MJCF, text."""
    sp = opt.robot.platform_mass
    pb = (
        desc if sp == 1.0 else replace(desc, end_effector_mass=desc.end_effector_mass * sp)
    ).platform_body
    h = desc.anchor_depth
    solref_c = contact_solref(opt.contact_stiffness, opt.contact_damping, opt.ball_mass)
    solimp_c = "0.0001 0.0001 0.001 0.5 2"
    ball_body, hold = _ball(desc, opt)
    legs = _legs(desc, opt.robot)
    sensors = "\n    ".join(f'<jointactuatorfrc name="tau{i}" joint="act{i}"/>' for i in range(6))
    return f"""<mujoco model="tflex">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{opt.timestep}" integrator="Euler" gravity="0 0 -{G}"
          density="{AIR_DENSITY}" viscosity="0" cone="pyramidal">
    <flag warmstart="disable"/>
  </option>
  <size memory="4M"/>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="1 1 0.1" rgba="0.9 0.9 0.9 1" {VISUAL}/>{legs}
    <body name="platform" pos="{_v(desc.neutral_position)}">
      <freejoint name="platform"/>
      <inertial pos="{_v(pb.com)}" mass="{pb.mass:.9g}" diaginertia="{_v(pb.inertia)}"/>
      <geom name="plate" type="cylinder" size="{desc.platform_disc_radius} {h / 2}"
            pos="0 0 {-h / 2}" rgba="0.2 0.4 0.8 1" contype="0" conaffinity="0" density="0"
            {NOFLUID}/>{_tube(opt)}
    </body>{ball_body}
  </worldbody>
  <contact>
    <pair geom1="ball" geom2="plate" condim="1" solref="{solref_c}" solimp="{solimp_c}"/>
  </contact>
  <equality>
    {_connects(desc, opt)}
    {hold}
  </equality>
  <actuator>
    {_actuators(opt)}
  </actuator>
  <sensor>
    {sensors}
    <touch name="contact" site="ball_touch"/>
  </sensor>
</mujoco>
"""
