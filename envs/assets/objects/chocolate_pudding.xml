<mujoco model="chocolate_pudding">
  <worldbody>
    <body name="chocolate_pudding" pos="0 0 0">
      <geom name="box" type="box" size="0.03 0.025 0.02" pos="0 0 0.02" quat="1 0 0 0" group="2" rgba="0.36 0.2 0.1 1" mass="0.08" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="band" type="box" size="0.0302 0.0252 0.007" pos="0 0 0.02" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.95 0.85 0.6 1"/>
      <geom name="label" type="box" size="0.02 0.015 0.0003" pos="0 0 0.0402" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.8 0.1 0.1 1"/>
    </body>
  </worldbody>
</mujoco>
