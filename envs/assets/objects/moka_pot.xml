<mujoco model="moka_pot">
  <worldbody>
    <body name="moka_pot" pos="0 0 0">
      <geom name="body" type="box" size="0.03 0.03 0.0525" pos="0 0 0.0525" quat="1 0 0 0" group="3" rgba="0.72 0.73 0.76 1" mass="0.13" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="knob" type="sphere" size="0.007" pos="0 0 0.113" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.05 0.05 0.05 1"/>
      <geom name="handle" type="box" size="0.005 0.013 0.02" pos="0 0.041 0.075" quat="1 0 0 0" group="2" rgba="0.05 0.05 0.05 1" mass="0.02" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="boiler" type="cylinder" size="0.03 0.0225" pos="0 0 0.0225" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.72 0.73 0.76 1"/>
      <geom name="waist" type="cylinder" size="0.025 0.0035" pos="0 0 0.0485" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.6 0.6 0.63 1"/>
      <geom name="collector" type="cylinder" size="0.029 0.024" pos="0 0 0.076" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.72 0.73 0.76 1"/>
      <geom name="lid" type="cylinder" size="0.027 0.003" pos="0 0 0.103" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.8 0.8 0.83 1"/>
      <geom name="spout" type="box" size="0.006 0.006 0.005" pos="0 -0.031 0.096" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.72 0.73 0.76 1"/>
    </body>
  </worldbody>
</mujoco>
