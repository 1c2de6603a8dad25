<!-- basket: floor + four walls (boxes); visual weave strips. -->
<mujoco model="basket">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="basket" pos="0 0 0">
      <geom name="basket_floor" type="box" pos="0 0 0.005" size="0.12 0.1 0.005" rgba="0.72 0.55 0.3 1" group="2" mass="0.15" friction="1 0.01 0.001" condim="3"/>
      <geom name="basket_front" type="box" pos="-0.116 0 0.04" size="0.004 0.1 0.03" rgba="0.72 0.55 0.3 1" group="2" mass="0.05" friction="1 0.01 0.001" condim="3"/>
      <geom name="basket_back" type="box" pos="0.116 0 0.04" size="0.004 0.1 0.03" rgba="0.72 0.55 0.3 1" group="2" mass="0.05" friction="1 0.01 0.001" condim="3"/>
      <geom name="basket_left" type="box" pos="0 0.096 0.04" size="0.112 0.004 0.03" rgba="0.72 0.55 0.3 1" group="2" mass="0.05" friction="1 0.01 0.001" condim="3"/>
      <geom name="basket_right" type="box" pos="0 -0.096 0.04" size="0.112 0.004 0.03" rgba="0.72 0.55 0.3 1" group="2" mass="0.05" friction="1 0.01 0.001" condim="3"/>
      <geom name="weave_front_0" type="box" pos="-0.1204 0 0.014" size="0.0004 0.1 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="weave_back_0" type="box" pos="0.1204 0 0.014" size="0.0004 0.1 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="weave_left_0" type="box" pos="0 0.1004 0.014" size="0.12 0.0004 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="weave_right_0" type="box" pos="0 -0.1004 0.014" size="0.12 0.0004 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="weave_front_1" type="box" pos="-0.1204 0 0.028" size="0.0004 0.1 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="weave_back_1" type="box" pos="0.1204 0 0.028" size="0.0004 0.1 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="weave_left_1" type="box" pos="0 0.1004 0.028" size="0.12 0.0004 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="weave_right_1" type="box" pos="0 -0.1004 0.028" size="0.12 0.0004 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="weave_front_2" type="box" pos="-0.1204 0 0.042" size="0.0004 0.1 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="weave_back_2" type="box" pos="0.1204 0 0.042" size="0.0004 0.1 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="weave_left_2" type="box" pos="0 0.1004 0.042" size="0.12 0.0004 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="weave_right_2" type="box" pos="0 -0.1004 0.042" size="0.12 0.0004 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="weave_front_3" type="box" pos="-0.1204 0 0.056" size="0.0004 0.1 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="weave_back_3" type="box" pos="0.1204 0 0.056" size="0.0004 0.1 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="weave_left_3" type="box" pos="0 0.1004 0.056" size="0.12 0.0004 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="weave_right_3" type="box" pos="0 -0.1004 0.056" size="0.12 0.0004 0.005" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="rim_front" type="box" pos="-0.1164 0 0.0684" size="0.0044 0.1008 0.0024" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="rim_back" type="box" pos="0.1164 0 0.0684" size="0.0044 0.1008 0.0024" rgba="0.55 0.38 0.18 1" group="1" contype="0" conaffinity="0" mass="0"/>
    </body>
  </worldbody>
</mujoco>
