<mujoco model="brick">
  <compiler angle="radian"/>

  <option timestep="0.005" impratio="10" iterations="20" ls_iterations="10"/>

  <default>
    <default class="brick">
      <geom size="0.115 0.0565 0.0295" type="box" contype="0" conaffinity="0" material="clay"/>
    </default>
  </default>

  <asset>
    <material name="clay" rgba="0.7 0.33 0.22 1"/>
  </asset>

  <worldbody>
    <body name="brick" pos="0 0 0.0295">
      <inertial pos="0 0 0" quat="0 0.707107 0 0.707107" mass="2.9" diaginertia="0.01587 0.0136254 0.00392708"/>
      <joint name="brick" type="free"/>
      <geom name="brick" class="brick"/>
    </body>
  </worldbody>
</mujoco>
