<mujoco model="cream_cheese">
  <worldbody>
    <body name="cream_cheese" pos="0 0 0">
      <geom name="box" type="box" size="0.035 0.025 0.015" pos="0 0 0.015" quat="1 0 0 0" group="2" rgba="0.78 0.8 0.84 1" mass="0.06" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="band" type="box" size="0.0352 0.0252 0.006" pos="0 0 0.015" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.1 0.25 0.65 1"/>
      <geom name="logo" type="box" size="0.02 0.012 0.0003" pos="0 0 0.0302" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.1 0.25 0.65 1"/>
    </body>
  </worldbody>
</mujoco>
