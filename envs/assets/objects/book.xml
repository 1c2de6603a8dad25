<mujoco model="book">
  <worldbody>
    <body name="book" pos="0 0 0">
      <geom name="book" type="box" size="0.055 0.0325 0.0125" pos="0 0 0.0125" quat="1 0 0 0" group="3" rgba="0.15 0.3 0.62 1" mass="0.12" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="cover_top" type="box" size="0.055 0.0325 0.0015" pos="0 0 0.0235" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.15 0.3 0.62 1"/>
      <geom name="cover_bottom" type="box" size="0.055 0.0325 0.0015" pos="0 0 0.0015" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.15 0.3 0.62 1"/>
      <geom name="spine" type="box" size="0.055 0.0015 0.0125" pos="0 -0.031 0.0125" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.15 0.3 0.62 1"/>
      <geom name="pages" type="box" size="0.0535 0.0305 0.0105" pos="0 0.0005 0.0125" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.96 0.94 0.86 1"/>
      <geom name="title" type="box" size="0.035 0.004 0.0001" pos="0 0 0.02505" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.9 0.8 0.3 1"/>
    </body>
  </worldbody>
</mujoco>
