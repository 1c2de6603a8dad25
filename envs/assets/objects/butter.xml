<mujoco model="butter">
  <worldbody>
    <body name="butter" pos="0 0 0">
      <geom name="box" type="box" size="0.04 0.02 0.015" pos="0 0 0.015" quat="1 0 0 0" group="2" rgba="0.98 0.87 0.35 1" mass="0.1" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="band" type="box" size="0.0402 0.0202 0.005" pos="0 0 0.015" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.15 0.3 0.7 1"/>
      <geom name="end_left" type="box" size="0.0003 0.0202 0.0152" pos="-0.0401 0 0.015" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.97 0.97 0.94 1"/>
      <geom name="end_right" type="box" size="0.0003 0.0202 0.0152" pos="0.0401 0 0.015" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.97 0.97 0.94 1"/>
    </body>
  </worldbody>
</mujoco>
