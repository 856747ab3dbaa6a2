<!--
  Jumping monopod: a Solo-12 left-front leg (HAA about x, HFE and KFE about y) on a base that
  translates on three passive prismatic joints. Joint origins, masses, CoMs and full inertia
  tensors follow the authors' URDF (reference-implementation.md §1); every body has an explicit
  <inertial> so that tools which ignore geom masses (Pinocchio) read the same robot.
  Only two contacts exist: foot-ground and foot-platform (explicit <pair>s, all else disabled).
-->
<mujoco model="jumpleg">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler" solver="Newton"
          iterations="100" ls_iterations="50" cone="pyramidal" jacobian="dense">
    <flag eulerdamp="disable"/>
  </option>

  <default>
    <geom contype="0" conaffinity="0"/>
    <joint damping="0" armature="0"/>
  </default>

  <worldbody>
    <light pos="0 -1 2" dir="0 0.5 -1" directional="true"/>
    <geom name="ground" type="plane" size="3 3 0.1" friction="1 0.005 0.0001" rgba="0.85 0.85 0.85 1"/>

    <body name="fake_link1">
      <inertial pos="0 0 0" mass="1e-5" diaginertia="5.8083e-4 3.0833e-5 5.9083e-4"/>
      <joint name="base_x_joint" type="slide" axis="1 0 0"/>
      <body name="fake_link2">
        <inertial pos="0 0 0" mass="1e-5" diaginertia="5.8083e-4 3.0833e-5 5.9083e-4"/>
        <joint name="base_y_joint" type="slide" axis="0 1 0"/>
        <body name="base_link">
          <joint name="base_z_joint" type="slide" axis="0 0 1"/>
          <!-- trunk, rigidly attached to base_link -->
          <inertial pos="0 0 0" mass="1.16115091" diaginertia="0.00578574 0.01938108 0.02476124"/>
          <geom name="trunk" type="box" size="0.025 0.025 0.025" rgba="0.3 0.3 0.35 1" mass="0"/>
          <site name="base" pos="0 0 0" size="0.005"/>
          <body name="lf_hip_assembly">
            <inertial pos="-0.078707 0.01 0" mass="0.14853845"
                      fullinertia="3.024e-5 4.1193e-4 4.1107e-4 4.671e-5 0 0"/>
            <joint name="lf_haa_joint" axis="1 0 0" range="-1.30899694 2.44346095"/>
            <body name="lf_upper_leg" pos="0 0.014 0">
              <inertial pos="1.377e-5 0.01935853 -0.078707" mass="0.14853845"
                        fullinertia="4.1107e-4 4.1193e-4 3.024e-5 0 0 4.671e-5"/>
              <joint name="lf_hfe_joint" axis="0 1 0" range="-1.5 1.5"/>
              <geom type="capsule" fromto="0 0.0195 0 0 0.0195 -0.16" size="0.012" rgba="0.6 0.6 0.65 1" mass="0"/>
              <body name="lf_lower_leg" pos="0 0.03745 -0.16">
                <inertial pos="0 0.00787644 -0.08928215" mass="0.03070001"
                          fullinertia="1.2024e-4 1.2029e-4 2.16e-6 0 0 3.05e-6"/>
                <joint name="lf_kfe_joint" axis="0 1 0" range="-6.45771823 6.45771823"/>
                <geom type="capsule" fromto="0 0.008 0 0 0.008 -0.16" size="0.008" rgba="0.6 0.6 0.65 1" mass="0"/>
                <body name="lf_foot" pos="0 0.008 -0.16">
                  <inertial pos="0 0 3.5767e-4" mass="0.00693606" diaginertia="5.7e-7 8.4e-7 5.3e-7"/>
                  <geom name="foot" type="sphere" size="0.016" friction="1 0.005 0.0001" rgba="0.9 0.3 0.2 1" mass="0"/>
                  <site name="foot" pos="0 0 0" size="0.004"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- Landing platform: hidden below the ground until the apex of each jump. -->
    <body name="platform" mocap="true" pos="-0.01303 0.00229 -0.04748">
      <geom name="platform" type="box" size="0.05 0.05 0.005" mass="0" friction="1 0.005 0.0001" rgba="0.2 0.5 0.8 1"/>
    </body>
  </worldbody>

  <contact>
    <pair geom1="foot" geom2="ground" condim="3" friction="1 1" solref="0.003 1"/>
    <pair geom1="foot" geom2="platform" condim="3" friction="1 1" solref="0.003 1"/>
  </contact>

  <actuator>
    <motor name="lf_haa" joint="lf_haa_joint" ctrlrange="-8 8"/>
    <motor name="lf_hfe" joint="lf_hfe_joint" ctrlrange="-8 8"/>
    <motor name="lf_kfe" joint="lf_kfe_joint" ctrlrange="-8 8"/>
  </actuator>

</mujoco>
