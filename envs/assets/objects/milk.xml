<mujoco model="milk">
  <worldbody>
    <body name="milk" pos="0 0 0">
      <geom name="body" type="box" size="0.0275 0.0275 0.055" pos="0 0 0.055" quat="1 0 0 0" group="2" rgba="0.96 0.96 0.96 1" mass="0.12" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="gable" type="box" size="0.0275 0.004 0.0125" pos="0 0 0.1225" quat="1 0 0 0" group="3" rgba="0.96 0.96 0.96 1" mass="0.01" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="roof_pos" type="box" size="0.0275 0.0151038 0.0008" pos="0 0.01375 0.11625" quat="0.977335 0.2117 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.96 0.96 0.96 1"/>
      <geom name="roof_neg" type="box" size="0.0275 0.0151038 0.0008" pos="0 -0.01375 0.11625" quat="0.977335 -0.2117 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.96 0.96 0.96 1"/>
      <geom name="ridge" type="box" size="0.0275 0.0035 0.0045" pos="0 0 0.1305" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.96 0.96 0.96 1"/>
      <geom name="band" type="box" size="0.0277 0.0277 0.022" pos="0 0 0.055" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.15 0.35 0.8 1"/>
      <geom name="cow" type="box" size="0.0003 0.012 0.01" pos="-0.0279 0 0.06" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.1 0.1 0.1 1"/>
    </body>
  </worldbody>
</mujoco>
