<mujoco model="akita_black_bowl">
  <worldbody>
    <body name="akita_black_bowl" pos="0 0 0">
      <geom name="base" type="box" size="0.038 0.038 0.004" pos="0 0 0.004" quat="1 0 0 0" group="2" rgba="0.07 0.07 0.08 1" mass="0.03" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall0" type="box" size="0.005 0.0227817 0.0205" pos="0.05 0 0.0245" quat="1 0 0 0" group="2" rgba="0.07 0.07 0.08 1" mass="0.0175" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall1" type="box" size="0.005 0.0227817 0.0205" pos="0.0353553 0.0353553 0.0245" quat="0.92388 0 0 0.382683" group="1" contype="0" conaffinity="0" rgba="0.07 0.07 0.08 1" mass="0"/>
      <geom name="wall2" type="box" size="0.005 0.0227817 0.0205" pos="0 0.05 0.0245" quat="0.707107 0 0 0.707107" group="2" rgba="0.07 0.07 0.08 1" mass="0.0175" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall3" type="box" size="0.005 0.0227817 0.0205" pos="-0.0353553 0.0353553 0.0245" quat="0.382683 0 0 0.92388" group="1" contype="0" conaffinity="0" rgba="0.07 0.07 0.08 1" mass="0"/>
      <geom name="wall4" type="box" size="0.005 0.0227817 0.0205" pos="-0.05 0 0.0245" quat="0 0 0 1" group="2" rgba="0.07 0.07 0.08 1" mass="0.0175" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall5" type="box" size="0.005 0.0227817 0.0205" pos="-0.0353553 -0.0353553 0.0245" quat="-0.382683 0 0 0.92388" group="1" contype="0" conaffinity="0" rgba="0.07 0.07 0.08 1" mass="0"/>
      <geom name="wall6" type="box" size="0.005 0.0227817 0.0205" pos="0 -0.05 0.0245" quat="-0.707107 0 0 0.707107" group="2" rgba="0.07 0.07 0.08 1" mass="0.0175" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall7" type="box" size="0.005 0.0227817 0.0205" pos="0.0353553 -0.0353553 0.0245" quat="-0.92388 0 0 0.382683" group="1" contype="0" conaffinity="0" rgba="0.07 0.07 0.08 1" mass="0"/>
      <geom name="foot" type="cylinder" size="0.045 0.004" pos="0 0 0.004" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.05 0.05 0.05 1"/>
      <geom name="inner_floor" type="cylinder" size="0.046 0.00425" pos="0 0 0.00425" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.12 0.12 0.13 1"/>
    </body>
  </worldbody>
</mujoco>
