<mujoco model="salad_dressing">
  <worldbody>
    <body name="salad_dressing" pos="0 0 0">
      <geom name="body" type="box" size="0.025 0.025 0.055" pos="0 0 0.055" quat="1 0 0 0" group="3" rgba="0.93 0.86 0.55 1" mass="0.162" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="neck" type="box" size="0.01 0.01 0.02" pos="0 0 0.13" quat="1 0 0 0" group="3" rgba="0.1 0.45 0.15 1" mass="0.018" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="bottle" type="cylinder" size="0.025 0.045" pos="0 0 0.045" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.93 0.86 0.55 1"/>
      <geom name="shoulder" type="ellipsoid" size="0.025 0.025 0.024" pos="0 0 0.09" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.93 0.86 0.55 1"/>
      <geom name="neck_v" type="cylinder" size="0.008 0.013" pos="0 0 0.119" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.93 0.86 0.55 1"/>
      <geom name="cap" type="cylinder" size="0.01 0.009" pos="0 0 0.141" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.1 0.45 0.15 1"/>
      <geom name="band0" type="cylinder" size="0.0255 0.025" pos="0 0 0.055" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.15 0.5 0.2 1"/>
      <geom name="band1" type="cylinder" size="0.0255 0.005" pos="0 0 0.055" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.98 0.98 0.95 1"/>
    </body>
  </worldbody>
</mujoco>
