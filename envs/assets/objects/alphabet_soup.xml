<mujoco model="alphabet_soup">
  <worldbody>
    <body name="alphabet_soup" pos="0 0 0">
      <geom name="body" type="box" size="0.03 0.03 0.0475" pos="0 0 0.0475" quat="1 0 0 0" group="3" rgba="0.78 0.1 0.12 1" mass="0.15" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="can" type="cylinder" size="0.03 0.0475" pos="0 0 0.0475" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.78 0.1 0.12 1"/>
      <geom name="band0" type="cylinder" size="0.0304 0.0205" pos="0 0 0.0245" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.96 0.95 0.92 1"/>
      <geom name="band1" type="cylinder" size="0.0304 0.0025" pos="0 0 0.0475" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.85 0.7 0.2 1"/>
      <geom name="lid" type="cylinder" size="0.028 0.00175" pos="0 0 0.09375" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.7 0.7 0.72 1"/>
      <geom name="rim_bottom" type="cylinder" size="0.0306 0.002" pos="0 0 0.002" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.7 0.7 0.72 1"/>
    </body>
  </worldbody>
</mujoco>
