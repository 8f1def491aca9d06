<!-- Two ViperX 300 arms facing each other across a table, as ACT's sim scene: bases at
     x = -0.469 (left) and x = +0.469 (right, turned by pi), y = 0.5; table top at z = 0.
     Tasks include this file and add their objects and contact pairs. -->
<mujoco model="aloha_bimanual">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" iterations="4" ls_iterations="8" cone="pyramidal"/>
  <visual>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.3 0.3 0.3" specular="0.1 0.1 0.1"/>
    <global offwidth="640" offheight="480"/>
  </visual>
  <asset>
    <model name="vx300s" file="vx300s.xml"/>
  </asset>
  <worldbody>
    <!-- gym-aloha's three directional lights (no shadows) under a dim (0.3) headlight, so that the
         objects' colours do not saturate to white. -->
    <light directional="true" castshadow="false" diffuse="0.3 0.3 0.3" specular="0.3 0.3 0.3" pos="-1 -1 1" dir="1 1 -1"/>
    <light directional="true" castshadow="false" diffuse="0.3 0.3 0.3" specular="0.3 0.3 0.3" pos="1 -1 1" dir="-1 1 -1"/>
    <light directional="true" castshadow="false" diffuse="0.3 0.3 0.3" specular="0.3 0.3 0.3" pos="0 1 1" dir="0 -1 -1"/>
    <!-- The table top is the plane z = 0 for collisions (plane-box contacts are MJX's cheapest);
         the box only shows its extent. -->
    <geom name="table" type="plane" size="0.6 0.4 0.01" pos="0 0.6 0" rgba="0.3 0.3 0.3 1"
          contype="0" conaffinity="0"/>
    <!-- ACT's camera positions, aimed at the middle of the table (0, 0.6, 0), with the
         orientation MuJoCo's "targetbody" mode gives them there, written as fixed frames: the top
         camera sits straight above its target, where MJX's targetbody frame is degenerate. -->
    <camera name="top" pos="0 0.6 0.8" fovy="78"/>
    <camera name="angle" pos="0 0 0.6" fovy="78" xyaxes="1 0 0 0 0.70711 0.70711"/>
    <body name="left_mount" pos="-0.469 0.5 0">
      <attach model="vx300s" body="base" prefix="left/"/>
    </body>
    <body name="right_mount" pos="0.469 0.5 0" euler="0 0 3.1416">
      <attach model="vx300s" body="base" prefix="right/"/>
    </body>
  </worldbody>
</mujoco>
