<mujoco model="bbq_sauce">
  <worldbody>
    <body name="bbq_sauce" pos="0 0 0">
      <geom name="body" type="box" size="0.0275 0.0275 0.05" pos="0 0 0.05" quat="1 0 0 0" group="3" rgba="0.33 0.15 0.06 1" mass="0.18" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="neck" type="box" size="0.012 0.012 0.015" pos="0 0 0.115" quat="1 0 0 0" group="3" rgba="0.05 0.05 0.05 1" mass="0.02" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="bottle" type="cylinder" size="0.0275 0.0425" pos="0 0 0.0425" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.33 0.15 0.06 1"/>
      <geom name="shoulder" type="ellipsoid" size="0.0275 0.0275 0.019" pos="0 0 0.085" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.33 0.15 0.06 1"/>
      <geom name="neck_v" type="cylinder" size="0.01 0.009" pos="0 0 0.105" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.33 0.15 0.06 1"/>
      <geom name="cap" type="cylinder" size="0.012 0.008" pos="0 0 0.122" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.05 0.05 0.05 1"/>
      <geom name="band0" type="cylinder" size="0.028 0.0225" pos="0 0 0.0525" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.95 0.7 0.2 1"/>
      <geom name="band1" type="cylinder" size="0.028 0.0075" pos="0 0 0.0525" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.1 0.1 0.1 1"/>
    </body>
  </worldbody>
</mujoco>
