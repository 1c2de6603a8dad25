<mujoco model="orange_juice">
  <worldbody>
    <body name="orange_juice" pos="0 0 0">
      <geom name="body" type="box" size="0.029 0.029 0.0625" pos="0 0 0.0625" quat="1 0 0 0" group="2" rgba="0.98 0.55 0.05 1" mass="0.13" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="cap" type="sphere" size="0.0085" pos="0 0 0.1335" quat="1 0 0 0" group="2" rgba="0.2 0.6 0.2 1" mass="0.005" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="cap_v" type="cylinder" size="0.009 0.0065" pos="0 0 0.1315" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.2 0.6 0.2 1"/>
      <geom name="band" type="box" size="0.0292 0.0292 0.02" pos="0 0 0.07" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.98 0.85 0.2 1"/>
      <geom name="leaf" type="box" size="0.0003 0.01 0.006" pos="-0.0295 0 0.1" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.2 0.6 0.2 1"/>
    </body>
  </worldbody>
</mujoco>
