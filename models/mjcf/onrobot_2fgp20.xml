<mujoco model="onrobot_2fgp20">
  <compiler angle="radian"/>

  <option timestep="0.005" impratio="10" iterations="20" ls_iterations="10"/>

  <default>
    <default class="2fgp20">
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <geom contype="0" conaffinity="0" group="3"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="2fgp20_0" rgba="0.15 0.15 0.17 1"/>
    <material name="2fgp20_1" rgba="0.55 0.55 0.6 1"/>
  </asset>

  <worldbody>
    <body name="gripper_base" childclass="2fgp20" gravcomp="1">
      <inertial pos="0 0 0.0595" quat="0.707107 -1.13318e-09 -1.13318e-09 0.707107" mass="1.2" diaginertia="0.0027386 0.0019061 0.0018125"/>
      <geom name="gripper_base_visual" class="visual" size="0.0575 0.035 0.0595" pos="0 0 0.0595" type="box" material="2fgp20_0"/>
      <geom name="gripper_base_collision" class="collision" size="0.0575 0.035 0.0595" pos="0 0 0.0595" type="box" rgba="0.15 0.15 0.17 1"/>
      <site name="tcp" pos="0 0 0.16" group="5"/>
      <camera name="d405" quat="-0.258819 0.965926 0 0" pos="0 0.13 0.02" fovy="58"/>
      <body name="left_finger" pos="0 0.07 0.119" gravcomp="1">
        <inertial pos="0 0.0075 0.0325" quat="0.707107 -1.13318e-09 -1.13318e-09 0.707107" mass="0.1" diaginertia="0.000161133 9.76667e-05 7.15333e-05"/>
        <joint name="left_finger_joint" class="main" type="slide" range="0 0.04" actuatorfrcrange="-150 150" armature="0.3" damping="5" axis="0 -1 0" actuatorfrclimited="false"/>
        <geom name="left_pillar_visual" class="visual" size="0.02 0.007 0.035" pos="0 0.011 0.024" type="box" material="2fgp20_0"/>
        <geom name="left_pillar_collision" class="collision" size="0.02 0.007 0.035" pos="0 0.011 0.024" type="box" rgba="0.15 0.15 0.17 1"/>
        <geom name="left_pad_visual" class="visual" size="0.025 0.004 0.018" pos="0 0.004 0.041" type="box" material="2fgp20_1"/>
        <geom name="left_pad_collision" class="collision" size="0.025 0.004 0.018" pos="0 0.004 0.041" type="box" rgba="0.55 0.55 0.6 1"/>
      </body>
      <body name="right_finger" pos="0 -0.07 0.119" quat="1.7949e-09 0 0 1" gravcomp="1">
        <inertial pos="0 0.0075 0.0325" quat="0.707107 -1.13318e-09 -1.13318e-09 0.707107" mass="0.1" diaginertia="0.000161133 9.76667e-05 7.15333e-05"/>
        <joint name="right_finger_joint" class="main" type="slide" range="0 0.04" actuatorfrcrange="-150 150" armature="0.3" damping="5" axis="0 -1 0" actuatorfrclimited="false"/>
        <geom name="right_pillar_visual" class="visual" size="0.02 0.007 0.035" pos="0 0.011 0.024" type="box" material="2fgp20_0"/>
        <geom name="right_pillar_collision" class="collision" size="0.02 0.007 0.035" pos="0 0.011 0.024" type="box" rgba="0.15 0.15 0.17 1"/>
        <geom name="right_pad_visual" class="visual" size="0.025 0.004 0.018" pos="0 0.004 0.041" type="box" material="2fgp20_1"/>
        <geom name="right_pad_collision" class="collision" size="0.025 0.004 0.018" pos="0 0.004 0.041" type="box" rgba="0.55 0.55 0.6 1"/>
      </body>
    </body>
  </worldbody>

  <equality>
    <joint name="finger_coupling" joint1="right_finger_joint" joint2="left_finger_joint" solref="0.01" solimp="0.99 0.999"/>
  </equality>

  <actuator>
    <general name="gripper" joint="left_finger_joint" ctrlrange="0 0.08" ctrllimited="true" forcelimited="true" forcerange="-150 150" gear="2" input="pos" biastype="affine" gainprm="3000" biasprm="0 -3000 -60"/>
  </actuator>
</mujoco>
