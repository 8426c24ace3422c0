<!--
  The Cartesian planar robot of Gerelli & Guarino Lo Bianco (IEEE TIE 2009), Sec. IV.
  Two orthogonal prismatic joints in a horizontal plane (gravity acts along -z, so
  no joint carries it). Joint q1 carries both links: H = diag(m1 + m2, m2).
  Viscous friction F = diag(B1, B2) is the joints' damping. The motors' force
  range is the torque bound |tau_i| <= 15 N; the joint velocity bound
  |qdot_i| <= 0.65 m/s is the custom numeric "atls_velocity_limit".
  The one source of the model for MuJoCo (plant) and Pinocchio (KBE).
-->
<mujoco model="cartesian_planar">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="1e-4" integrator="RK4">
    <flag contact="disable"/>
  </option>
  <custom>
    <numeric name="atls_velocity_limit" data="0.65 0.65"/>
  </custom>
  <worldbody>
    <light pos="0.4 0 2" dir="0 0 -1"/>
    <geom name="base" type="box" pos="0.4 0 -0.06" size="0.6 0.9 0.02" rgba="0.6 0.6 0.6 1"/>
    <body name="link1">
      <joint name="q1" type="slide" axis="1 0 0" damping="1.5e-3"/>
      <inertial pos="0 0 0" mass="23.90" diaginertia="1.2 0.2 1.2"/>
      <geom name="rail" type="box" size="0.04 0.95 0.02" rgba="0.2 0.4 0.8 1"/>
      <body name="link2" pos="0 0 0.04">
        <joint name="q2" type="slide" axis="0 1 0" damping="2.8e-3"/>
        <inertial pos="0 0 0" mass="3.88" diaginertia="0.01 0.01 0.01"/>
        <geom name="carriage" type="box" size="0.06 0.06 0.03" rgba="0.9 0.4 0.1 1"/>
        <site name="tool" pos="0 0 0.03"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau1" joint="q1" ctrlrange="-15 15" forcerange="-15 15"/>
    <motor name="tau2" joint="q2" ctrlrange="-15 15" forcerange="-15 15"/>
  </actuator>
</mujoco>
