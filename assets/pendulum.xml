<!-- The paper's inverted pendulum (Sec. 4): a point mass m = 1 kg at l = 1 m from a hinge,
     upright at q = 0 (V = m g l cos q), viscous damping c = 0.1 N.m.s, one torque motor.
     The tiny rotational inertia keeps MuJoCo's mass matrix positive; M = m l^2 + 1e-8. -->
<mujoco model="pendulum">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <worldbody>
    <geom name="base" type="box" size="0.05 0.05 0.05" pos="0 0 0" rgba="0.4 0.4 0.4 1"
          contype="0" conaffinity="0"/>
    <body name="pole" pos="0 0 0">
      <joint name="hinge" type="hinge" axis="0 1 0" damping="0.1"/>
      <inertial pos="0 0 1" mass="1" diaginertia="1e-8 1e-8 1e-8"/>
      <geom name="rod" type="capsule" fromto="0 0 0 0 0 1" size="0.015" mass="0"
            contype="0" conaffinity="0" rgba="0.7 0.7 0.7 1"/>
      <geom name="bob" type="sphere" pos="0 0 1" size="0.06" mass="0"
            contype="0" conaffinity="0" rgba="0.85 0.25 0.2 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="torque" joint="hinge" gear="1" ctrlrange="-15 15"/>
  </actuator>
</mujoco>
