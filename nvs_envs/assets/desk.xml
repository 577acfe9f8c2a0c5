<!-- The nvs-desk scene: materials, lights, floor and the movable parts of the desk.
     Positions are scene D's; nvs_envs.scene.builder moves the parts for scenes A-C and adds
     the static desk boxes (work surface, shelf, cabinet) whose layout depends on the scene.
     Geom names start with their contact part: table, shelf, drawer, slider, cabinet, button,
     switch, led, bulb, floor, stand; blocks are red_block, blue_block, pink_block. -->
<mujoco model="nvs_desk">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0041666666666666666" integrator="implicitfast" cone="elliptic" impratio="5"/>
  <visual>
    <!-- Coarse builtin tessellation: the CPU rasteriser pays per vertex, and the lights are
         directional, so flat surfaces look the same with few vertices. -->
    <quality shadowsize="0" offsamples="0" numslices="12" numstacks="8" numquads="1"/>
    <global offwidth="640" offheight="640"/>
    <map znear="0.005" zfar="5"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
  </visual>
  <statistic extent="2" center="0 0 0.4"/>

  <default>
    <geom solref="0.004 1" solimp="0.95 0.99 0.001 0.5 2" friction="0.8 0.01 0.0001"/>
    <default class="static">
      <geom type="box" material="desk"/>
    </default>
    <default class="block">
      <geom type="box" mass="1" friction="0.7 0.01 0.0001" condim="4"/>
    </default>
  </default>

  <asset>
    <texture name="floor" type="2d" builtin="checker" width="64" height="64" rgb1="0.92 0.92 0.92" rgb2="0.75 0.75 0.76"/>
    <material name="floor" texture="floor" texrepeat="6 6"/>
    <!-- desk textures; the builder picks one by scene -->
    <texture name="wood_A" type="2d" builtin="gradient" mark="random" random="0.25" width="64" height="64" rgb1="0.52 0.31 0.21" rgb2="0.42 0.24 0.16" markrgb="0.34 0.19 0.12"/>
    <texture name="wood_B" type="2d" builtin="gradient" mark="random" random="0.2" width="64" height="64" rgb1="0.98 0.80 0.58" rgb2="0.93 0.74 0.52" markrgb="0.85 0.64 0.43"/>
    <texture name="wood_C" type="2d" builtin="checker" mark="random" random="0.3" width="64" height="64" rgb1="0.66 0.45 0.27" rgb2="0.60 0.40 0.24" markrgb="0.48 0.31 0.18"/>
    <texture name="wood_D" type="2d" builtin="gradient" mark="random" random="0.35" width="64" height="64" rgb1="0.66 0.49 0.33" rgb2="0.57 0.42 0.28" markrgb="0.45 0.32 0.21"/>
    <material name="desk" texture="wood_D" texrepeat="3 3" specular="0.1"/>
    <material name="metal" rgba="0.35 0.36 0.38 1" specular="0.4"/>
    <material name="light_off" rgba="0.95 0.95 0.95 1" specular="0.3"/>
    <material name="led_on" rgba="0 1 0 1" emission="0.8"/>
    <material name="bulb_on" rgba="1 1 0 1" emission="0.8"/>
    <material name="robot_stand" rgba="0.25 0.25 0.27 1"/>
  </asset>

  <worldbody>
    <light name="sun" directional="true" pos="0 0 3" dir="0.3 0.4 -1" diffuse="0.55 0.55 0.55" castshadow="false"/>
    <!-- group 2: drawn last (see nvs_envs.cameras); grid spacing 3 m draws the floor as 4 quads -->
    <!-- margin = gap: floor contacts enter the solver 2 cm early, so a block dropped from the
         desk (3 m/s, 12 mm a substep) stops at the floor instead of sinking into it -->
    <geom name="floor" type="plane" size="3 3 3" material="floor" group="2" margin="0.02" gap="0.02"/>
    <geom name="stand" type="box" pos="-0.34 -0.46 0.12" size="0.1 0.1 0.12" material="robot_stand"/>

    <body name="desk">
      <!-- drawer: an open tray under the work surface, opening toward the robot (-y) -->
      <body name="drawer" pos="0.18 0 0.32">
        <joint name="drawer" type="slide" axis="0 -1 0" range="0 0.22" damping="60" frictionloss="6" armature="0.5"/>
        <geom name="drawer_bottom" class="static" pos="0 0 -0.045" size="0.22 0.16 0.005" mass="1.2"/>
        <geom name="drawer_side_l" class="static" pos="-0.215 0 0" size="0.005 0.16 0.045" mass="0.5"/>
        <geom name="drawer_side_r" class="static" pos="0.215 0 0" size="0.005 0.16 0.045" mass="0.5"/>
        <geom name="drawer_back" class="static" pos="0 0.155 0" size="0.21 0.005 0.045" mass="0.5"/>
        <geom name="drawer_front" class="static" pos="0 -0.165 0.005" size="0.22 0.01 0.05" mass="1.0"/>
        <geom name="drawer_handle" type="box" material="metal" pos="0 -0.205 0.01" size="0.07 0.008 0.008" mass="0.2"/>
        <geom name="drawer_handle_l" type="box" material="metal" pos="-0.062 -0.19 0.01" size="0.008 0.013 0.008" mass="0.1"/>
        <geom name="drawer_handle_r" type="box" material="metal" pos="0.062 -0.19 0.01" size="0.008 0.013 0.008" mass="0.1"/>
      </body>

      <!-- sliding door in front of the two compartments; +q moves it toward -x -->
      <body name="slider" pos="-0.10 0.075 0.535">
        <joint name="slider" type="slide" axis="-1 0 0" range="0 0.28" damping="40" frictionloss="5" armature="0.3"/>
        <geom name="slider_door" class="static" pos="0.14 -0.065 0" size="0.14 0.008 0.092" mass="1"/>
        <geom name="slider_handle" type="box" material="metal" pos="0.14 -0.105 0" size="0.008 0.008 0.05" mass="0.1"/>
        <geom name="slider_handle_t" type="box" material="metal" pos="0.14 -0.088 0.042" size="0.008 0.012 0.008" mass="0.05"/>
        <geom name="slider_handle_b" type="box" material="metal" pos="0.14 -0.088 -0.042" size="0.008 0.012 0.008" mass="0.05"/>
      </body>

      <!-- push button on the work surface: pressed down, springs back -->
      <geom name="button_base" type="cylinder" pos="-0.12 -0.12 0.445" size="0.042 0.005" material="metal"/>
      <body name="button" pos="-0.12 -0.12 0.46" gravcomp="1">
        <joint name="button" type="slide" axis="0 0 -1" range="0 0.02" stiffness="400" springref="0" damping="4"/>
        <geom name="button_cap" type="cylinder" size="0.032 0.012" rgba="0.85 0.1 0.1 1" mass="0.05"/>
      </body>

      <!-- switch: a lever sliding up and back along (0, 0.5, 0.866) -->
      <geom name="switch_base" type="box" pos="0.30 0.083 0.53" quat="0.96593 -0.25882 0 0" size="0.07 0.008 0.075" material="metal"/>
      <geom name="switch_post" class="static" pos="0.30 0.12 0.48" size="0.05 0.02 0.04"/>
      <body name="switch" pos="0.30 0.061 0.495" quat="0.96593 -0.25882 0 0" gravcomp="1">
        <joint name="switch" type="slide" axis="0 0 1" range="0 0.088" damping="20" frictionloss="3" armature="0.1"/>
        <geom name="switch_lever" type="box" pos="0 -0.016 0" size="0.06 0.032 0.016" rgba="0.15 0.15 0.15 1" mass="0.1"/>
      </body>

      <!-- lights on the cabinet top -->
      <geom name="led" type="box" pos="-0.12 0.16 0.648" size="0.08 0.008 0.02" material="light_off"/>
      <geom name="bulb_glass" type="sphere" pos="0.30 0.134 0.656" size="0.028" material="light_off"/>
      <geom name="bulb_socket" type="cylinder" pos="0.30 0.134 0.634" size="0.014 0.008" material="metal"/>
    </body>

    <!-- blocks: sizes are scene D's and set per scene by the builder -->
    <body name="red_block" pos="0.1 -0.1 0.461">
      <freejoint name="red_block"/>
      <geom name="red_block" class="block" size="0.028 0.02 0.02" rgba="1 0 0 1"/>
    </body>
    <body name="blue_block" pos="0.2 -0.1 0.461">
      <freejoint name="blue_block"/>
      <geom name="blue_block" class="block" size="0.02 0.02 0.02" rgba="0 0 1 1"/>
    </body>
    <body name="pink_block" pos="0.3 -0.1 0.461">
      <freejoint name="pink_block"/>
      <geom name="pink_block" class="block" size="0.04 0.02 0.02" rgba="1 0 1 1"/>
    </body>

    <camera name="static" mode="fixed" fovy="10" pos="2.8715 -2.1666 2.5552"/>
    <camera name="extra" mode="fixed" fovy="45" pos="0 0 2"/>
  </worldbody>

  <!-- The desk is welded to the world, so MuJoCo's parent filter does not separate it from
       its moving parts: their joints, not contacts, keep them in place. -->
  <contact>
    <exclude body1="desk" body2="drawer"/>
    <exclude body1="desk" body2="slider"/>
    <exclude body1="desk" body2="button"/>
    <exclude body1="desk" body2="switch"/>
  </contact>
</mujoco>
