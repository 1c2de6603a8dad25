<!-- desk_caddy: two compartments (back = +x, front = -x) split by a divider wall. -->
<mujoco model="desk_caddy">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="desk_caddy" pos="0 0 0">
      <geom name="back_floor" type="box" pos="0.055 0 0.004" size="0.055 0.125 0.004" rgba="0.22 0.3 0.42 1" group="2" mass="0.1" friction="1 0.01 0.001" condim="3"/>
      <geom name="front_floor" type="box" pos="-0.055 0 0.004" size="0.055 0.125 0.004" rgba="0.22 0.3 0.42 1" group="2" mass="0.1" friction="1 0.01 0.001" condim="3"/>
      <geom name="caddy_front" type="box" pos="-0.106 0 0.034" size="0.004 0.125 0.026" rgba="0.22 0.3 0.42 1" group="2" mass="0.05" friction="1 0.01 0.001" condim="3"/>
      <geom name="caddy_back" type="box" pos="0.106 0 0.034" size="0.004 0.125 0.026" rgba="0.22 0.3 0.42 1" group="2" mass="0.05" friction="1 0.01 0.001" condim="3"/>
      <geom name="caddy_left" type="box" pos="0 0.121 0.034" size="0.102 0.004 0.026" rgba="0.22 0.3 0.42 1" group="2" mass="0.05" friction="1 0.01 0.001" condim="3"/>
      <geom name="caddy_right" type="box" pos="0 -0.121 0.034" size="0.102 0.004 0.026" rgba="0.22 0.3 0.42 1" group="2" mass="0.05" friction="1 0.01 0.001" condim="3"/>
      <geom name="caddy_divider" type="box" pos="0 0 0.034" size="0.004 0.117 0.026" rgba="0.22 0.3 0.42 1" group="2" mass="0.04" friction="1 0.01 0.001" condim="3"/>
      <geom name="rim_front" type="box" pos="-0.1104 0 0.058" size="0.0004 0.125 0.002" rgba="0.8 0.8 0.82 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="label" type="box" pos="-0.1104 0 0.03" size="0.0004 0.03 0.01" rgba="0.9 0.85 0.6 1" group="1" contype="0" conaffinity="0" mass="0"/>
    </body>
  </worldbody>
</mujoco>
