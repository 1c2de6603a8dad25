<mujoco model="cookie_box">
  <worldbody>
    <body name="cookie_box" pos="0 0 0">
      <geom name="box" type="box" size="0.045 0.03 0.0175" pos="0 0 0.0175" quat="1 0 0 0" group="2" rgba="0.85 0.62 0.3 1" mass="0.1" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="band" type="box" size="0.0452 0.0302 0.008" pos="0 0 0.0175" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.75 0.12 0.12 1"/>
      <geom name="label" type="box" size="0.03 0.018 0.0003" pos="0 0 0.0352" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.95 0.9 0.8 1"/>
    </body>
  </worldbody>
</mujoco>
