<mujoco model="wine_bottle">
  <worldbody>
    <body name="wine_bottle" pos="0 0 0">
      <geom name="body" type="box" size="0.03 0.03 0.07" pos="0 0 0.07" quat="1 0 0 0" group="3" rgba="0.08 0.28 0.12 1" mass="0.27" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="neck" type="box" size="0.013 0.013 0.04" pos="0 0 0.18" quat="1 0 0 0" group="3" rgba="0.08 0.28 0.12 1" mass="0.03" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="glass" type="cylinder" size="0.03 0.07" pos="0 0 0.07" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.08 0.28 0.12 1"/>
      <geom name="shoulder" type="ellipsoid" size="0.03 0.03 0.025" pos="0 0 0.14" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.08 0.28 0.12 1"/>
      <geom name="neck_glass" type="cylinder" size="0.012 0.0275" pos="0 0 0.1775" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.08 0.28 0.12 1"/>
      <geom name="foil" type="cylinder" size="0.0135 0.0125" pos="0 0 0.2075" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.5 0.05 0.1 1"/>
      <geom name="label" type="cylinder" size="0.0305 0.03" pos="0 0 0.07" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.93 0.88 0.72 1"/>
      <geom name="label_stripe" type="cylinder" size="0.031 0.005" pos="0 0 0.065" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.55 0.1 0.12 1"/>
    </body>
  </worldbody>
</mujoco>
