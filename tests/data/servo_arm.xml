<!-- A two-link arm written the way published MuJoCo models are (menagerie style):
     position servos from a default class, a velocity servo, force ranges.
     atls must refuse it: its actuators are not plain torque motors. -->
<mujoco model="servo_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>
  <default>
    <default class="arm">
      <joint axis="0 1 0" damping="0.5" armature="0.01" range="-2.9 2.9"/>
      <position kp="400" kv="20" ctrlrange="-2.9 2.9" forcerange="-40 40"/>
    </default>
  </default>
  <worldbody>
    <body name="link1" pos="0 0 0.3">
      <joint name="joint1" class="arm"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="2"/>
      <body name="link2" pos="0.3 0 0">
        <joint name="joint2" class="arm"/>
        <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.025" mass="1"/>
        <site name="tip" pos="0.25 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="shoulder_servo" class="arm" joint="joint1"/>
    <velocity name="elbow_servo" joint="joint2" kv="5" ctrlrange="-3 3"/>
  </actuator>
</mujoco>
