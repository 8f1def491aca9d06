<!-- Transport-and-place (the adaptive-chunking paper's long-horizon task): a 20 cm bar that
     needs both hands, one at each end, carried across the table and set down inside a marked
     goal region. The region is a mocap body (moved per episode), seen but never touched. -->
<mujoco model="aloha_transport_place">
  <include file="bimanual.xml"/>
  <worldbody>
    <body name="bar" pos="0 0.65 0.05">
      <freejoint name="bar_joint"/>
      <inertial pos="0 0 0" mass="0.1" diaginertia="0.0004 0.0004 0.0004"/>
      <geom name="bar" type="box" size="0.1 0.015 0.015" rgba="0.9 0.6 0.1 1" contype="0" conaffinity="0"/>
    </body>
    <body name="goal" mocap="true" pos="0 0.35 0">
      <!-- 30 x 8 cm target region, drawn 1 mm above the table. -->
      <geom name="goal_region" type="box" size="0.15 0.04 0.0005" pos="0 0 0.001" rgba="0.2 0.8 0.2 0.5"
            contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <default>
    <pair condim="3" friction="1 1 0.005 0.0001 0.0001" solref="0.01 1" solimp="0.95 0.99 0.001"/>
  </default>
  <contact>
    <pair geom1="bar" geom2="table"/>
    <pair geom1="bar" geom2="left/left_pad"/>
    <pair geom1="bar" geom2="left/right_pad"/>
    <pair geom1="bar" geom2="right/left_pad"/>
    <pair geom1="bar" geom2="right/right_pad"/>
  </contact>
</mujoco>
