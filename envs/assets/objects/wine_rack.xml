<!-- wine_rack: wooden box rack with a flat top (top_region) and visual bottle holes. -->
<mujoco model="wine_rack">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="wine_rack" pos="0 0 0">
      <geom name="rack_top" type="box" pos="0 0 0.115" size="0.1 0.1 0.005" rgba="0.45 0.27 0.13 1" group="2" mass="0.4" friction="1 0.01 0.001" condim="3"/>
      <geom name="rack_left" type="box" pos="0 0.095 0.055" size="0.1 0.005 0.055" rgba="0.45 0.27 0.13 1" group="2" mass="0.3" friction="1 0.01 0.001" condim="3"/>
      <geom name="rack_right" type="box" pos="0 -0.095 0.055" size="0.1 0.005 0.055" rgba="0.45 0.27 0.13 1" group="2" mass="0.3" friction="1 0.01 0.001" condim="3"/>
      <geom name="rack_bottom" type="box" pos="0 0 0.005" size="0.1 0.09 0.005" rgba="0.45 0.27 0.13 1" group="2" mass="0.3" friction="1 0.01 0.001" condim="3"/>
      <geom name="rack_back" type="box" pos="0.095 0 0.06" size="0.005 0.09 0.05" rgba="0.45 0.27 0.13 1" group="3" mass="0.2" friction="1 0.01 0.001" condim="3"/>
      <geom name="rack_shelf" type="box" pos="-0.005 0 0.06" size="0.095 0.09 0.004" rgba="0.45 0.27 0.13 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="hole_00" type="cylinder" pos="-0.1005 -0.06 0.033" quat="0.7071 0 0.7071 0" size="0.022 0.0005" rgba="0.18 0.1 0.05 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="hole_10" type="cylinder" pos="-0.1005 -0.06 0.087" quat="0.7071 0 0.7071 0" size="0.022 0.0005" rgba="0.18 0.1 0.05 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="hole_01" type="cylinder" pos="-0.1005 0 0.033" quat="0.7071 0 0.7071 0" size="0.022 0.0005" rgba="0.18 0.1 0.05 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="hole_11" type="cylinder" pos="-0.1005 0 0.087" quat="0.7071 0 0.7071 0" size="0.022 0.0005" rgba="0.18 0.1 0.05 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="hole_02" type="cylinder" pos="-0.1005 0.06 0.033" quat="0.7071 0 0.7071 0" size="0.022 0.0005" rgba="0.18 0.1 0.05 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="hole_12" type="cylinder" pos="-0.1005 0.06 0.087" quat="0.7071 0 0.7071 0" size="0.022 0.0005" rgba="0.18 0.1 0.05 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="slat_0" type="box" pos="-0.1003 -0.03 0.06" size="0.0003 0.003 0.05" rgba="0.55 0.35 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="slat_1" type="box" pos="-0.1003 0.03 0.06" size="0.0003 0.003 0.05" rgba="0.55 0.35 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
    </body>
  </worldbody>
</mujoco>
