<mujoco model="white_mug">
  <worldbody>
    <body name="white_mug" pos="0 0 0">
      <geom name="body" type="box" size="0.03 0.03 0.04" pos="0 0 0.04" quat="1 0 0 0" group="3" rgba="0.97 0.97 0.97 1" mass="0.14" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="handle" type="box" size="0.005 0.013 0.0224" pos="0 0.041 0.044" quat="1 0 0 0" group="3" rgba="0.97 0.97 0.97 1" mass="0.02" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="cup" type="cylinder" size="0.03 0.04" pos="0 0 0.04" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.97 0.97 0.97 1"/>
      <geom name="coffee" type="cylinder" size="0.026 0.0032" pos="0 0 0.0772" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.25 0.15 0.08 1"/>
      <geom name="handle_top" type="box" size="0.0045 0.013 0.004" pos="0 0.041 0.0624" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.97 0.97 0.97 1"/>
      <geom name="handle_bottom" type="box" size="0.0045 0.013 0.004" pos="0 0.041 0.0256" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.97 0.97 0.97 1"/>
      <geom name="handle_grip" type="box" size="0.0045 0.004 0.0224" pos="0 0.05 0.044" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.97 0.97 0.97 1"/>
    </body>
  </worldbody>
</mujoco>
