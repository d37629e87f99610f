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

  <asset>
    <!-- The whole visible airframe (body box, two crossed arms, four rotor plates) is ONE mesh:
         on a software rasteriser every geom is a draw call and dominates the cost of a small image. -->
    <mesh name="airframe"
          vertex="
              -0.07 -0.05 -0.025 -0.07 -0.05 0.025 -0.07 0.05 -0.025 -0.07 0.05 0.025 0.07 -0.05
              -0.025 0.07 -0.05 0.025 0.07 0.05 -0.025 0.07 0.05 0.025 -0.1117 -0.1287 -0.008
              -0.1117 -0.1287 0.008 -0.1287 -0.1117 -0.008 -0.1287 -0.1117 0.008 0.1287 0.1117
              -0.008 0.1287 0.1117 0.008 0.1117 0.1287 -0.008 0.1117 0.1287 0.008 -0.1287 0.1117
              -0.008 -0.1287 0.1117 0.008 -0.1117 0.1287 -0.008 -0.1117 0.1287 0.008 0.1117
              -0.1287 -0.008 0.1117 -0.1287 0.008 0.1287 -0.1117 -0.008 0.1287 -0.1117 0.008
              0.12 0.0351 0.011 0.12 0.0351 0.019 0.0351 0.12 0.011 0.0351 0.12 0.019 0.2049
              0.12 0.011 0.2049 0.12 0.019 0.12 0.2049 0.011 0.12 0.2049 0.019 0.12 -0.2049
              0.011 0.12 -0.2049 0.019 0.0351 -0.12 0.011 0.0351 -0.12 0.019 0.2049 -0.12 0.011
              0.2049 -0.12 0.019 0.12 -0.0351 0.011 0.12 -0.0351 0.019 -0.12 0.0351 0.011 -0.12
              0.0351 0.019 -0.2049 0.12 0.011 -0.2049 0.12 0.019 -0.0351 0.12 0.011 -0.0351 0.12
              0.019 -0.12 0.2049 0.011 -0.12 0.2049 0.019 -0.12 -0.2049 0.011 -0.12 -0.2049
              0.019 -0.2049 -0.12 0.011 -0.2049 -0.12 0.019 -0.0351 -0.12 0.011 -0.0351 -0.12
              0.019 -0.12 -0.0351 0.011 -0.12 -0.0351 0.019"
          face="
              0 3 2 0 1 3 4 7 5 4 6 7 0 5 1 0 4 5 2 7 6 2 3 7 0 6 4 0 2 6 1 7 3 1 5 7 8 11 10 8
              9 11 12 15 13 12 14 15 8 13 9 8 12 13 10 15 14 10 11 15 8 14 12 8 10 14 9 15 11 9
              13 15 16 19 18 16 17 19 20 23 21 20 22 23 16 21 17 16 20 21 18 23 22 18 19 23 16
              22 20 16 18 22 17 23 19 17 21 23 24 27 26 24 25 27 28 31 29 28 30 31 24 29 25 24
              28 29 26 31 30 26 27 31 24 30 28 24 26 30 25 31 27 25 29 31 32 35 34 32 33 35 36
              39 37 36 38 39 32 37 33 32 36 37 34 39 38 34 35 39 32 38 36 32 34 38 33 39 35 33
              37 39 40 43 42 40 41 43 44 47 45 44 46 47 40 45 41 40 44 45 42 47 46 42 43 47 40
              46 44 40 42 46 41 47 43 41 45 47 48 51 50 48 49 51 52 55 53 52 54 55 48 53 49 48
              52 53 50 55 54 50 51 55 48 54 52 48 50 54 49 55 51 49 53 55"/>
  </asset>

  <worldbody>
    <body name="core">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.01 0.01 0.018"/>
      <!-- Collider: invisible to cameras (group 3) so no drone ever sees its own hull. -->
      <geom name="hull" type="sphere" size="0.25" group="3" contype="1" conaffinity="1" rgba="1 0 0 0.2"/>
      <geom name="airframe" class="visual" type="mesh" mesh="airframe" rgba="0.2 0.2 0.25 1"/>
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

  <!-- No sensors: the controller reads the body's state from qpos and qvel. An accelerometer alone would
       make every mj_step run the post-constraint RNE pass for all bodies. -->
</mujoco>
