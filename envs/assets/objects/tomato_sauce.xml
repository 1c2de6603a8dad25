<mujoco model="tomato_sauce">
  <worldbody>
    <body name="tomato_sauce" pos="0 0 0">
      <geom name="body" type="box" size="0.031 0.031 0.041" pos="0 0 0.041" quat="1 0 0 0" group="3" rgba="0.9 0.32 0.08 1" mass="0.14" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="can" type="cylinder" size="0.031 0.041" pos="0 0 0.041" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.9 0.32 0.08 1"/>
      <geom name="band0" type="cylinder" size="0.0314 0.02" pos="0 0 0.04" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.2 0.55 0.15 1"/>
      <geom name="band1" type="cylinder" size="0.0314 0.004" pos="0 0 0.04" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.98 0.85 0.2 1"/>
      <geom name="lid" type="cylinder" size="0.029 0.00175" pos="0 0 0.08075" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.7 0.7 0.72 1"/>
      <geom name="rim_bottom" type="cylinder" size="0.0316 0.002" pos="0 0 0.002" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.7 0.7 0.72 1"/>
    </body>
  </worldbody>
</mujoco>
