<!--
  The thesis's lumped 2D plant (section 4.8.1, table 4.1, figure 4.2), filled in by
  sim/lumped2d.py (string.Template placeholders, values from Lumped2DParams).

  World frame: z up, x sideways; the platform's top surface centre at the origin in its
  neutral pose. Tilt: a rotation about +y (right-handed: a positive tilt lowers the +x edge).
  - plate: the platform (m_p, a solid L_p x w_p x t_p plate), joints x (slide), z (slide),
    ry (hinge about y through the surface centre): its joint positions are its pose
    [x_p, z_p, theta_p] relative to neutral.
    The middle plate is not a body: its prescribed motion (x_m, z_m, theta_m and their
    rates) is the control vector, and the links between it and the plate are affine
    actuators on the plate's joints:
      z:     F = 2 k_s (z_m - z_p) + 2 d_s (zd_m - zd_p) + m_p g
      theta: M = 2 a^2 k_s (theta_m - theta_p) + 2 a^2 d_s (thetad_m - thetad_p)
    (a spring-damper k_s, d_s at each edge x = +-a = +-L_p/2, vertical, small angles;
    the preload m_p g holds the plate at z_p = z_m at rest)
      x:     F = k_x (x_m - x_p) + d_x (xd_m - xd_p)
    (the thesis's plates do not move against each other in x: a stiff, critically damped
    link stands in for that rigid joint; implicitfast integrates its damping stably).
  - ball: slides x and z (frictionless contact: nothing can spin it, so no rotation
    joint); joint positions: the ball centre relative to its contact position at neutral.
  - holder: a force m_b g * ctrl on the ball's z (ctrl 1: parked at rest, 0: released).
  - contact: linear spring-damper f = k_c pen + d_c pen_dot along the plate normal,
    solref (-k_c/m_eff, -d_c/m_eff), m_eff = m_b m_p / (m_b + m_p) (exact at the plate
    centre; at x = 0.1 m the plate's rotation lowers it by 0.1 %), constant tiny
    impedance, condim 1, identical parameters on both geoms.
  - sensor: the contact's normal force, point and normal (the wrench is formed from them).
-->
<mujoco model="lumped-2d">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="${timestep}" integrator="implicitfast" gravity="0 0 -${g}">
    <flag warmstart="disable" diagexact="enable"/>
  </option>
  <default>
    <default class="contact">
      <geom condim="1" contype="1" conaffinity="1" solref="${solref_k} ${solref_d}"
            solimp="${solimp}" margin="0" gap="0"/>
    </default>
  </default>
  <worldbody>
    <body name="plate">
      <joint name="plate_x" type="slide" axis="1 0 0"/>
      <joint name="plate_z" type="slide" axis="0 0 1"/>
      <joint name="plate_ry" type="hinge" axis="0 1 0"/>
      <inertial pos="0 0 ${plate_com}" mass="${m_p}" diaginertia="${plate_ixx} ${plate_iyy} ${plate_izz}"/>
      <geom name="plate" class="contact" type="box" size="${half_length} ${half_width} ${collision_half}"
            pos="0 0 -${collision_half}" mass="0" rgba="0.6 0.6 0.65 1"/>
    </body>
    <body name="ball" pos="0 0 ${r_b}">
      <joint name="ball_x" type="slide" axis="1 0 0"/>
      <joint name="ball_z" type="slide" axis="0 0 1"/>
      <geom name="ball" class="contact" type="sphere" size="${r_b}" mass="${m_b}" rgba="0.8 0.9 0.2 1"/>
    </body>
  </worldbody>
  <actuator>
    <general name="link_x" joint="plate_x" gainprm="${k_x}" biastype="affine" biasprm="0 -${k_x} 0"/>
    <general name="link_xd" joint="plate_x" gainprm="${d_x}" biastype="affine" biasprm="0 0 -${d_x}"/>
    <general name="spring_z" joint="plate_z" gainprm="${k_z}" biastype="affine" biasprm="${preload} -${k_z} 0"/>
    <general name="damper_z" joint="plate_z" gainprm="${d_z}" biastype="affine" biasprm="0 0 -${d_z}"/>
    <general name="spring_ry" joint="plate_ry" gainprm="${k_ry}" biastype="affine" biasprm="0 -${k_ry} 0"/>
    <general name="damper_ry" joint="plate_ry" gainprm="${d_ry}" biastype="affine" biasprm="0 0 -${d_ry}"/>
    <general name="holder" joint="ball_z" gainprm="${holder_gain}"/>
  </actuator>
  <sensor>
    <contact name="contact" geom1="plate" geom2="ball" data="found force pos normal" num="1"/>
  </sensor>
</mujoco>
