<!-- wooden_cabinet: carcass (root) + three drawers on slide joints (+x axis, open = negative qpos). Handle bars stand 0.07 off the fronts, so the column x in [front - 0.065, front - 0.005] around the handle sites (the Panda hand, 0.06 thick) is free of every cabinet geom at any height; the bars sit at +y, clear of a bowl lowered into an open drawer at its region centre. -->
<mujoco model="wooden_cabinet">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="wooden_cabinet" pos="0 0 0">
      <geom name="carcass_bottom" type="box" pos="0 0 0.0075" size="0.11 0.11 0.0075" rgba="0.55 0.35 0.18 1" group="2" mass="1" friction="1 0.01 0.001" condim="3"/>
      <geom name="carcass_top" type="box" pos="0 0 0.2925" size="0.11 0.11 0.0075" rgba="0.55 0.35 0.18 1" group="2" mass="1" friction="1 0.01 0.001" condim="3"/>
      <geom name="carcass_left" type="box" pos="0 0.105 0.15" size="0.11 0.005 0.135" rgba="0.55 0.35 0.18 1" group="2" mass="0.8" friction="1 0.01 0.001" condim="3"/>
      <geom name="carcass_right" type="box" pos="0 -0.105 0.15" size="0.11 0.005 0.135" rgba="0.55 0.35 0.18 1" group="2" mass="0.8" friction="1 0.01 0.001" condim="3"/>
      <geom name="carcass_back" type="box" pos="0.105 0 0.15" size="0.005 0.1 0.135" rgba="0.55 0.35 0.18 1" group="2" mass="0.8" friction="1 0.01 0.001" condim="3"/>
      <body name="bottom_drawer" pos="0 0 0.015">
        <joint name="bottom_drawer" type="slide" pos="0 0 0" axis="1 0 0" limited="true" range="-0.18 0.01" damping="5" armature="0.01" frictionloss="0" stiffness="0" solreflimit="0.01 1" solimplimit="0.95 0.99 0.001"/>
        <geom name="bottom_drawer_front" type="box" pos="-0.105 0 0.045" size="0.005 0.097 0.043" rgba="0.62 0.41 0.22 1" group="2" mass="0.09" friction="1 0.01 0.001" condim="3"/>
        <geom name="bottom_drawer_bottom" type="box" pos="-0.015 0 0.009" size="0.085 0.097 0.005" rgba="0.62 0.41 0.22 1" group="2" mass="0.07" friction="1 0.01 0.001" condim="3"/>
        <geom name="bottom_drawer_left" type="box" pos="-0.015 0.092 0.044" size="0.085 0.005 0.03" rgba="0.62 0.41 0.22 1" group="2" mass="0.035" friction="1 0.01 0.001" condim="3"/>
        <geom name="bottom_drawer_right" type="box" pos="-0.015 -0.092 0.044" size="0.085 0.005 0.03" rgba="0.62 0.41 0.22 1" group="2" mass="0.035" friction="1 0.01 0.001" condim="3"/>
        <geom name="bottom_drawer_back" type="box" pos="0.065 0 0.044" size="0.005 0.087 0.03" rgba="0.62 0.41 0.22 1" group="2" mass="0.03" friction="1 0.01 0.001" condim="3"/>
        <geom name="bottom_drawer_handle" type="box" pos="-0.185 0.0775 0.045" size="0.005 0.0175 0.006" rgba="0.3 0.3 0.32 1" group="2" mass="0.04" friction="1 0.01 0.001" condim="3"/>
        <geom name="bottom_drawer_post_l" type="box" pos="-0.145 0.092 0.045" size="0.035 0.003 0.004" rgba="0.3 0.3 0.32 1" group="1" contype="0" conaffinity="0" mass="0"/>
        <geom name="bottom_drawer_post_r" type="box" pos="-0.145 0.063 0.045" size="0.035 0.003 0.004" rgba="0.3 0.3 0.32 1" group="1" contype="0" conaffinity="0" mass="0"/>
        <site name="bottom_handle" type="sphere" pos="-0.145 0.0775 0.045" size="0.005" rgba="1 0 0 0.5" group="5"/>
      </body>
      <body name="middle_drawer" pos="0 0 0.105">
        <joint name="middle_drawer" type="slide" pos="0 0 0" axis="1 0 0" limited="true" range="-0.18 0.01" damping="5" armature="0.01" frictionloss="0" stiffness="0" solreflimit="0.01 1" solimplimit="0.95 0.99 0.001"/>
        <geom name="middle_drawer_front" type="box" pos="-0.105 0 0.045" size="0.005 0.097 0.043" rgba="0.62 0.41 0.22 1" group="2" mass="0.09" friction="1 0.01 0.001" condim="3"/>
        <geom name="middle_drawer_bottom" type="box" pos="-0.015 0 0.009" size="0.085 0.097 0.005" rgba="0.62 0.41 0.22 1" group="2" mass="0.07" friction="1 0.01 0.001" condim="3"/>
        <geom name="middle_drawer_left" type="box" pos="-0.015 0.092 0.044" size="0.085 0.005 0.03" rgba="0.62 0.41 0.22 1" group="2" mass="0.035" friction="1 0.01 0.001" condim="3"/>
        <geom name="middle_drawer_right" type="box" pos="-0.015 -0.092 0.044" size="0.085 0.005 0.03" rgba="0.62 0.41 0.22 1" group="2" mass="0.035" friction="1 0.01 0.001" condim="3"/>
        <geom name="middle_drawer_back" type="box" pos="0.065 0 0.044" size="0.005 0.087 0.03" rgba="0.62 0.41 0.22 1" group="2" mass="0.03" friction="1 0.01 0.001" condim="3"/>
        <geom name="middle_drawer_handle" type="box" pos="-0.185 0.0775 0.045" size="0.005 0.0175 0.006" rgba="0.3 0.3 0.32 1" group="2" mass="0.04" friction="1 0.01 0.001" condim="3"/>
        <geom name="middle_drawer_post_l" type="box" pos="-0.145 0.092 0.045" size="0.035 0.003 0.004" rgba="0.3 0.3 0.32 1" group="1" contype="0" conaffinity="0" mass="0"/>
        <geom name="middle_drawer_post_r" type="box" pos="-0.145 0.063 0.045" size="0.035 0.003 0.004" rgba="0.3 0.3 0.32 1" group="1" contype="0" conaffinity="0" mass="0"/>
        <site name="middle_handle" type="sphere" pos="-0.145 0.0775 0.045" size="0.005" rgba="1 0 0 0.5" group="5"/>
      </body>
      <body name="top_drawer" pos="0 0 0.195">
        <joint name="top_drawer" type="slide" pos="0 0 0" axis="1 0 0" limited="true" range="-0.18 0.01" damping="5" armature="0.01" frictionloss="0" stiffness="0" solreflimit="0.01 1" solimplimit="0.95 0.99 0.001"/>
        <geom name="top_drawer_front" type="box" pos="-0.105 0 0.045" size="0.005 0.097 0.043" rgba="0.62 0.41 0.22 1" group="2" mass="0.09" friction="1 0.01 0.001" condim="3"/>
        <geom name="top_drawer_bottom" type="box" pos="-0.015 0 0.009" size="0.085 0.097 0.005" rgba="0.62 0.41 0.22 1" group="2" mass="0.07" friction="1 0.01 0.001" condim="3"/>
        <geom name="top_drawer_left" type="box" pos="-0.015 0.092 0.044" size="0.085 0.005 0.03" rgba="0.62 0.41 0.22 1" group="2" mass="0.035" friction="1 0.01 0.001" condim="3"/>
        <geom name="top_drawer_right" type="box" pos="-0.015 -0.092 0.044" size="0.085 0.005 0.03" rgba="0.62 0.41 0.22 1" group="2" mass="0.035" friction="1 0.01 0.001" condim="3"/>
        <geom name="top_drawer_back" type="box" pos="0.065 0 0.044" size="0.005 0.087 0.03" rgba="0.62 0.41 0.22 1" group="2" mass="0.03" friction="1 0.01 0.001" condim="3"/>
        <geom name="top_drawer_handle" type="box" pos="-0.185 0.0775 0.045" size="0.005 0.0175 0.006" rgba="0.3 0.3 0.32 1" group="2" mass="0.04" friction="1 0.01 0.001" condim="3"/>
        <geom name="top_drawer_post_l" type="box" pos="-0.145 0.092 0.045" size="0.035 0.003 0.004" rgba="0.3 0.3 0.32 1" group="1" contype="0" conaffinity="0" mass="0"/>
        <geom name="top_drawer_post_r" type="box" pos="-0.145 0.063 0.045" size="0.035 0.003 0.004" rgba="0.3 0.3 0.32 1" group="1" contype="0" conaffinity="0" mass="0"/>
        <site name="top_handle" type="sphere" pos="-0.145 0.0775 0.045" size="0.005" rgba="1 0 0 0.5" group="5"/>
      </body>
    </body>
  </worldbody>
</mujoco>
