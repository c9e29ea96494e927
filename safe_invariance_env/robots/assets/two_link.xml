<!--
  A planar two-link arm for the benchmark's DOF scaling: two hinge joints about the
  world y axis (the arm swings in the x-z plane, under gravity), a motor on each joint
  and a site "tip" at the end of the second link. Written for this package.

  Each link is a 0.3 m rod of 1 kg (inertia of a thin rod about its centre, m l²/12,
  plus a small value about the rod axis); joint limits ±2.6 rad; motors ±20 N·m.
  No geom takes part in contact, and the joints have no armature or damping, so the
  shield's model (mass matrix, bias) is the simulator's whole dynamics.
-->
<mujoco model="two_link">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81"/>

  <default>
    <joint type="hinge" axis="0 1 0" range="-2.6 2.6" armature="0" damping="0"/>
    <geom type="capsule" size="0.02" contype="0" conaffinity="0" rgba="0.8 0.8 0.85 1"/>
    <motor ctrlrange="-20 20" gear="1"/>
  </default>

  <worldbody>
    <body name="link1" pos="0 0 0.5">
      <joint name="joint1"/>
      <inertial pos="0.15 0 0" mass="1" diaginertia="0.0001 0.0075 0.0075"/>
      <geom fromto="0 0 0 0.3 0 0"/>
      <body name="link2" pos="0.3 0 0">
        <joint name="joint2"/>
        <inertial pos="0.15 0 0" mass="1" diaginertia="0.0001 0.0075 0.0075"/>
        <geom fromto="0 0 0 0.3 0 0"/>
        <site name="tip" pos="0.3 0 0" size="0.01"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="joint1" joint="joint1"/>
    <motor name="joint2" joint="joint2"/>
  </actuator>
</mujoco>
