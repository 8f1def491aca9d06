<!-- ACT's insertion task: the right arm lifts a peg (12 x 2 x 2 cm), the left a square socket
     (a 12 cm tube of four 2 mm walls with a pin inside); the peg must touch the pin. Only the
     finger pads, peg, socket, pin and table collide: the left pads take the socket by its side
     walls (socket-3, socket-4), the right pads the peg. -->
<mujoco model="aloha_insertion">
  <include file="bimanual.xml"/>
  <worldbody>
    <body name="peg" pos="0.2 0.5 0.05">
      <freejoint name="red_peg_joint"/>
      <inertial pos="0 0 0" mass="0.05" diaginertia="0.002 0.002 0.002"/>
      <geom name="red_peg" type="box" size="0.06 0.01 0.01" rgba="1 0 0 1" contype="0" conaffinity="0"/>
    </body>
    <body name="socket" pos="-0.2 0.5 0.05">
      <freejoint name="blue_socket_joint"/>
      <inertial pos="0 0 0" mass="0.05" diaginertia="0.002 0.002 0.002"/>
      <geom name="socket-1" type="box" pos="0 0 -0.02" size="0.06 0.018 0.002" rgba="0 0 1 1" contype="0" conaffinity="0"/>
      <geom name="socket-2" type="box" pos="0 0 0.02" size="0.06 0.018 0.002" rgba="0 0 1 1" contype="0" conaffinity="0"/>
      <geom name="socket-3" type="box" pos="0 0.02 0" size="0.06 0.002 0.018" rgba="0 0 1 1" contype="0" conaffinity="0"/>
      <geom name="socket-4" type="box" pos="0 -0.02 0" size="0.06 0.002 0.018" rgba="0 0 1 1" contype="0" conaffinity="0"/>
      <geom name="pin" type="box" size="0.04 0.01 0.01" rgba="1 0 0 1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <default>
    <pair condim="3" friction="1 1 0.005 0.0001 0.0001" solref="0.01 1" solimp="0.95 0.99 0.001"/>
  </default>
  <contact>
    <pair geom1="red_peg" geom2="table"/>
    <pair geom1="socket-1" geom2="table"/>
    <pair geom1="socket-2" geom2="table"/>
    <pair geom1="socket-3" geom2="table"/>
    <pair geom1="socket-4" geom2="table"/>
    <pair geom1="red_peg" geom2="socket-1"/>
    <pair geom1="red_peg" geom2="socket-2"/>
    <pair geom1="red_peg" geom2="socket-3"/>
    <pair geom1="red_peg" geom2="socket-4"/>
    <pair geom1="red_peg" geom2="pin"/>
    <pair geom1="red_peg" geom2="right/left_pad"/>
    <pair geom1="red_peg" geom2="right/right_pad"/>
    <pair geom1="socket-3" geom2="left/left_pad"/>
    <pair geom1="socket-4" geom2="left/left_pad"/>
    <pair geom1="socket-3" geom2="left/right_pad"/>
    <pair geom1="socket-4" geom2="left/right_pad"/>
  </contact>
</mujoco>
