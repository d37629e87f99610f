<!-- The world the swarm flies in: floor, lights, region border, overview camera.
     Rendering settings keep llvmpipe cheap (BENCHMARKS.md, "Env throughput"): no shadows, no multisampling, low tessellation
     and a coarse floor grid, because off-screen rendering on llvmpipe pays for every one of them. -->
<mujoco model="arena">
  <!-- 80 Hz physics: four substeps per 0.05 s control step, the onboard controller runs at each
       (swarm_mj/sim/dynamics.py); stable for the 18 rad/s attitude loop and cheap enough for
       ~1000 env steps/s on two cores. -->
  <option timestep="0.0125" integrator="Euler" gravity="0 0 -9.81"/>
  <!-- Fixed extent so the clip planes are known: near = 0.001*30 = 3 cm, far = 4*30 = 120 m. -->
  <statistic extent="30" center="-5 -5 2"/>
  <visual>
    <global offwidth="1024" offheight="768" fovy="45"/>
    <quality shadowsize="0" offsamples="0" numslices="24" numstacks="8" numquads="1"/>
    <map znear="0.001" zfar="4"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="64" height="64"
             rgb1="0.42 0.45 0.40" rgb2="0.30 0.33 0.29"/>
    <material name="floor" texture="grid" texrepeat="15 15" reflectance="0"/>
  </asset>

  <default>
    <default class="border">
      <geom type="box" contype="0" conaffinity="0" group="2" rgba="0.9 0.8 0.1 1"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" directional="true" castshadow="false" pos="0 0 30" dir="0.3 0.2 -1"
           diffuse="0.6 0.6 0.6" specular="0 0 0"/>
    <!-- contype 2 / conaffinity 1: drones (1/1) hit the floor, static world geoms never pair up. -->
    <geom name="floor" type="plane" pos="-5 -5 0" size="25 25 5" material="floor" contype="2" conaffinity="1"/>
    <!-- Region x, y in [-20, 10]: thin visual-only strips just above the floor, in geom group 2,
         which only the overview renders (drones see groups 0 and 1: fewer draw calls). -->
    <geom name="border_south" class="border" pos="-5 -20 0.01" size="15.05 0.05 0.01"/>
    <geom name="border_north" class="border" pos="-5 10 0.01" size="15.05 0.05 0.01"/>
    <geom name="border_west" class="border" pos="-20 -5 0.01" size="0.05 15.05 0.01"/>
    <geom name="border_east" class="border" pos="10 -5 0.01" size="0.05 15.05 0.01"/>
    <!-- Third-person view of the whole region from the south, tilted 30 degrees off vertical. -->
    <camera name="overview" pos="-5 -27 38" xyaxes="1 0 0 0 0.866 0.5" fovy="45"/>
  </worldbody>
</mujoco>
