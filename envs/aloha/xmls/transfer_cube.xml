<!-- ACT's transfer-cube task: a 4 cm cube (mass 0.05) that the right arm picks up and hands to
     the left. Only the finger pads, the cube and the table collide. -->
<mujoco model="aloha_transfer_cube">
  <include file="bimanual.xml"/>
  <worldbody>
    <body name="box" pos="0.2 0.5 0.05">
      <freejoint name="red_box_joint"/>
      <inertial pos="0 0 0" mass="0.05" diaginertia="0.002 0.002 0.002"/>
      <geom name="red_box" type="box" size="0.02 0.02 0.02" rgba="1 0 0 1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <default>
    <pair condim="3" friction="1 1 0.005 0.0001 0.0001" solref="0.01 1" solimp="0.95 0.99 0.001"/>
  </default>
  <contact>
    <pair geom1="red_box" geom2="table"/>
    <pair geom1="red_box" geom2="left/left_pad"/>
    <pair geom1="red_box" geom2="left/right_pad"/>
    <pair geom1="red_box" geom2="right/left_pad"/>
    <pair geom1="red_box" geom2="right/right_pad"/>
  </contact>
</mujoco>
