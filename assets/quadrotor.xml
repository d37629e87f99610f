<!-- One quadrotor airframe, attached N times by swarm_mj/sim/arena.py with a name prefix.
     X configuration, body +x forward. Mass and inertia are explicit so the controller's model of the
     airframe (swarm_mj/sim/dynamics.py reads them from the compiled model) does not depend on the
     visual geoms. The only collider is one sphere of the paper-scale airframe radius 0.25 m. -->
<mujoco model="quadrotor">
  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" density="0"/>
    </default>
    <default class="rotor">
      <!-- Thrust along body z only; yaw torque comes from its own actuator so the mixer stays linear
           and the four rotor commands are the physical thrusts reported as energy. -->
      <motor ctrllimited="true" ctrlrange="0 6" gear="0 0 1 0 0 0"/>
    </default>
  </default>

  <worldbody>
    <body name="core">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.01 0.01 0.018"/>
      <!-- Collider: invisible to cameras (group 3) so no drone ever sees its own hull. -->
      <geom name="hull" type="sphere" size="0.25" group="3" contype="1" conaffinity="1" rgba="1 0 0 0.2"/>
      <geom name="body" class="visual" type="box" size="0.07 0.05 0.025" rgba="0.15 0.15 0.18 1"/>
      <geom name="arm_a" class="visual" type="box" size="0.17 0.012 0.008" euler="0 0 45" rgba="0.2 0.2 0.2 1"/>
      <geom name="arm_b" class="visual" type="box" size="0.17 0.012 0.008" euler="0 0 -45" rgba="0.2 0.2 0.2 1"/>
      <geom name="prop_fl" class="visual" type="cylinder" size="0.07 0.004" pos="0.12 0.12 0.015" rgba="0.9 0.3 0.1 1"/>
      <geom name="prop_fr" class="visual" type="cylinder" size="0.07 0.004" pos="0.12 -0.12 0.015" rgba="0.9 0.3 0.1 1"/>
      <geom name="prop_rl" class="visual" type="cylinder" size="0.07 0.004" pos="-0.12 0.12 0.015" rgba="0.2 0.4 0.9 1"/>
      <geom name="prop_rr" class="visual" type="cylinder" size="0.07 0.004" pos="-0.12 -0.12 0.015" rgba="0.2 0.4 0.9 1"/>
      <site name="rotor_fl" pos="0.12 0.12 0.015"/>
      <site name="rotor_fr" pos="0.12 -0.12 0.015"/>
      <site name="rotor_rl" pos="-0.12 0.12 0.015"/>
      <site name="rotor_rr" pos="-0.12 -0.12 0.015"/>
      <site name="imu" pos="0 0 0"/>
      <!-- Forward camera just outside the hull sphere, so the airframe is behind its image plane.
           MuJoCo cameras look along their local -z with +y up: xyaxes maps camera x to body -y and
           camera y to body +z, so the optical axis is body +x. -->
      <camera name="eye" pos="0.26 0 0" xyaxes="0 -1 0 0 0 1" fovy="90"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="thrust_fl" class="rotor" site="rotor_fl"/>
    <motor name="thrust_fr" class="rotor" site="rotor_fr"/>
    <motor name="thrust_rl" class="rotor" site="rotor_rl"/>
    <motor name="thrust_rr" class="rotor" site="rotor_rr"/>
    <motor name="yaw" site="imu" gear="0 0 0 0 0 1" ctrllimited="true" ctrlrange="-0.5 0.5"/>
  </actuator>

  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accel" site="imu"/>
  </sensor>
</mujoco>
