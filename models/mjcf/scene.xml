<mujoco model="bricklax_scene">
  <compiler angle="radian" meshdir="../assets/irb2600/meshes"/>

  <option timestep="0.005" impratio="10" iterations="20" ls_iterations="10"/>

  <size nkey="2"/>

  <visual>
    <global azimuth="150" elevation="-25"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.6 0.6 0.6"/>
  </visual>

  <default>
    <default class="irb2600">
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <geom contype="0" conaffinity="0" group="3"/>
      </default>
    </default>
    <default class="2fgp20/main">
      <default class="2fgp20/2fgp20">
        <default class="2fgp20/visual">
          <geom contype="0" conaffinity="0" group="2" density="0"/>
        </default>
        <default class="2fgp20/collision">
          <geom contype="0" conaffinity="0" group="3"/>
        </default>
      </default>
    </default>
    <default class="brick">
      <geom size="0.115 0.0565 0.0295" type="box" contype="0" conaffinity="0" material="clay"/>
    </default>
  </default>

  <asset>
    <texture type="2d" colorspace="auto" name="grid" builtin="checker" rgb1="0.42 0.42 0.4" rgb2="0.36 0.36 0.34" width="300" height="300"/>
    <texture type="skybox" colorspace="auto" name="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <material name="irb2600_0" rgba="0.25 0.25 0.27 1"/>
    <material name="irb2600_1" rgba="0.93 0.93 0.91 1"/>
    <material name="2fgp20/2fgp20_0" rgba="0.15 0.15 0.17 1"/>
    <material name="2fgp20/2fgp20_1" rgba="0.55 0.55 0.6 1"/>
    <material name="clay" rgba="0.7 0.33 0.22 1"/>
    <material name="floor" texture="grid" texrepeat="5 5"/>
    <material name="chalk" rgba="0.95 0.9 0.35 1"/>
    <mesh name="base_link" content_type="model/stl" file="base_link.stl"/>
    <mesh name="link_1" content_type="model/stl" file="link_1.stl"/>
    <mesh name="link_2" content_type="model/stl" file="link_2.stl"/>
    <mesh name="link_3" content_type="model/stl" file="link_3.stl"/>
    <mesh name="link_4" content_type="model/stl" file="link_4.stl"/>
    <mesh name="link_5" content_type="model/stl" file="link_5.stl"/>
    <mesh name="link_6" content_type="model/stl" file="link_6.stl"/>
  </asset>

  <worldbody>
    <geom name="floor" size="0 0 0.05" type="plane" contype="0" conaffinity="0" material="floor"/>
    <geom name="pile_brick_0" class="brick" pos="0 -0.95 0.0295"/>
    <geom name="pile_brick_1" class="brick" pos="0 -0.95 0.0885"/>
    <geom name="pile_brick_2" class="brick" pos="0 -0.95 0.1475"/>
    <geom name="pile_brick_3" class="brick" pos="0 -0.95 0.2065"/>
    <camera name="d456" pos="1 0 2" fovy="58"/>
    <light name="sun" pos="0.5 0 4" type="directional"/>
    <body name="base_link" childclass="irb2600" gravcomp="1">
      <inertial pos="-0.0930307 0.000447407 0.100026" quat="0.00273332 0.72089 -0.00228219 0.693041" mass="92.5" diaginertia="3.44961 2.65569 1.45098"/>
      <geom name="base_link_visual" class="visual" pos="8.74301e-16 -3.68629e-18 -9.29812e-16" quat="1 0 0 0" type="mesh" material="irb2600_0" mesh="base_link"/>
      <geom name="base_link_collision" class="collision" size="0.115 0.24482 0.343608" pos="-0.0755785 0.00696592 0.115" quat="0.698501 -0.109986 0.698501 0.109986" type="box" rgba="0.25 0.25 0.27 1"/>
      <body name="link_1" pos="0 0 0.445" gravcomp="1">
        <inertial pos="0.0421377 0.0272309 -0.0564748" quat="0.546297 0.309408 0.48577 0.608156" mass="69.4" diaginertia="1.81308 1.61394 1.45038"/>
        <joint name="joint_1" class="main" range="-3.1416 3.1416" actuatorfrcrange="-3000 3000" armature="5"/>
        <geom name="link_1_visual" class="visual" pos="-2.98372e-16 -1.9082e-16 4.02456e-16" quat="1 0 0 0" type="mesh" material="irb2600_1" mesh="link_1"/>
        <geom name="link_1_collision" class="collision" size="0.214344 0.226552 0.245749" pos="0.0327193 0.065761 -0.0635615" quat="0.498563 -0.497229 -0.495969 0.508147" type="box" rgba="0.93 0.93 0.91 1"/>
        <body name="link_2" pos="0.15 0 0" gravcomp="1">
          <inertial pos="0.00111365 -0.169888 0.316039" quat="0.706891 0.00309757 -0.00291985 0.70731" mass="35" diaginertia="1.70215 1.66646 0.120878"/>
          <joint name="joint_2" class="main" range="-1.658 2.705" actuatorfrcrange="-3000 3000" armature="5" axis="0 1 0"/>
          <geom name="link_2_visual" class="visual" pos="-3.03577e-18 4.44089e-16 -8.32667e-16" quat="1 0 0 0" type="mesh" material="irb2600_1" mesh="link_2"/>
          <geom name="link_2_collision" class="collision" size="0.0861541 0.34827" pos="-0.00662898 -0.169014 0.335129" quat="0.000288826 -0.0100117 -0.023516 0.999673" type="capsule" rgba="0.93 0.93 0.91 1"/>
          <body name="link_3" pos="0 0 0.7" gravcomp="1">
            <inertial pos="0.0563906 0.0120367 0.0696917" quat="0.524232 0.506251 0.410886 0.54778" mass="68.6" diaginertia="1.24425 1.1595 0.925484"/>
            <joint name="joint_3" class="main" range="-3.142 1.309" actuatorfrcrange="-1500 1500" armature="3" axis="0 1 0"/>
            <geom name="link_3_visual" class="visual" pos="-2.498e-16 -4.68375e-17 -3.05311e-16" quat="1 0 0 0" type="mesh" material="irb2600_1" mesh="link_3"/>
            <geom name="link_3_collision" class="collision" size="0.17283 0.178538 0.221302" pos="0.0825765 0.0209086 0.0598202" quat="0.532423 0.480621 0.508957 0.475912" type="box" rgba="0.93 0.93 0.91 1"/>
            <body name="link_4" pos="0 0 0.115" gravcomp="1">
              <inertial pos="0.575133 0.000751792 -1.94242e-05" quat="0.00353138 0.70718 0.00688486 0.706992" mass="18" diaginertia="0.499552 0.493179 0.0594038"/>
              <joint name="joint_4" class="main" range="-6.981 6.981" actuatorfrcrange="-400 400" armature="1" axis="1 0 0"/>
              <geom name="link_4_visual" class="visual" pos="-4.32987e-15 -5.09575e-18 1.42302e-19" quat="1 0 0 0" type="mesh" material="irb2600_1" mesh="link_4"/>
              <geom name="link_4_collision" class="collision" size="0.0798392 0.212033" pos="0.578853 -0.00318585 -2.0273e-05" quat="0.501796 -0.501796 -0.498197 0.498197" type="capsule" rgba="0.93 0.93 0.91 1"/>
              <body name="link_5" pos="0.795 0 0" gravcomp="1">
                <inertial pos="1.69969e-05 -2.04733e-07 -1.38629e-05" quat="0.655891 -0.264225 -0.26421 0.655885" mass="1.07" diaginertia="0.00175604 0.00102865 0.00102704"/>
                <joint name="joint_5" class="main" range="-2.094 2.094" actuatorfrcrange="-400 400" armature="1" axis="0 1 0"/>
                <geom name="link_5_visual" class="visual" quat="1 0 0 0" type="mesh" material="irb2600_1" mesh="link_5"/>
                <geom name="link_5_collision" class="collision" size="0.0205 0.0572227 0.0572891" pos="1.87983e-06 0 4.90139e-06" quat="0.128998 0.695241 -0.695241 -0.128998" type="box" rgba="0.93 0.93 0.91 1"/>
                <body name="link_6" pos="0.085 0 0" gravcomp="1">
                  <inertial pos="-0.0138407 6.27298e-07 2.52559e-06" quat="0.731583 0.681752 -8.82746e-06 -1.19724e-05" mass="0.14" diaginertia="5.62976e-05 3.96521e-05 3.96481e-05"/>
                  <joint name="joint_6" class="main" range="-6.981 6.981" actuatorfrcrange="-200 200" armature="0.5" axis="1 0 0"/>
                  <geom name="link_6_visual" class="visual" quat="1 0 0 0" type="mesh" material="irb2600_1" mesh="link_6"/>
                  <geom name="link_6_collision" class="collision" size="0.017 0.0314888 0.0315" pos="-0.017 0 -9.31323e-09" quat="1.49571e-09 -9.92227e-10 -0.552805 0.833311" type="box" rgba="0.93 0.93 0.91 1"/>
                  <body name="flange" gravcomp="1">
                    <inertial pos="0 0 0" mass="0" diaginertia="1e-09 1e-09 1e-09"/>
                    <body name="tool0" quat="0.707107 0 0.707107 0" gravcomp="1">
                      <inertial pos="0 0 0" mass="0" diaginertia="1e-09 1e-09 1e-09"/>
                      <site name="attachment_site" group="5"/>
                      <body name="gripper_base" childclass="2fgp20/2fgp20" gravcomp="1">
                        <inertial pos="0 0 0.0595" quat="0.707107 -1.13318e-09 -1.13318e-09 0.707107" mass="1.2" diaginertia="0.0027386 0.0019061 0.0018125"/>
                        <geom name="gripper_base_visual" class="2fgp20/visual" size="0.0575 0.035 0.0595" pos="0 0 0.0595" type="box" material="2fgp20/2fgp20_0"/>
                        <geom name="gripper_base_collision" class="2fgp20/collision" size="0.0575 0.035 0.0595" pos="0 0 0.0595" type="box" rgba="0.15 0.15 0.17 1"/>
                        <site name="tcp" pos="0 0 0.16" group="5"/>
                        <camera name="d405" quat="-0.258819 0.965926 0 0" pos="0 0.13 0.02" fovy="58"/>
                        <body name="left_finger" pos="0 0.07 0.119" gravcomp="1">
                          <inertial pos="0 0.0075 0.0325" quat="0.707107 -1.13318e-09 -1.13318e-09 0.707107" mass="0.1" diaginertia="0.000161133 9.76667e-05 7.15333e-05"/>
                          <joint name="left_finger_joint" class="main" type="slide" range="0 0.04" actuatorfrcrange="-150 150" armature="0.3" damping="5" axis="0 -1 0" actuatorfrclimited="false"/>
                          <geom name="left_pillar_visual" class="2fgp20/visual" size="0.02 0.007 0.035" pos="0 0.011 0.024" type="box" material="2fgp20/2fgp20_0"/>
                          <geom name="left_pillar_collision" class="2fgp20/collision" size="0.02 0.007 0.035" pos="0 0.011 0.024" type="box" rgba="0.15 0.15 0.17 1"/>
                          <geom name="left_pad_visual" class="2fgp20/visual" size="0.025 0.004 0.018" pos="0 0.004 0.041" type="box" material="2fgp20/2fgp20_1"/>
                          <geom name="left_pad_collision" class="2fgp20/collision" size="0.025 0.004 0.018" pos="0 0.004 0.041" type="box" rgba="0.55 0.55 0.6 1"/>
                        </body>
                        <body name="right_finger" pos="0 -0.07 0.119" quat="1.7949e-09 0 0 1" gravcomp="1">
                          <inertial pos="0 0.0075 0.0325" quat="0.707107 -1.13318e-09 -1.13318e-09 0.707107" mass="0.1" diaginertia="0.000161133 9.76667e-05 7.15333e-05"/>
                          <joint name="right_finger_joint" class="main" type="slide" range="0 0.04" actuatorfrcrange="-150 150" armature="0.3" damping="5" axis="0 -1 0" actuatorfrclimited="false"/>
                          <geom name="right_pillar_visual" class="2fgp20/visual" size="0.02 0.007 0.035" pos="0 0.011 0.024" type="box" material="2fgp20/2fgp20_0"/>
                          <geom name="right_pillar_collision" class="2fgp20/collision" size="0.02 0.007 0.035" pos="0 0.011 0.024" type="box" rgba="0.15 0.15 0.17 1"/>
                          <geom name="right_pad_visual" class="2fgp20/visual" size="0.025 0.004 0.018" pos="0 0.004 0.041" type="box" material="2fgp20/2fgp20_1"/>
                          <geom name="right_pad_collision" class="2fgp20/collision" size="0.025 0.004 0.018" pos="0 0.004 0.041" type="box" rgba="0.55 0.55 0.6 1"/>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="brick_held">
      <joint name="brick_held" type="free"/>
      <geom name="brick_held" class="brick" mass="2.9"/>
    </body>
    <body name="wall_brick_00" pos="0 0 -5" mocap="true">
      <geom name="wall_brick_00" class="brick"/>
    </body>
    <body name="wall_brick_01" pos="0.5 0 -5" mocap="true">
      <geom name="wall_brick_01" class="brick"/>
    </body>
    <body name="wall_brick_02" pos="1 0 -5" mocap="true">
      <geom name="wall_brick_02" class="brick"/>
    </body>
    <body name="wall_brick_03" pos="1.5 0 -5" mocap="true">
      <geom name="wall_brick_03" class="brick"/>
    </body>
    <body name="wall_brick_04" pos="2 0 -5" mocap="true">
      <geom name="wall_brick_04" class="brick"/>
    </body>
    <body name="wall_brick_05" pos="2.5 0 -5" mocap="true">
      <geom name="wall_brick_05" class="brick"/>
    </body>
    <body name="wall_brick_06" pos="3 0 -5" mocap="true">
      <geom name="wall_brick_06" class="brick"/>
    </body>
    <body name="wall_brick_07" pos="3.5 0 -5" mocap="true">
      <geom name="wall_brick_07" class="brick"/>
    </body>
    <body name="wall_brick_08" pos="4 0 -5" mocap="true">
      <geom name="wall_brick_08" class="brick"/>
    </body>
    <body name="wall_brick_09" pos="4.5 0 -5" mocap="true">
      <geom name="wall_brick_09" class="brick"/>
    </body>
    <body name="wall_brick_10" pos="5 0 -5" mocap="true">
      <geom name="wall_brick_10" class="brick"/>
    </body>
    <body name="wall_brick_11" pos="5.5 0 -5" mocap="true">
      <geom name="wall_brick_11" class="brick"/>
    </body>
    <body name="wall_brick_12" pos="6 0 -5" mocap="true">
      <geom name="wall_brick_12" class="brick"/>
    </body>
    <body name="wall_brick_13" pos="6.5 0 -5" mocap="true">
      <geom name="wall_brick_13" class="brick"/>
    </body>
    <body name="wall_brick_14" pos="7 0 -5" mocap="true">
      <geom name="wall_brick_14" class="brick"/>
    </body>
    <body name="wall_brick_15" pos="7.5 0 -5" mocap="true">
      <geom name="wall_brick_15" class="brick"/>
    </body>
    <body name="wall_brick_16" pos="8 0 -5" mocap="true">
      <geom name="wall_brick_16" class="brick"/>
    </body>
    <body name="wall_brick_17" pos="8.5 0 -5" mocap="true">
      <geom name="wall_brick_17" class="brick"/>
    </body>
    <body name="setout_mark_00" pos="0 3 -5" mocap="true">
      <geom name="setout_mark_00" size="0.12 0.005 0.001" type="box" contype="0" conaffinity="0" mass="0" material="chalk"/>
    </body>
    <body name="setout_mark_01" pos="0.5 3 -5" mocap="true">
      <geom name="setout_mark_01" size="0.12 0.005 0.001" type="box" contype="0" conaffinity="0" mass="0" material="chalk"/>
    </body>
    <body name="setout_mark_02" pos="1 3 -5" mocap="true">
      <geom name="setout_mark_02" size="0.12 0.005 0.001" type="box" contype="0" conaffinity="0" mass="0" material="chalk"/>
    </body>
    <body name="setout_mark_03" pos="1.5 3 -5" mocap="true">
      <geom name="setout_mark_03" size="0.12 0.005 0.001" type="box" contype="0" conaffinity="0" mass="0" material="chalk"/>
    </body>
    <body name="setout_mark_04" pos="2 3 -5" mocap="true">
      <geom name="setout_mark_04" size="0.12 0.005 0.001" type="box" contype="0" conaffinity="0" mass="0" material="chalk"/>
    </body>
    <body name="setout_mark_05" pos="2.5 3 -5" mocap="true">
      <geom name="setout_mark_05" size="0.12 0.005 0.001" type="box" contype="0" conaffinity="0" mass="0" material="chalk"/>
    </body>
    <body name="setout_mark_06" pos="3 3 -5" mocap="true">
      <geom name="setout_mark_06" size="0.12 0.005 0.001" type="box" contype="0" conaffinity="0" mass="0" material="chalk"/>
    </body>
  </worldbody>

  <contact>
    <pair geom1="floor" geom2="brick_held" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_00" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_01" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_02" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_03" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_04" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_05" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_06" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_07" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_08" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_09" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_10" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_11" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_12" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_13" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_14" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_15" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_16" friction="0.6 0.6"/>
    <pair geom1="brick_held" geom2="wall_brick_17" friction="0.6 0.6"/>
    <pair geom1="left_pad_collision" geom2="brick_held" friction="0.4 0.4" solref="0.01" solimp="0.95 0.99"/>
    <pair geom1="right_pad_collision" geom2="brick_held" friction="0.4 0.4" solref="0.01" solimp="0.95 0.99"/>
  </contact>

  <equality>
    <joint name="finger_coupling" joint1="right_finger_joint" joint2="left_finger_joint" solref="0.01" solimp="0.99 0.999"/>
    <weld name="grasp" body1="gripper_base" body2="brick_held" relpose="0 0 0.16 1 0 0 0" solref="0.01"/>
  </equality>

  <actuator>
    <general name="joint_1" joint="joint_1" ctrlrange="-3.1416 3.1416" ctrllimited="true" input="pos" biastype="affine" gainprm="100000" biasprm="0 -100000 -3191.55"/>
    <general name="joint_2" joint="joint_2" ctrlrange="-1.658 2.705" ctrllimited="true" input="pos" biastype="affine" gainprm="100000" biasprm="0 -100000 -4755.87"/>
    <general name="joint_3" joint="joint_3" ctrlrange="-3.142 1.309" ctrllimited="true" input="pos" biastype="affine" gainprm="50000" biasprm="0 -50000 -1433.82"/>
    <general name="joint_4" joint="joint_4" ctrlrange="-6.981 6.981" ctrllimited="true" input="pos" biastype="affine" gainprm="10000" biasprm="0 -10000 -206.266"/>
    <general name="joint_5" joint="joint_5" ctrlrange="-2.094 2.094" ctrllimited="true" input="pos" biastype="affine" gainprm="10000" biasprm="0 -10000 -203.77"/>
    <general name="joint_6" joint="joint_6" ctrlrange="-6.981 6.981" ctrllimited="true" input="pos" biastype="affine" gainprm="5000" biasprm="0 -5000 -100.32"/>
    <general name="gripper" joint="left_finger_joint" ctrlrange="0 0.08" ctrllimited="true" forcelimited="true" forcerange="-150 150" gear="2" input="pos" biastype="affine" gainprm="3000" biasprm="0 -3000 -60"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0 0 0 0 0 0 0 1.19 0 1.26 0.707107 0 0.707107 0"/>
    <key name="post_pick" qpos="-1.5708 0.0851978 0.456637 0 1.02896 1.5708 0.0135 0.0135 7.92968e-10 -0.95 0.586 0 1 -9.55103e-10 1.60255e-09" ctrl="-1.5708 0.0851978 0.456637 0 1.02896 1.5708 0.08"/>
  </keyframe>
</mujoco>
