<!--
  UmazeGoal-M: D4RL's point-maze U_MAZE (maze2d-umaze) as SPEC.md describes it.
  Maze rows (row r, column c; wall boxes of half-size 0.5 at world (r + 1, c + 1)):
    #####
    #GOO#
    ###O#
    #OOO#
    #####
  The point mass is a sphere of radius 0.1 and density 1000 (mass 4.19 kg, as D4RL's model) on two
  slide joints at world (1.2, 1.2). Contacts are frictionless (condim 1) against the walls only: the
  ground is visual (D4RL's ground contact acts along z, which has no joint, so it changes nothing).
-->
<mujoco model="umaze">
  <compiler inertiafromgeom="true" angle="radian"/>
  <option timestep="0.01" gravity="0 0 0" integrator="Euler"/>
  <default>
    <joint damping="1" limited="false"/>
    <geom friction=".5 .1 .1" density="1000" margin="0.002" condim="1" contype="2" conaffinity="1"/>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".08 .11 .16" rgb2=".15 .18 .25" width="100" height="100"/>
    <material name="ground" texture="grid" texrepeat="16 16"/>
    <material name="wall" rgba=".7 .5 .3 1"/>
    <material name="target" rgba=".6 .3 .3 1"/>
  </asset>
  <worldbody>
    <light pos="2.5 2.5 6" dir="0 0 -1" directional="true"/>
    <geom name="ground" type="plane" size="40 40 0.25" pos="0 0 -0.1" material="ground" contype="0" conaffinity="0"/>
    <body name="particle" pos="1.2 1.2 0">
      <geom name="particle_geom" type="sphere" size="0.1" rgba="0 0 1 1" contype="1"/>
      <joint name="ball_x" type="slide" pos="0 0 0" axis="1 0 0"/>
      <joint name="ball_y" type="slide" pos="0 0 0" axis="0 1 0"/>
    </body>
    <site name="target_site" pos="1.2 1.2 0" size="0.2" material="target"/>
    <geom name="wall_0_0" type="box" material="wall" pos="1 1 0" size="0.5 0.5 0.2"/>
    <geom name="wall_0_1" type="box" material="wall" pos="1 2 0" size="0.5 0.5 0.2"/>
    <geom name="wall_0_2" type="box" material="wall" pos="1 3 0" size="0.5 0.5 0.2"/>
    <geom name="wall_0_3" type="box" material="wall" pos="1 4 0" size="0.5 0.5 0.2"/>
    <geom name="wall_0_4" type="box" material="wall" pos="1 5 0" size="0.5 0.5 0.2"/>
    <geom name="wall_1_0" type="box" material="wall" pos="2 1 0" size="0.5 0.5 0.2"/>
    <geom name="wall_1_4" type="box" material="wall" pos="2 5 0" size="0.5 0.5 0.2"/>
    <geom name="wall_2_0" type="box" material="wall" pos="3 1 0" size="0.5 0.5 0.2"/>
    <geom name="wall_2_1" type="box" material="wall" pos="3 2 0" size="0.5 0.5 0.2"/>
    <geom name="wall_2_2" type="box" material="wall" pos="3 3 0" size="0.5 0.5 0.2"/>
    <geom name="wall_2_4" type="box" material="wall" pos="3 5 0" size="0.5 0.5 0.2"/>
    <geom name="wall_3_0" type="box" material="wall" pos="4 1 0" size="0.5 0.5 0.2"/>
    <geom name="wall_3_4" type="box" material="wall" pos="4 5 0" size="0.5 0.5 0.2"/>
    <geom name="wall_4_0" type="box" material="wall" pos="5 1 0" size="0.5 0.5 0.2"/>
    <geom name="wall_4_1" type="box" material="wall" pos="5 2 0" size="0.5 0.5 0.2"/>
    <geom name="wall_4_2" type="box" material="wall" pos="5 3 0" size="0.5 0.5 0.2"/>
    <geom name="wall_4_3" type="box" material="wall" pos="5 4 0" size="0.5 0.5 0.2"/>
    <geom name="wall_4_4" type="box" material="wall" pos="5 5 0" size="0.5 0.5 0.2"/>
  </worldbody>
  <actuator>
    <motor name="motor_x" joint="ball_x" ctrlrange="-1 1" ctrllimited="true" gear="100"/>
    <motor name="motor_y" joint="ball_y" ctrlrange="-1 1" ctrllimited="true" gear="100"/>
  </actuator>
</mujoco>
