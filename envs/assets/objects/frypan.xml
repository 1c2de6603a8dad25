<mujoco model="frypan">
  <worldbody>
    <body name="frypan" pos="0 0 0">
      <geom name="base" type="box" size="0.053 0.053 0.004" pos="0 0 0.004" quat="1 0 0 0" group="3" rgba="0.16 0.16 0.17 1" mass="0.12" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall0" type="box" size="0.004 0.031066 0.014" pos="0.071 0 0.018" quat="1 0 0 0" group="2" rgba="0.16 0.16 0.17 1" mass="0.02" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall1" type="box" size="0.004 0.031066 0.014" pos="0.0502046 0.0502046 0.018" quat="0.92388 0 0 0.382683" group="1" contype="0" conaffinity="0" rgba="0.16 0.16 0.17 1" mass="0"/>
      <geom name="wall2" type="box" size="0.004 0.031066 0.014" pos="0 0.071 0.018" quat="0.707107 0 0 0.707107" group="2" rgba="0.16 0.16 0.17 1" mass="0.02" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall3" type="box" size="0.004 0.031066 0.014" pos="-0.0502046 0.0502046 0.018" quat="0.382683 0 0 0.92388" group="1" contype="0" conaffinity="0" rgba="0.16 0.16 0.17 1" mass="0"/>
      <geom name="wall4" type="box" size="0.004 0.031066 0.014" pos="-0.071 0 0.018" quat="0 0 0 1" group="2" rgba="0.16 0.16 0.17 1" mass="0.02" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall5" type="box" size="0.004 0.031066 0.014" pos="-0.0502046 -0.0502046 0.018" quat="-0.382683 0 0 0.92388" group="1" contype="0" conaffinity="0" rgba="0.16 0.16 0.17 1" mass="0"/>
      <geom name="wall6" type="box" size="0.004 0.031066 0.014" pos="0 -0.071 0.018" quat="-0.707107 0 0 0.707107" group="2" rgba="0.16 0.16 0.17 1" mass="0.02" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall7" type="box" size="0.004 0.031066 0.014" pos="0.0502046 -0.0502046 0.018" quat="-0.92388 0 0 0.382683" group="1" contype="0" conaffinity="0" rgba="0.16 0.16 0.17 1" mass="0"/>
      <geom name="handle" type="box" size="0.0575 0.011 0.006" pos="0.1325 0 0.025" quat="1 0 0 0" group="2" rgba="0.08 0.06 0.05 1" mass="0.05" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="bottom" type="cylinder" size="0.072 0.004" pos="0 0 0.004" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.16 0.16 0.17 1"/>
      <geom name="cooking_surface" type="cylinder" size="0.067 0.00425" pos="0 0 0.00425" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.22 0.22 0.23 1"/>
      <geom name="rivet" type="box" size="0.006 0.014 0.009" pos="0.078 0 0.025" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.6 0.6 0.62 1"/>
    </body>
  </worldbody>
</mujoco>
