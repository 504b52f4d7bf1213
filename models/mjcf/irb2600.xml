<mujoco model="irb2600">
  <compiler angle="radian" meshdir="../assets/irb2600/meshes"/>

  <option timestep="0.005" impratio="10" iterations="20" ls_iterations="10"/>

  <size nkey="1"/>

  <default>
    <default class="irb2600">
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <geom contype="0" conaffinity="0" group="3"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="irb2600_0" rgba="0.25 0.25 0.27 1"/>
    <material name="irb2600_1" rgba="0.93 0.93 0.91 1"/>
    <mesh name="base_link" content_type="model/stl" file="base_link.stl"/>
    <mesh name="link_1" content_type="model/stl" file="link_1.stl"/>
    <mesh name="link_2" content_type="model/stl" file="link_2.stl"/>
    <mesh name="link_3" content_type="model/stl" file="link_3.stl"/>
    <mesh name="link_4" content_type="model/stl" file="link_4.stl"/>
    <mesh name="link_5" content_type="model/stl" file="link_5.stl"/>
    <mesh name="link_6" content_type="model/stl" file="link_6.stl"/>
  </asset>

  <worldbody>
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
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="joint_1" joint="joint_1" ctrlrange="-3.1416 3.1416" ctrllimited="true" input="pos" biastype="affine" gainprm="100000" biasprm="0 -100000 -3087.23"/>
    <general name="joint_2" joint="joint_2" ctrlrange="-1.658 2.705" ctrllimited="true" input="pos" biastype="affine" gainprm="100000" biasprm="0 -100000 -4726.98"/>
    <general name="joint_3" joint="joint_3" ctrlrange="-3.142 1.309" ctrllimited="true" input="pos" biastype="affine" gainprm="50000" biasprm="0 -50000 -1378.08"/>
    <general name="joint_4" joint="joint_4" ctrlrange="-6.981 6.981" ctrllimited="true" input="pos" biastype="affine" gainprm="10000" biasprm="0 -10000 -205.961"/>
    <general name="joint_5" joint="joint_5" ctrlrange="-2.094 2.094" ctrllimited="true" input="pos" biastype="affine" gainprm="10000" biasprm="0 -10000 -200.249"/>
    <general name="joint_6" joint="joint_6" ctrlrange="-6.981 6.981" ctrllimited="true" input="pos" biastype="affine" gainprm="5000" biasprm="0 -5000 -100.006"/>
  </actuator>

  <keyframe>
    <key name="home"/>
  </keyframe>
</mujoco>
