<mujoco model="ramekin">
  <worldbody>
    <body name="ramekin" pos="0 0 0">
      <geom name="base" type="box" size="0.027 0.027 0.003" pos="0 0 0.003" quat="1 0 0 0" group="2" rgba="0.78 0.42 0.26 1" mass="0.03" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall0" type="box" size="0.004 0.0165685 0.018" pos="0.036 0 0.022" quat="1 0 0 0" group="2" rgba="0.78 0.42 0.26 1" mass="0.0125" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall1" type="box" size="0.004 0.0165685 0.018" pos="0.0254558 0.0254558 0.022" quat="0.92388 0 0 0.382683" group="1" contype="0" conaffinity="0" rgba="0.78 0.42 0.26 1" mass="0"/>
      <geom name="wall2" type="box" size="0.004 0.0165685 0.018" pos="0 0.036 0.022" quat="0.707107 0 0 0.707107" group="2" rgba="0.78 0.42 0.26 1" mass="0.0125" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall3" type="box" size="0.004 0.0165685 0.018" pos="-0.0254558 0.0254558 0.022" quat="0.382683 0 0 0.92388" group="1" contype="0" conaffinity="0" rgba="0.78 0.42 0.26 1" mass="0"/>
      <geom name="wall4" type="box" size="0.004 0.0165685 0.018" pos="-0.036 0 0.022" quat="0 0 0 1" group="2" rgba="0.78 0.42 0.26 1" mass="0.0125" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall5" type="box" size="0.004 0.0165685 0.018" pos="-0.0254558 -0.0254558 0.022" quat="-0.382683 0 0 0.92388" group="1" contype="0" conaffinity="0" rgba="0.78 0.42 0.26 1" mass="0"/>
      <geom name="wall6" type="box" size="0.004 0.0165685 0.018" pos="0 -0.036 0.022" quat="-0.707107 0 0 0.707107" group="2" rgba="0.78 0.42 0.26 1" mass="0.0125" friction="1.5 0.01 0.001" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <geom name="wall7" type="box" size="0.004 0.0165685 0.018" pos="0.0254558 -0.0254558 0.022" quat="-0.92388 0 0 0.382683" group="1" contype="0" conaffinity="0" rgba="0.78 0.42 0.26 1" mass="0"/>
      <geom name="foot" type="cylinder" size="0.034 0.003" pos="0 0 0.003" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.78 0.42 0.26 1"/>
      <geom name="inner_floor" type="cylinder" size="0.033 0.00325" pos="0 0 0.00325" quat="1 0 0 0" group="1" contype="0" conaffinity="0" mass="0" rgba="0.96 0.94 0.88 1"/>
    </body>
  </worldbody>
</mujoco>
