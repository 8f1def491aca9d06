<!-- Flip and handover (the adaptive-chunking paper's second task): a 12 x 3 x 3 cm cuboid with a
     pink marker on one long face, which starts facing +y and must end facing -y, turned about
     the cuboid's long axis by two handovers in the air, then set down in the goal region at the
     table's centre. The marker and the region are seen but never touched. -->
<mujoco model="aloha_flip_handover">
  <include file="bimanual.xml"/>
  <worldbody>
    <body name="cuboid" pos="0.05 0.5 0.05">
      <freejoint name="cuboid_joint"/>
      <inertial pos="0 0 0" mass="0.04" diaginertia="0.00005 0.00005 0.00005"/>
      <geom name="cuboid" type="box" size="0.06 0.015 0.015" rgba="0.85 0.85 0.8 1" contype="0" conaffinity="0"/>
      <geom name="marker" type="box" size="0.05 0.001 0.012" pos="0 0.0155 0" rgba="1 0.2 0.6 1"
            contype="0" conaffinity="0" mass="0"/>
    </body>
    <body name="goal" mocap="true" pos="0 0.5 0">
      <geom name="goal_region" type="box" size="0.09 0.04 0.0005" pos="0 0 0.001" rgba="0.2 0.8 0.2 0.5"
            contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <default>
    <pair condim="3" friction="1 1 0.005 0.0001 0.0001" solref="0.01 1" solimp="0.95 0.99 0.001"/>
  </default>
  <contact>
    <pair geom1="cuboid" geom2="table"/>
    <!-- condim 4: the pads' torsional friction holds the cuboid level when one gripper takes it
         by an end (with condim 3 it pivots about the fingers' axis and drops) -->
    <pair geom1="cuboid" geom2="left/left_pad" condim="4" friction="1 1 0.02 0.0001 0.0001"/>
    <pair geom1="cuboid" geom2="left/right_pad" condim="4" friction="1 1 0.02 0.0001 0.0001"/>
    <pair geom1="cuboid" geom2="right/left_pad" condim="4" friction="1 1 0.02 0.0001 0.0001"/>
    <pair geom1="cuboid" geom2="right/right_pad" condim="4" friction="1 1 0.02 0.0001 0.0001"/>
  </contact>
</mujoco>
