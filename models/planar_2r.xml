<!--
  Planar 2R arm in the vertical x-z plane: gravity (-9.81 z) loads both joints.
  Both hinge axes are -y, so q_i > 0 lifts the link; q = 0 holds the arm
  horizontal along +x (the largest gravity torques). Each link is a tube of
  radius r with its centre of mass at mid length:
    link 1: L1 = 1.0 m, m1 = 4.0 kg, r = 0.05 m,
            Iaxial = m r^2 / 2 = 0.005, Iperp = m L^2 / 12 + m r^2 / 4 = 0.335833 kg m^2
    link 2: L2 = 0.8 m, m2 = 2.5 kg, r = 0.04 m,
            Iaxial = 0.002, Iperp = 0.134333 kg m^2
  Closed form (lc_i = L_i / 2, I_i = Iperp_i, c2 = cos q2):
    H11 = I1 + I2 + m1 lc1^2 + m2 (L1^2 + lc2^2 + 2 L1 lc2 c2)
    H12 = I2 + m2 (lc2^2 + L1 lc2 c2),  H22 = I2 + m2 lc2^2
    g1  = g ((m1 lc1 + m2 L1) cos q1 + m2 lc2 cos(q1 + q2)),  g2 = g m2 lc2 cos(q1 + q2)
  Static torque at q = 0: 53.96 N m and 9.81 N m, inside the motor bounds
  |tau| <= 80 N m and 25 N m. Viscous friction F = diag(0.2, 0.1) N m s/rad is
  the joints' damping; the velocity bounds 2.0 and 2.5 rad/s are the custom
  numeric "atls_velocity_limit". RK4 at 1e-4 s, contacts disabled.
-->
<mujoco model="planar_2r">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
  <option timestep="1e-4" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <custom>
    <numeric name="atls_velocity_limit" data="2.0 2.5"/>
  </custom>
  <default>
    <geom type="capsule" contype="0" conaffinity="0" group="1"/>
  </default>
  <worldbody>
    <light pos="0.5 -3 2" dir="0 1 -0.5"/>
    <geom name="base" type="cylinder" size="0.08 0.06" pos="0 0.06 0" zaxis="0 1 0" rgba="0.5 0.5 0.5 1"/>
    <body name="link1">
      <joint name="q1" type="hinge" axis="0 -1 0" range="-3.14159 3.14159" damping="0.2"/>
      <inertial pos="0.5 0 0" mass="4.0" diaginertia="0.005 0.335833 0.335833"/>
      <geom name="link1" fromto="0 0 0 1.0 0 0" size="0.05" rgba="0.2 0.4 0.8 1"/>
      <body name="link2" pos="1.0 0 0">
        <joint name="q2" type="hinge" axis="0 -1 0" range="-2.8 2.8" damping="0.1"/>
        <inertial pos="0.4 0 0" mass="2.5" diaginertia="0.002 0.134333 0.134333"/>
        <geom name="link2" fromto="0 0 0 0.8 0 0" size="0.04" rgba="0.9 0.4 0.1 1"/>
        <site name="tool" pos="0.8 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau1" joint="q1" ctrlrange="-80 80" forcerange="-80 80"/>
    <motor name="tau2" joint="q2" ctrlrange="-25 25" forcerange="-25 25"/>
  </actuator>
</mujoco>
