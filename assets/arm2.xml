<!-- Planar 2-link arm in the vertical x-z plane: two uniform 0.5 m, 1 kg links on hinges about
     y, pointing up (+z) at q = 0, viscous damping 0.1 N.m.s per joint, two torque motors. -->
<mujoco model="arm2">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81"/>
  <worldbody>
    <geom name="base" type="cylinder" size="0.06 0.04" pos="0 0 0" euler="1.5707963 0 0"
          rgba="0.4 0.4 0.4 1" contype="0" conaffinity="0"/>
    <body name="link1" pos="0 0 0">
      <joint name="joint1" type="hinge" axis="0 1 0" damping="0.1"/>
      <inertial pos="0 0 0.25" mass="1" diaginertia="0.0208333 0.0208333 1e-4"/>
      <geom name="link1" type="capsule" fromto="0 0 0 0 0 0.5" size="0.03" mass="0"
            contype="0" conaffinity="0" rgba="0.2 0.4 0.8 1"/>
      <body name="link2" pos="0 0 0.5">
        <joint name="joint2" type="hinge" axis="0 1 0" damping="0.1"/>
        <inertial pos="0 0 0.25" mass="1" diaginertia="0.0208333 0.0208333 1e-4"/>
        <geom name="link2" type="capsule" fromto="0 0 0 0 0 0.5" size="0.025" mass="0"
              contype="0" conaffinity="0" rgba="0.85 0.25 0.2 1"/>
        <site name="tip" pos="0 0 0.5" size="0.03"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau1" joint="joint1" gear="1" ctrlrange="-30 30"/>
    <motor name="tau2" joint="joint2" gear="1" ctrlrange="-30 30"/>
  </actuator>
</mujoco>
