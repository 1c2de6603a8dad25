<!-- microwave: open cavity (floor/top/back/left + control block on -y), door hinged at its +y edge (negative qpos swings it open toward -x). -->
<mujoco model="microwave">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="microwave" pos="0 0 0">
      <geom name="cavity_floor" type="box" pos="0.01 0.05 0.015" size="0.14 0.15 0.015" rgba="0.82 0.82 0.84 1" group="2" mass="2" friction="1 0.01 0.001" condim="3"/>
      <geom name="cavity_top" type="box" pos="0.01 0.05 0.27" size="0.14 0.15 0.01" rgba="0.82 0.82 0.84 1" group="2" mass="1.5" friction="1 0.01 0.001" condim="3"/>
      <geom name="cavity_back" type="box" pos="0.145 0.045 0.145" size="0.005 0.145 0.115" rgba="0.82 0.82 0.84 1" group="2" mass="1" friction="1 0.01 0.001" condim="3"/>
      <geom name="cavity_left" type="box" pos="0.005 0.195 0.145" size="0.135 0.005 0.115" rgba="0.82 0.82 0.84 1" group="2" mass="1" friction="1 0.01 0.001" condim="3"/>
      <geom name="control_block" type="box" pos="0.005 -0.15 0.14" size="0.145 0.05 0.14" rgba="0.82 0.82 0.84 1" group="2" mass="2" friction="1 0.01 0.001" condim="3"/>
      <geom name="cavity_lining" type="box" pos="0.1398 0.045 0.145" size="0.0003 0.145 0.115" rgba="0.55 0.55 0.5 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="control_panel" type="box" pos="-0.1403 -0.15 0.14" size="0.0003 0.04 0.12" rgba="0.15 0.15 0.17 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="control_display" type="box" pos="-0.1408 -0.15 0.2175" size="0.0002 0.03 0.0175" rgba="0.1 0.5 0.3 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="button_0" type="box" pos="-0.1409 -0.15 0.06" size="0.0003 0.02 0.012" rgba="0.6 0.6 0.62 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="button_1" type="box" pos="-0.1409 -0.15 0.1" size="0.0003 0.02 0.012" rgba="0.6 0.6 0.62 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="button_2" type="box" pos="-0.1409 -0.15 0.14" size="0.0003 0.02 0.012" rgba="0.6 0.6 0.62 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <body name="door" pos="-0.13 0.2 0">
        <joint name="door" type="hinge" pos="0 0 0" axis="0 0 1" limited="true" range="-2.0 0.01" damping="0.5" armature="0.01" frictionloss="0" stiffness="0"/>
        <geom name="door_panel" type="box" pos="-0.01 -0.149 0.14" size="0.01 0.149 0.135" rgba="0.82 0.82 0.84 1" group="2" mass="0.5" friction="1 0.01 0.001" condim="3"/>
        <geom name="door_window" type="box" pos="-0.0203 -0.145 0.14" size="0.0003 0.105 0.09" rgba="0.08 0.1 0.12 1" group="1" contype="0" conaffinity="0" mass="0"/>
        <geom name="door_handle" type="box" pos="-0.0203 -0.2775 0.14" size="0.0003 0.0075 0.08" rgba="0.1 0.1 0.12 1" group="1" contype="0" conaffinity="0" mass="0"/>
        <site name="door_edge" type="sphere" pos="-0.02 -0.293 0.14" size="0.005" rgba="1 0 0 0.5" group="5"/>
      </body>
    </body>
  </worldbody>
</mujoco>
