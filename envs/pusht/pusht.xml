<!-- Push-T for MJX, in gym-pusht's units: 1 length unit = 1 px of the 512x512 workspace.
     Top-down and planar: the T slides in x, y and turns about z; the agent is a disc (a sphere
     in the T's mid-plane, so every contact normal lies in the plane). Only agent-T and T-wall
     contacts exist (explicit pairs), frictionless like gym-pusht's pymunk shapes (friction 0).
     The quasi-static T (pymunk damping 0) and the kinematic PD agent are imposed by the env,
     which zeroes the T's velocity and sets the agent's before every substep. -->
<mujoco model="pusht">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01" integrator="Euler" iterations="3" ls_iterations="6" gravity="0 0 0">
    <flag frictionloss="disable" equality="disable" actuation="disable" gravity="disable"
          clampctrl="disable" warmstart="disable" filterparent="disable" eulerdamp="disable"/>
  </option>
  <visual><global offwidth="512" offheight="512"/></visual>
  <asset>
    <!-- The T's convex hull, extruded: a flat wall can only touch a shape on its convex hull, so
         T-wall contact through the hull is exact, and one convex geom per wall (4 contacts)
         costs half of the two boxes' 8. -->
    <mesh name="t_hull" vertex="-60 0 -20  60 0 -20  60 30 -20  15 120 -20  -15 120 -20  -60 30 -20
                                -60 0 20   60 0 20   60 30 20   15 120 20   -15 120 20   -60 30 20"/>
  </asset>
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <light pos="256 256 800" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" pos="256 256 -20" size="256 256 1" rgba="1 1 1 1"/>
    <!-- Walls: pymunk segments from 5 to 506 with radius 2, i.e. inner faces at 7 and 504. -->
    <geom name="wall_left" type="plane" pos="7 256 0" zaxis="1 0 0" size="20 256 1" rgba=".83 .83 .83 1"/>
    <geom name="wall_right" type="plane" pos="504 256 0" zaxis="-1 0 0" size="20 256 1" rgba=".83 .83 .83 1"/>
    <geom name="wall_bottom" type="plane" pos="256 7 0" zaxis="0 1 0" size="256 20 1" rgba=".83 .83 .83 1"/>
    <geom name="wall_top" type="plane" pos="256 504 0" zaxis="0 -1 0" size="256 20 1" rgba=".83 .83 .83 1"/>
    <body name="goal" pos="256 256 -19" euler="0 0 0.7853981633974483" mocap="true">
      <geom name="goal_bar" type="box" pos="0 15 0" size="60 15 0.5" rgba=".56 .93 .56 1"/>
      <geom name="goal_stem" type="box" pos="0 75 0" size="15 45 0.5" rgba=".56 .93 .56 1"/>
    </body>
    <body name="block" pos="0 0 0">
      <joint name="block_x" type="slide" axis="1 0 0" damping="0"/>
      <joint name="block_y" type="slide" axis="0 1 0" damping="0"/>
      <joint name="block_rot" type="hinge" axis="0 0 1" damping="0"/>
      <!-- gym-pusht: mass 1, centre of gravity (0, 45), moment 3000 (pymunk's moment_for_poly
           of the bar, counted twice by a quirk of gym-pusht that we keep). -->
      <inertial pos="0 45 0" mass="1" diaginertia="3000 3000 3000"/>
      <geom name="hull" type="mesh" mesh="t_hull" rgba="0 0 0 0"/>
      <geom name="bar" type="box" pos="0 15 0" size="60 15 20" rgba=".47 .53 .6 1"/>
      <geom name="stem" type="box" pos="0 75 0" size="15 45 20" rgba=".47 .53 .6 1"/>
    </body>
    <body name="agent" pos="0 0 0">
      <joint name="agent_x" type="slide" axis="1 0 0"/>
      <joint name="agent_y" type="slide" axis="0 1 0"/>
      <!-- Heavy so contact impulses leave it (a pymunk kinematic body) practically untouched;
           the env overwrites its velocity each substep anyway. -->
      <geom name="agent" type="sphere" size="15" mass="1000000" rgba=".25 .41 .88 1"/>
    </body>
  </worldbody>
  <contact>
    <!-- d = 0.99 throughout (solimp d0 = dwidth) with timeconst = 2 * timestep cancels the
         approach velocity in one substep, as pymunk's velocity-level contact solve does. -->
    <pair geom1="agent" geom2="bar" condim="1" solref="0.02 1" solimp="0.99 0.99 0.001"/>
    <pair geom1="agent" geom2="stem" condim="1" solref="0.02 1" solimp="0.99 0.99 0.001"/>
    <pair geom1="wall_left" geom2="hull" condim="1" solref="0.02 1" solimp="0.99 0.99 0.001"/>
    <pair geom1="wall_right" geom2="hull" condim="1" solref="0.02 1" solimp="0.99 0.99 0.001"/>
    <pair geom1="wall_bottom" geom2="hull" condim="1" solref="0.02 1" solimp="0.99 0.99 0.001"/>
    <pair geom1="wall_top" geom2="hull" condim="1" solref="0.02 1" solimp="0.99 0.99 0.001"/>
  </contact>
</mujoco>
