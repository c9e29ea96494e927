<!--
  Franka Emika Panda, 7-DOF arm with a rigid hand, torque-controlled.

  Kinematics, joint position limits, velocity and torque limits: Franka's public
  description (franka_ros/franka_description, Apache-2.0) and its documented limits.
  Inertial parameters: franka_description/robots/common/inertial.yaml (Apache-2.0), the
  identification results of Gaz, Cognetti, Oliva, Robuffo Giordano, De Luca, "Dynamic
  identification of the Franka Emika Panda robot with retrieval of feasible parameters
  using penalty-based optimization", IEEE RA-L 2019. See NOTICE.

  Geometry is primitive (capsules, boxes) and for display only: no geom of this file
  takes part in contact (contype = conaffinity = 0), so the simulator applies no force
  that the shield's model does not know. Joints have no armature, damping or friction,
  so MuJoCo and Pinocchio load the same rigid-body dynamics from this file.
  The site "ee" is the tool centre point, 0.1034 m beyond the flange.
-->
<mujoco model="panda">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81"/>

  <default>
    <joint type="hinge" axis="0 0 1" armature="0" damping="0" frictionloss="0"/>
    <geom type="capsule" contype="0" conaffinity="0" group="1" rgba="0.92 0.92 0.95 1"/>
    <site group="3" size="0.01"/>
  </default>

  <worldbody>
    <body name="link0" pos="0 0 0">
      <inertial pos="-0.041018 -0.00014 0.049974" mass="0.629769"
                fullinertia="0.00315 0.00388 0.004285 8.2904e-07 0.00015 8.2299e-06"/>
      <geom fromto="0 0 0 0 0 0.2" size="0.07"/>
      <body name="link1" pos="0 0 0.333">
        <joint name="joint1" range="-2.8973 2.8973"/>
        <inertial pos="0.003875 0.002081 -0.04762" mass="4.970684"
                  fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <geom fromto="0 0 -0.2 0 0 0" size="0.06"/>
        <body name="link2" quat="0.7071067811865476 -0.7071067811865476 0 0">
          <joint name="joint2" range="-1.7628 1.7628"/>
          <inertial pos="-0.003141 -0.02872 0.003495" mass="0.646926"
                    fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <geom fromto="0 0 -0.06 0 0 0.06" size="0.06"/>
          <geom fromto="0 0 0 0 -0.25 0" size="0.06"/>
          <body name="link3" pos="0 -0.316 0" quat="0.7071067811865476 0.7071067811865476 0 0">
            <joint name="joint3" range="-2.8973 2.8973"/>
            <inertial pos="0.027518 0.039252 -0.066502" mass="3.228604"
                      fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <geom fromto="0 0 -0.15 0 0 0" size="0.06"/>
            <geom fromto="0 0 0 0.0825 0 0" size="0.055"/>
            <body name="link4" pos="0.0825 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <inertial pos="-0.05317 0.104419 0.027454" mass="3.587895"
                        fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <geom fromto="0 0 -0.06 0 0 0.06" size="0.055"/>
              <geom fromto="0 0 0 -0.0825 0.12 0" size="0.055"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="0.7071067811865476 -0.7071067811865476 0 0">
                <joint name="joint5" range="-2.8973 2.8973"/>
                <inertial pos="-0.011953 0.041065 -0.038437" mass="1.225946"
                          fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <geom fromto="0 0 -0.26 0 0 -0.1" size="0.05"/>
                <geom fromto="0 0.08 -0.1 0 0.08 0" size="0.035"/>
                <body name="link6" quat="0.7071067811865476 0.7071067811865476 0 0">
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <inertial pos="0.060149 -0.014117 -0.010517" mass="1.666555"
                            fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <geom fromto="0 0 -0.03 0 0 0.01" size="0.05"/>
                  <geom fromto="0 0 0 0.088 0 0" size="0.045"/>
                  <body name="link7" pos="0.088 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
                    <joint name="joint7" range="-2.8973 2.8973"/>
                    <inertial pos="0.010517 -0.004252 0.061597" mass="0.735522"
                              fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <geom fromto="0 0 -0.01 0 0 0.107" size="0.045"/>
                    <body name="hand" pos="0 0 0.107" quat="0.9238795325112867 0 0 -0.3826834323650898">
                      <inertial pos="-0.01 0 0.03" mass="0.73" diaginertia="0.001 0.0025 0.0017"/>
                      <geom type="box" pos="0 0 0.03" size="0.03 0.1 0.03"/>
                      <geom type="box" pos="0 0.04 0.08" size="0.01 0.01 0.025"/>
                      <geom type="box" pos="0 -0.04 0.08" size="0.01 0.01 0.025"/>
                      <site name="ee" pos="0 0 0.1034"/>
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
    <motor name="joint1" joint="joint1" ctrlrange="-87 87"/>
    <motor name="joint2" joint="joint2" ctrlrange="-87 87"/>
    <motor name="joint3" joint="joint3" ctrlrange="-87 87"/>
    <motor name="joint4" joint="joint4" ctrlrange="-87 87"/>
    <motor name="joint5" joint="joint5" ctrlrange="-12 12"/>
    <motor name="joint6" joint="joint6" ctrlrange="-12 12"/>
    <motor name="joint7" joint="joint7" ctrlrange="-12 12"/>
  </actuator>

  <custom>
    <!-- Franka's documented joint velocity limits, rad/s -->
    <numeric name="velocity_limit" data="2.175 2.175 2.175 2.175 2.61 2.61 2.61"/>
  </custom>
</mujoco>
