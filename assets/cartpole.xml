<!-- Cart-pole: a 1 kg cart on a horizontal slider and a 0.1 kg, 1 m pole (uniform rod) on a
     hinge, upright at q_pole = 0. A force motor drives the cart; the pole is unactuated.
     Viscous damping on both joints is the default friction the LHS does not know. -->
<mujoco model="cartpole">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81"/>
  <worldbody>
    <geom name="rail" type="box" size="2.5 0.02 0.02" pos="0 0 0" rgba="0.4 0.4 0.4 1"
          contype="0" conaffinity="0"/>
    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" damping="0.1"/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
      <geom name="cart" type="box" size="0.15 0.1 0.06" mass="0" contype="0" conaffinity="0"
            rgba="0.2 0.4 0.8 1"/>
      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" axis="0 1 0" damping="0.01"/>
        <inertial pos="0 0 0.5" mass="0.1" diaginertia="0.0083333 0.0083333 1e-6"/>
        <geom name="pole" type="capsule" fromto="0 0 0 0 0 1" size="0.02" mass="0"
              contype="0" conaffinity="0" rgba="0.85 0.25 0.2 1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="force" joint="slider" gear="1" ctrlrange="-20 20"/>
  </actuator>
</mujoco>
