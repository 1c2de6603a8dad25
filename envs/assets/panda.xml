<!--
  Franka Emika Panda (arm + parallel-jaw hand), primitive-geometry model written
  for this repo.  Kinematics follow Franka's published modified (Craig) DH table:

      joint   a [m]     d [m]    alpha [rad]
        1     0         0.333    0
        2     0         0        -pi/2
        3     0         0.316     pi/2
        4     0.0825    0         pi/2
        5    -0.0825    0.384    -pi/2
        6     0         0         pi/2
        7     0.088     0         pi/2
      flange  0         0.107     0

  Each body i is placed in its parent with pos = (a, -sin(alpha) d, cos(alpha) d)
  and quat = RotX(alpha); the hinge turns about the body's own z axis.
  panda_hand sits on the flange, rotated by -pi/4 about the flange z axis.
  The fingers slide along the hand's +y / -y axis (0 = closed, 0.04 = open).

  Site "eef" = tool centre point: 0.1034 m along the hand's z axis, midway
  between the finger pads; its frame equals the hand frame (z = approach,
  y = finger opening axis).

  Conventions for merging into scenes (no <default> classes are used, so every
  attribute is explicit):
    visual geoms    group=1 contype=0 conaffinity=0 mass=0
    collision geoms group=3 contype=4 conaffinity=2 mass=0 (hand + fingers only)
  Inertia comes exclusively from the explicit <inertial> elements.

  Home pose (not stored as a keyframe; scenes add their own):
    qpos arm = [0, -0.161, 0, -2.4446, 0, 2.2268, pi/4], fingers = 0.04 (open)
  Stability note: the Euler integrator treats the actuators' velocity gain (kv)
  explicitly, so kv * timestep / (joint inertia) must stay well below 2.  With
  the link inertias alone (wrist ~0.005 kg m^2) that fails at timestep 0.005, so
  the arm joints carry a large reflected-rotor armature (1.0 on joints 1-4,
  0.5 on joints 5-7) instead of heavy joint damping (joint damping is passive and
  not bounded by forcerange, so it would cap the joint speeds); the fingers
  carry armature 0.1 and damping 20 for the same reason.
-->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>

  <worldbody>
    <body name="panda_link0" pos="0 0 0">
      <inertial pos="-0.041 0 0.05" mass="2.9" diaginertia="0.012 0.015 0.016"/>
      <geom name="panda_link0_vis_base" type="cylinder" pos="0 0 0.07" size="0.09 0.07" rgba="0.95 0.95 0.95 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="panda_link0_vis_back" type="box" pos="-0.09 0 0.045" size="0.05 0.07 0.045" rgba="0.95 0.95 0.95 1" group="1" contype="0" conaffinity="0" mass="0"/>
      <geom name="panda_link0_vis_ring" type="cylinder" pos="0 0 0.135" size="0.075 0.005" rgba="0.25 0.25 0.27 1" group="1" contype="0" conaffinity="0" mass="0"/>

      <body name="panda_link1" pos="0 0 0.333" quat="1 0 0 0">
        <inertial pos="0.003875 0.002081 -0.175" mass="4.970684" diaginertia="0.0304 0.0304 0.0089"/>
        <joint name="panda_joint1" type="hinge" pos="0 0 0" axis="0 0 1" range="-2.8973 2.8973" limited="true" armature="1.0" damping="1"/>
        <geom name="panda_link1_vis" type="cylinder" fromto="0 0 -0.195 0 0 -0.05" size="0.065" rgba="0.95 0.95 0.95 1" group="1" contype="0" conaffinity="0" mass="0"/>
        <geom name="panda_link1_vis_top" type="sphere" pos="0 0 -0.05" size="0.065" rgba="0.95 0.95 0.95 1" group="1" contype="0" conaffinity="0" mass="0"/>
        <geom name="panda_joint2_vis" type="cylinder" fromto="0 -0.068 0 0 0.068 0" size="0.062" rgba="0.25 0.25 0.27 1" group="1" contype="0" conaffinity="0" mass="0"/>

        <body name="panda_link2" pos="0 0 0" quat="0.7071067811865476 -0.7071067811865476 0 0">
          <inertial pos="-0.003141 -0.02872 0.003495" mass="0.646926" diaginertia="0.0027 0.0012 0.0027"/>
          <joint name="panda_joint2" type="hinge" pos="0 0 0" axis="0 0 1" range="-1.7628 1.7628" limited="true" armature="1.0" damping="1"/>
          <geom name="panda_link2_vis" type="capsule" fromto="0 -0.07 0 0 -0.23 0" size="0.06" rgba="0.95 0.95 0.95 1" group="1" contype="0" conaffinity="0" mass="0"/>

          <body name="panda_link3" pos="0 -0.316 0" quat="0.7071067811865476 0.7071067811865476 0 0">
            <inertial pos="0.027518 0.039252 -0.066502" mass="3.228604" diaginertia="0.025 0.025 0.008"/>
            <joint name="panda_joint3" type="hinge" pos="0 0 0" axis="0 0 1" range="-2.8973 2.8973" limited="true" armature="1.0" damping="1"/>
            <geom name="panda_link3_vis" type="cylinder" fromto="0 0 -0.11 0 0 0" size="0.06" rgba="0.95 0.95 0.95 1" group="1" contype="0" conaffinity="0" mass="0"/>
            <geom name="panda_link3_vis_elbow" type="capsule" fromto="0 0 0 0.0825 0 0" size="0.056" rgba="0.95 0.95 0.95 1" group="1" contype="0" conaffinity="0" mass="0"/>
            <geom name="panda_joint4_vis" type="cylinder" fromto="0.0825 -0.065 0 0.0825 0.065 0" size="0.058" rgba="0.25 0.25 0.27 1" group="1" contype="0" conaffinity="0" mass="0"/>

            <body name="panda_link4" pos="0.0825 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
              <inertial pos="-0.05317 0.104419 0.027454" mass="3.587895" diaginertia="0.03 0.009 0.03"/>
              <joint name="panda_joint4" type="hinge" pos="0 0 0" axis="0 0 1" range="-3.0718 -0.0698" limited="true" armature="1.0" damping="1"/>
              <geom name="panda_link4_vis" type="capsule" fromto="0 0.04 0 -0.0825 0.11 0" size="0.056" rgba="0.95 0.95 0.95 1" group="1" contype="0" conaffinity="0" mass="0"/>

              <body name="panda_link5" pos="-0.0825 0.384 0" quat="0.7071067811865476 -0.7071067811865476 0 0">
                <inertial pos="-0.011953 0.041065 -0.038437" mass="1.225946" diaginertia="0.015 0.015 0.003"/>
                <joint name="panda_joint5" type="hinge" pos="0 0 0" axis="0 0 1" range="-2.8973 2.8973" limited="true" armature="0.5" damping="1"/>
                <geom name="panda_link5_vis" type="capsule" fromto="0 0 -0.27 0 0 -0.08" size="0.05" rgba="0.95 0.95 0.95 1" group="1" contype="0" conaffinity="0" mass="0"/>
                <geom name="panda_link5_vis_low" type="box" pos="0 0.03 -0.12" size="0.035 0.03 0.09" rgba="0.95 0.95 0.95 1" group="1" contype="0" conaffinity="0" mass="0"/>
                <geom name="panda_joint6_vis" type="cylinder" fromto="0 -0.06 0 0 0.075 0" size="0.055" rgba="0.25 0.25 0.27 1" group="1" contype="0" conaffinity="0" mass="0"/>

                <body name="panda_link6" pos="0 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
                  <inertial pos="0.060149 -0.014117 -0.010517" mass="1.666555" diaginertia="0.003 0.004 0.005"/>
                  <joint name="panda_joint6" type="hinge" pos="0 0 0" axis="0 0 1" range="-0.0175 3.7525" limited="true" armature="0.5" damping="1"/>
                  <geom name="panda_link6_vis" type="capsule" fromto="0.02 0 0 0.088 0 0" size="0.048" rgba="0.95 0.95 0.95 1" group="1" contype="0" conaffinity="0" mass="0"/>

                  <body name="panda_link7" pos="0.088 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
                    <inertial pos="0.010517 -0.004252 0.061597" mass="0.735522" diaginertia="0.0012 0.0012 0.001"/>
                    <joint name="panda_joint7" type="hinge" pos="0 0 0" axis="0 0 1" range="-2.8973 2.8973" limited="true" armature="0.5" damping="1"/>
                    <geom name="panda_joint7_vis" type="cylinder" fromto="0 0 -0.05 0 0 0.05" size="0.045" rgba="0.25 0.25 0.27 1" group="1" contype="0" conaffinity="0" mass="0"/>
                    <geom name="panda_link7_vis" type="cylinder" fromto="0 0 0.05 0 0 0.092" size="0.042" rgba="0.95 0.95 0.95 1" group="1" contype="0" conaffinity="0" mass="0"/>
                    <geom name="panda_flange_vis" type="cylinder" fromto="0 0 0.092 0 0 0.107" size="0.035" rgba="0.25 0.25 0.27 1" group="1" contype="0" conaffinity="0" mass="0"/>

                    <!-- flange: d = 0.107 along link7 z; hand rotated -pi/4 about that axis -->
                    <body name="panda_hand" pos="0 0 0.107" quat="0.9238795325112867 0 0 -0.3826834323650898">
                      <inertial pos="0 0 0.04" mass="0.73" diaginertia="0.00265 0.00044 0.00265"/>
                      <geom name="panda_hand_vis_mount" type="cylinder" fromto="0 0 0 0 0 0.01" size="0.04" rgba="0.12 0.12 0.12 1" group="1" contype="0" conaffinity="0" mass="0"/>
                      <geom name="panda_hand_vis" type="box" pos="0 0 0.04" size="0.03 0.1 0.03" rgba="0.12 0.12 0.12 1" group="1" contype="0" conaffinity="0" mass="0"/>
                      <geom name="panda_wristcam_vis" type="box" pos="-0.045 0 0.05" size="0.015 0.02 0.012" rgba="0.2 0.2 0.22 1" group="1" contype="0" conaffinity="0" mass="0"/>
                      <geom name="panda_hand_col" type="box" pos="0 0 0.04" size="0.03 0.1 0.03" group="3" contype="4" conaffinity="2" condim="4" friction="1.5 0.01 0.001" solref="0.01 1" solimp="0.95 0.99 0.001" mass="0" rgba="0.5 0.5 0.5 0.3"/>

                      <!-- tool centre point: midway between the pad centres, frame = hand frame -->
                      <site name="eef" type="sphere" pos="0 0 0.1034" quat="1 0 0 0" size="0.005" group="4" rgba="1 0 0 1"/>

                      <!-- eye-in-hand camera beside the hand (hand -x side), 0.0334 m behind the TCP,
                           looking along hand +z, tilted 20 deg toward the centre line so the
                           fingertips appear at the bottom of the image.
                           camera axes (in hand frame): x = -y_hand, y(up) = (-cos20, 0, sin20),
                           viewing direction -z_cam = (sin20, 0, cos20). -->
                      <camera name="wrist" mode="fixed" pos="-0.045 0 0.07" xyaxes="0 -1 0 -0.9396926207859084 0 0.3420201433256687" fovy="75"/>

                      <!-- fingers: body origin 0.07 below the hand origin (the hand box bottom);
                           pad inner faces lie on the joint zero plane (y = 0), so
                           pad gap = q_finger1 + q_finger2 -->
                      <body name="panda_leftfinger" pos="0 0 0.07" quat="1 0 0 0">
                        <inertial pos="0 0.007 0.026" mass="0.015" diaginertia="2.96e-06 3.38e-06 5.8e-07"/>
                        <joint name="panda_finger_joint1" type="slide" pos="0 0 0" axis="0 1 0" range="0 0.04" limited="true" armature="0.1" damping="20"/>
                        <geom name="panda_leftfinger_vis" type="box" pos="0 0.008 0.024" size="0.01 0.004 0.024" rgba="0.75 0.75 0.75 1" group="1" contype="0" conaffinity="0" mass="0"/>
                        <geom name="panda_leftpad_vis" type="box" pos="0 0.002 0.0334" size="0.01 0.002 0.012" rgba="0.35 0.35 0.35 1" group="1" contype="0" conaffinity="0" mass="0"/>
                        <geom name="panda_leftfinger_col" type="box" pos="0 0.008 0.024" size="0.01 0.004 0.024" group="3" contype="4" conaffinity="2" condim="4" friction="1.5 0.01 0.001" solref="0.01 1" solimp="0.95 0.99 0.001" mass="0" rgba="0.5 0.5 0.5 0.3"/>
                        <geom name="panda_leftpad" type="box" pos="0 0.002 0.0334" size="0.01 0.002 0.012" group="3" contype="4" conaffinity="2" condim="4" friction="1.5 0.01 0.001" solref="0.01 1" solimp="0.95 0.99 0.001" mass="0" rgba="0.5 0.5 0.5 0.3"/>
                      </body>
                      <body name="panda_rightfinger" pos="0 0 0.07" quat="1 0 0 0">
                        <inertial pos="0 -0.007 0.026" mass="0.015" diaginertia="2.96e-06 3.38e-06 5.8e-07"/>
                        <joint name="panda_finger_joint2" type="slide" pos="0 0 0" axis="0 -1 0" range="0 0.04" limited="true" armature="0.1" damping="20"/>
                        <geom name="panda_rightfinger_vis" type="box" pos="0 -0.008 0.024" size="0.01 0.004 0.024" rgba="0.75 0.75 0.75 1" group="1" contype="0" conaffinity="0" mass="0"/>
                        <geom name="panda_rightpad_vis" type="box" pos="0 -0.002 0.0334" size="0.01 0.002 0.012" rgba="0.35 0.35 0.35 1" group="1" contype="0" conaffinity="0" mass="0"/>
                        <geom name="panda_rightfinger_col" type="box" pos="0 -0.008 0.024" size="0.01 0.004 0.024" group="3" contype="4" conaffinity="2" condim="4" friction="1.5 0.01 0.001" solref="0.01 1" solimp="0.95 0.99 0.001" mass="0" rgba="0.5 0.5 0.5 0.3"/>
                        <geom name="panda_rightpad" type="box" pos="0 -0.002 0.0334" size="0.01 0.002 0.012" group="3" contype="4" conaffinity="2" condim="4" friction="1.5 0.01 0.001" solref="0.01 1" solimp="0.95 0.99 0.001" mass="0" rgba="0.5 0.5 0.5 0.3"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="actuator1" joint="panda_joint1" gaintype="fixed" biastype="affine" gainprm="4500" biasprm="0 -4500 -450" ctrlrange="-2.8973 2.8973" ctrllimited="true" forcerange="-87 87" forcelimited="true"/>
    <general name="actuator2" joint="panda_joint2" gaintype="fixed" biastype="affine" gainprm="4500" biasprm="0 -4500 -450" ctrlrange="-1.7628 1.7628" ctrllimited="true" forcerange="-87 87" forcelimited="true"/>
    <general name="actuator3" joint="panda_joint3" gaintype="fixed" biastype="affine" gainprm="3500" biasprm="0 -3500 -350" ctrlrange="-2.8973 2.8973" ctrllimited="true" forcerange="-87 87" forcelimited="true"/>
    <general name="actuator4" joint="panda_joint4" gaintype="fixed" biastype="affine" gainprm="3500" biasprm="0 -3500 -350" ctrlrange="-3.0718 -0.0698" ctrllimited="true" forcerange="-87 87" forcelimited="true"/>
    <general name="actuator5" joint="panda_joint5" gaintype="fixed" biastype="affine" gainprm="2000" biasprm="0 -2000 -200" ctrlrange="-2.8973 2.8973" ctrllimited="true" forcerange="-12 12" forcelimited="true"/>
    <general name="actuator6" joint="panda_joint6" gaintype="fixed" biastype="affine" gainprm="2000" biasprm="0 -2000 -200" ctrlrange="-0.0175 3.7525" ctrllimited="true" forcerange="-12 12" forcelimited="true"/>
    <general name="actuator7" joint="panda_joint7" gaintype="fixed" biastype="affine" gainprm="2000" biasprm="0 -2000 -200" ctrlrange="-2.8973 2.8973" ctrllimited="true" forcerange="-12 12" forcelimited="true"/>
    <general name="finger1" joint="panda_finger_joint1" gaintype="fixed" biastype="affine" gainprm="1000" biasprm="0 -1000 -50" ctrlrange="-0.005 0.04" ctrllimited="true" forcerange="-70 70" forcelimited="true"/>
    <general name="finger2" joint="panda_finger_joint2" gaintype="fixed" biastype="affine" gainprm="1000" biasprm="0 -1000 -50" ctrlrange="-0.005 0.04" ctrllimited="true" forcerange="-70 70" forcelimited="true"/>
  </actuator>
</mujoco>
