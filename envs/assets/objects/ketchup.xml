<mujoco model="ketchup">
  <worldbody>
    <body name="ketchup" pos="0 0 0">
      <geom name="body" type="box" size="0.0275 0.0275 0.0575" pos="0 0 0.0575" quat="1 0 0 0" group="3" rgba="0.82 0.06 0.05 1" mass="0.18" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="neck" type="box" size="0.015 0.015 0.0125" pos="0 0 0.1275" quat="1 0 0 0" group="3" rgba="0.97 0.97 0.95 1" mass="0.02" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="bottle" type="cylinder" size="0.0275 0.0515" pos="0 0 0.0515" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.82 0.06 0.05 1"/>
      <geom name="shoulder" type="ellipsoid" size="0.0275 0.0275 0.016" pos="0 0 0.103" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.82 0.06 0.05 1"/>
      <geom name="neck_v" type="cylinder" size="0.013 0.0035" pos="0 0 0.1145" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.82 0.06 0.05 1"/>
      <geom name="cap" type="cylinder" size="0.015 0.011" pos="0 0 0.129" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.97 0.97 0.95 1"/>
      <geom name="band0" type="cylinder" size="0.028 0.0225" pos="0 0 0.0575" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.98 0.95 0.88 1"/>
      <geom name="band1" type="cylinder" size="0.028 0.0075" pos="0 0 0.0575" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.2 0.5 0.15 1"/>
    </body>
  </worldbody>
</mujoco>
