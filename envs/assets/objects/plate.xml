<mujoco model="plate">
  <worldbody>
    <body name="plate" pos="0 0 0">
      <geom name="base" type="box" size="0.062 0.062 0.003" pos="0 0 0.003" quat="1 0 0 0" group="3" rgba="0.95 0.93 0.86 1" mass="0.1" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall0" type="box" size="0.005 0.0372792 0.006" pos="0.085 0 0.01" quat="1 0 0 0" group="2" rgba="0.95 0.93 0.86 1" mass="0.0125" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall1" type="box" size="0.005 0.0372792 0.006" pos="0.0601041 0.0601041 0.01" quat="0.92388 0 0 0.382683" group="1" contype="0" conaffinity="0" rgba="0.95 0.93 0.86 1" mass="0"/>
      <geom name="wall2" type="box" size="0.005 0.0372792 0.006" pos="0 0.085 0.01" quat="0.707107 0 0 0.707107" group="2" rgba="0.95 0.93 0.86 1" mass="0.0125" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall3" type="box" size="0.005 0.0372792 0.006" pos="-0.0601041 0.0601041 0.01" quat="0.382683 0 0 0.92388" group="1" contype="0" conaffinity="0" rgba="0.95 0.93 0.86 1" mass="0"/>
      <geom name="wall4" type="box" size="0.005 0.0372792 0.006" pos="-0.085 0 0.01" quat="0 0 0 1" group="2" rgba="0.95 0.93 0.86 1" mass="0.0125" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall5" type="box" size="0.005 0.0372792 0.006" pos="-0.0601041 -0.0601041 0.01" quat="-0.382683 0 0 0.92388" group="1" contype="0" conaffinity="0" rgba="0.95 0.93 0.86 1" mass="0"/>
      <geom name="wall6" type="box" size="0.005 0.0372792 0.006" pos="0 -0.085 0.01" quat="-0.707107 0 0 0.707107" group="2" rgba="0.95 0.93 0.86 1" mass="0.0125" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall7" type="box" size="0.005 0.0372792 0.006" pos="0.0601041 -0.0601041 0.01" quat="-0.92388 0 0 0.382683" group="1" contype="0" conaffinity="0" rgba="0.95 0.93 0.86 1" mass="0"/>
      <geom name="disc" type="cylinder" size="0.086 0.003" pos="0 0 0.003" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.95 0.93 0.86 1"/>
      <geom name="center" type="cylinder" size="0.06 0.00325" pos="0 0 0.00325" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.98 0.97 0.92 1"/>
    </body>
  </worldbody>
</mujoco>
