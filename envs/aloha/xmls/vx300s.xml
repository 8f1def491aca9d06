<!-- One Trossen ViperX 300 6-DOF arm with a parallel gripper, written for MJX.

     The kinematic chain (link offsets, joint axes, ranges, inertias, joint friction) is the one
     of ACT's simulated arm (vx300s_left.xml of the ALOHA sim scene); the geometry is ours:
     capsules and boxes for display, and only the two finger pads take part in collisions
     (explicit contact pairs in the task files). Attached twice with prefixes "left/" and
     "right/" by bimanual.xml, so names here carry no side. -->
<mujoco model="vx300s">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="vx300s">
      <geom contype="0" conaffinity="0" group="2" rgba="0.45 0.45 0.5 1"/>
      <default class="finger_pad">
        <geom type="box" group="3" rgba="0.6 0.6 0.6 1" condim="4" friction="1 0.005 0.0001"
              solimp="0.95 0.99 0.001" solref="0.01 1"/>
      </default>
    </default>
  </default>
  <worldbody>
    <body name="base" childclass="vx300s">
      <geom name="base" type="cylinder" size="0.05 0.035" pos="0 0 0.035"/>
      <body name="shoulder_link" pos="0 0 0.079">
        <inertial pos="0.000259233 -3.3552e-06 0.0116129" quat="-0.476119 0.476083 0.52279 0.522826" mass="0.798614" diaginertia="0.00120156 0.00113744 0.0009388"/>
        <joint name="waist" axis="0 0 1" range="-3.14158 3.14158" frictionloss="50"/>
        <geom name="shoulder" type="cylinder" size="0.04 0.025" pos="0 0 0.02"/>
        <body name="upper_arm_link" pos="0 0 0.04805">
          <inertial pos="0.0206949 4e-10 0.226459" quat="0 0.0728458 0 0.997343" mass="0.792592" diaginertia="0.00911338 0.008925 0.000759317"/>
          <joint name="shoulder" axis="0 1 0" range="-1.85005 1.25664" frictionloss="60"/>
          <geom name="upper_arm" type="capsule" size="0.025" fromto="0 0 0 0.05955 0 0.3"/>
          <body name="upper_forearm_link" pos="0.05955 0 0.3">
            <inertial pos="0.105723 0 0" quat="-0.000621631 0.704724 0.0105292 0.709403" mass="0.322228" diaginertia="0.00144107 0.00134228 0.000152047"/>
            <joint name="elbow" axis="0 1 0" range="-1.76278 1.6057" frictionloss="60"/>
            <geom name="upper_forearm" type="capsule" size="0.022" fromto="0 0 0 0.2 0 0"/>
            <body name="lower_forearm_link" pos="0.2 0 0">
              <inertial pos="0.0513477 0.00680462 0" quat="-0.702604 -0.0796724 -0.702604 0.0796724" mass="0.414823" diaginertia="0.0005911 0.000546493 0.000155707"/>
              <joint name="forearm_roll" axis="1 0 0" range="-3.14158 3.14158" frictionloss="30"/>
              <geom name="lower_forearm" type="capsule" size="0.02" fromto="0 0 0 0.1 0 0"/>
              <body name="wrist_link" pos="0.1 0 0">
                <inertial pos="0.046743 -7.6652e-06 0.010565" quat="-0.00100191 0.544586 0.0026583 0.8387" mass="0.115395" diaginertia="5.45707e-05 4.63101e-05 4.32692e-05"/>
                <joint name="wrist_angle" axis="0 1 0" range="-1.8675 2.23402" frictionloss="30"/>
                <geom name="wrist" type="capsule" size="0.018" fromto="0 0 0 0.07 0 0"/>
                <body name="gripper_link" pos="0.069744 0 0">
                  <inertial pos="0.0395662 -2.56311e-07 0.00400649" quat="0.62033 0.619916 -0.339682 0.339869" mass="0.251652" diaginertia="0.000689546 0.000650316 0.000468142"/>
                  <joint name="wrist_rotate" axis="1 0 0" range="-3.14158 3.14158" frictionloss="30"/>
                  <site name="gripper" size="0.005" rgba="1 0 0 0"/>
                  <site name="tool" pos="0.1317 0 0" size="0.005" rgba="0 1 0 0"/>
                  <geom name="gripper_body" type="box" size="0.03 0.065 0.02" pos="0.035 0 0"/>
                  <!-- gym-aloha 0.1.5's wrist camera, aimed at a point 15 cm ahead of the gripper link: in
                       targetbody mode the image's up follows world z, so the view turns where it
                       looks nearly straight down (as gym-aloha's does). -->
                  <body name="camera_focus" pos="0.15 0 0.01"/>
                  <camera name="wrist" pos="-0.1 0 0.16" fovy="20" mode="targetbody" target="camera_focus"/>
                  <body name="left_finger_link" pos="0.0687 0 0">
                    <inertial pos="0.017344 -0.0060692 0" quat="0.449364 0.449364 -0.54596 -0.54596" mass="0.034796" diaginertia="2.48003e-05 1.417e-05 1.20797e-05"/>
                    <joint name="left_finger" type="slide" axis="0 1 0" range="0.021 0.057" frictionloss="30"/>
                    <!-- ACT's finger ends at x = 0.1537 of the gripper link, its inner face at
                         y = q - 0.0224 and its back at q + 0.002: the pad is the last 4.4 cm of it,
                         2.4 cm tall. Between the two pads' centres lies the tool point, 0.1317 m
                         along the gripper link's x axis (site "tool"). -->
                    <geom name="left_pad" class="finger_pad" size="0.022 0.0122 0.012" pos="0.063 -0.0102 0"/>
                  </body>
                  <body name="right_finger_link" pos="0.0687 0 0">
                    <inertial pos="0.017344 0.0060692 0" quat="0.44937 -0.44937 0.545955 -0.545955" mass="0.034796" diaginertia="2.48002e-05 1.417e-05 1.20798e-05"/>
                    <joint name="right_finger" type="slide" axis="0 1 0" range="-0.057 -0.021" frictionloss="30"/>
                    <geom name="right_pad" class="finger_pad" size="0.022 0.0122 0.012" pos="0.063 0.0102 0"/>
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
    <!-- ACT's position servos: gains and force limits per joint. -->
    <position name="waist" joint="waist" kp="800" ctrlrange="-3.14158 3.14158" forcerange="-150 150"/>
    <position name="shoulder" joint="shoulder" kp="1600" ctrlrange="-1.85005 1.25664" forcerange="-300 300"/>
    <position name="elbow" joint="elbow" kp="800" ctrlrange="-1.76278 1.6057" forcerange="-100 100"/>
    <position name="forearm_roll" joint="forearm_roll" kp="10" ctrlrange="-3.14158 3.14158" forcerange="-100 100"/>
    <position name="wrist_angle" joint="wrist_angle" kp="50" ctrlrange="-1.8675 2.23402"/>
    <position name="wrist_rotate" joint="wrist_rotate" kp="20" ctrlrange="-3.14158 3.14158"/>
    <position name="left_finger" joint="left_finger" kp="200" ctrlrange="0.021 0.057"/>
    <position name="right_finger" joint="right_finger" kp="200" ctrlrange="-0.057 -0.021"/>
  </actuator>
</mujoco>
