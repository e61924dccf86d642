<!--
  The thesis's lumped 1D plant (section 3.8.1, table 3.1, figure 3.3), filled in by
  sim/lumped.py (string.Template placeholders, values from LumpedParams).

  World frame: z up, the platform's top surface at z = 0 in its neutral pose.
  - plate: the platform (m_p), on a z slide; its joint position is z_p relative to neutral.
    The middle plate is not a body: its prescribed motion (z_m, zd_m) is the control
    vector, and the spring-damper between it and the plate is two affine actuators on the
    plate's joint:
      F = k_s (z_m - z_p) + d_s (zd_m - zd_p) + m_p g
    (the constant m_p g is the preload that holds the plate at z_p = z_m at rest, so the
    neutral pose needs no sag correction).
  - ball: on a z slide; its joint position is the ball centre relative to its contact
    position at neutral (0: the ball touches the neutral plate).
  - holder: a force m_b g * ctrl on the ball (ctrl 1: parked at rest, 0: released).
  - contact: linear spring-damper, f = k_c pen + d_c pen_dot (f >= 0), from solref
    (-k_c/m_eff, -d_c/m_eff) with m_eff = m_b m_p / (m_b + m_p) (MuJoCo's negative solref
    is stiffness and damping per unit effective mass) and a constant, tiny impedance.
    Identical parameters on both geoms (the default class); condim 1: frictionless.
  - The collision box reaches ${collision_depth} m below the surface, so that no penetration
    of a soft contact can put the ball centre inside it; the plate's mass comes from the
    inertial, not from the box.
-->
<mujoco model="lumped-1d">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="${timestep}" integrator="Euler" gravity="0 0 -${g}">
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
      <joint name="plate_z" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 ${plate_com}" mass="${m_p}" diaginertia="${plate_ixx} ${plate_iyy} ${plate_izz}"/>
      <geom name="plate" class="contact" type="box" size="${half_length} ${half_width} ${collision_half}"
            pos="0 0 -${collision_half}" mass="0" rgba="0.6 0.6 0.65 1"/>
      <site name="surface" type="box" size="${half_length} ${half_width} ${collision_half}"
            pos="0 0 0" rgba="0 0 0 0"/>
    </body>
    <body name="ball" pos="0 0 ${r_b}">
      <joint name="ball_z" type="slide" axis="0 0 1"/>
      <geom name="ball" class="contact" type="sphere" size="${r_b}" mass="${m_b}" rgba="0.8 0.9 0.2 1"/>
    </body>
  </worldbody>
  <actuator>
    <general name="spring" joint="plate_z" gainprm="${k_s}" biastype="affine" biasprm="${preload} -${k_s} 0"/>
    <general name="damper" joint="plate_z" gainprm="${d_s}" biastype="affine" biasprm="0 0 -${d_s}"/>
    <general name="holder" joint="ball_z" gainprm="${holder_gain}"/>
  </actuator>
  <sensor>
    <touch name="contact_force" site="surface"/>
  </sensor>
</mujoco>
