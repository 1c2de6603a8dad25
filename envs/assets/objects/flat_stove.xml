<!-- flat_stove: one collision slab, visual burner near the back, a knob body (vertical hinge, on = positive qpos) near the front-right corner with a fin pointing -x at qpos 0. -->
<mujoco model="flat_stove">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="flat_stove" pos="0 0 0">
      <geom name="stove_top" type="box" pos="0 0 0.02" size="0.1 0.125 0.02" rgba="0.12 0.12 0.13 1" group="2" mass="2" friction="1 0.01 0.001" condim="3"/>
      <geom name="burner_ring" type="cylinder" pos="0.03 0 0.0405" quat="1 0 0 0" size="0.06 0.0006" rgba="0.45 0.1 0.06 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="burner_mid" type="cylinder" pos="0.03 0 0.0408" quat="1 0 0 0" size="0.045 0.0006" rgba="0.22 0.22 0.24 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="burner_coil" type="cylinder" pos="0.03 0 0.0411" quat="1 0 0 0" size="0.03 0.0006" rgba="0.55 0.15 0.08 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="burner_cap" type="cylinder" pos="0.03 0 0.0414" quat="1 0 0 0" size="0.012 0.0006" rgba="0.3 0.3 0.32 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="control_strip" type="box" pos="-0.07 0 0.0402" size="0.03 0.125 0.0002" rgba="0.25 0.25 0.27 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <body name="knob" pos="-0.068 -0.085 0.04">
        <joint name="knob" type="hinge" pos="0 0 0" axis="0 0 1" limited="true" range="0 1.57" damping="0.1" armature="0.001" frictionloss="0.005" stiffness="0"/>
        <geom name="knob_hub" type="box" pos="0 0 0.017" size="0.01 0.01 0.015" rgba="0.7 0.7 0.72 1" group="3" mass="0.012" friction="1 0.01 0.001" condim="3"/>
        <geom name="knob_visual" type="cylinder" pos="0 0 0.017" quat="1 0 0 0" size="0.014 0.015" rgba="0.75 0.75 0.78 1" group="1" contype="0" conaffinity="0" mass="0"/>
        <geom name="knob_fin" type="box" pos="-0.019 0 0.019" size="0.013 0.004 0.011" rgba="0.85 0.15 0.1 1" group="2" mass="0.008" friction="1 0.01 0.001" condim="3"/>
        <site name="knob_fin" type="sphere" pos="-0.032 0 0.019" size="0.005" rgba="1 0 0 0.5" group="5"/>
      </body>
    </body>
  </worldbody>
</mujoco>
