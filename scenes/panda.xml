<!--
  One Franka Emika Panda 7-DoF arm, torque controlled, its hand closed on the object.

  Kinematics and inertias: MuJoCo Menagerie's franka_emika_panda/panda_nohand.xml
  (Apache-2.0; body positions and orientations, joint axes and ranges, inertial frames,
  masses and full inertia tensors of link0 ... link7, written below unchanged), whose link
  parameters are the identification of Gaz, Cognetti, Oliva, Robuffo Giordano and De Luca,
  "Dynamic identification of the Franka Emika Panda robot with retrieval of feasible
  parameters using penalty-based optimization", IEEE RA-L 4(4), 2019. Body `link0` is the
  arm's base (fixed; a scene places it). Joint limits as Franka's data sheet (the same as
  Menagerie's): q1, q3, q5, q7 +-2.8973; q2 +-1.7628; q4 -3.0718 ... -0.0698;
  q6 -0.0175 ... 3.7525 rad.

  The hand: Menagerie's franka_emika_panda/hand.xml, fixed on the flange at link7's
  z = 0.107 m turned -45 degrees about z (mass 0.73 kg, its inertial frame and moments
  unchanged); its two fingers (0.015 kg each) are fixed bodies closed on a 22 mm bar
  (y = +-0.011 m at z = 0.0584 m), not joints.

  Torque limits (motors, gear 1, N m): Franka's data sheet, 87 for joints 1-4, 12 for
  joints 5-7. Armature 0.1 kg m^2 and viscous damping 1 N m s/rad on every joint:
  Menagerie's values (a modelling choice of that file, not a Franka figure; the reflected
  rotor inertias are not published). No Coulomb friction (Gaz et al. identify one, but
  the Panda's torque interface compensates it in the joint drives).

  Site `ft_mount` on the hand, between the fingertips 0.1034 m along the hand's z (Franka's
  flange-to-TCP distance of the Panda hand), with z along that axis (the approach) and x
  along the fingers' closing direction (the hand's y): where objimp_jax.scenes.builder
  mounts the wrist force/torque sensor and a grasp holds. Site `flange` is the flange
  (link7's axes at z = 0.107 m, where Menagerie's attachment_site is): frame 7 of the
  Robotics Toolbox's modified-DH Panda (tests/test_panda.py). Geometry: capsules for looks
  only (no collisions, no mass). No keyframe (a scene's builder solves each arm's home);
  Menagerie's home posture is q = (0, 0, 0, -1.57079, 0, 1.57079, -0.7853), the hand
  pointing down in front of the base.
-->
<mujoco model="panda">
  <compiler angle="radian"/>
  <option timestep="1e-4" integrator="implicitfast" gravity="0 0 -9.81"/>

  <default>
    <default class="panda">
      <geom type="capsule" contype="0" conaffinity="0" group="1" density="0" rgba="0.9 0.92 0.93 1"/>
      <joint type="hinge" axis="0 0 1" limited="true" range="-2.8973 2.8973" armature="0.1" damping="1"/>
      <motor gear="1" ctrllimited="true"/>
    </default>
  </default>

  <worldbody>
    <body name="link0" childclass="panda">
      <inertial mass="0.629769" pos="-0.041018 -0.00014 0.049974"
                fullinertia="0.00315 0.00388 0.004285 8.2904e-7 0.00015 8.2299e-6"/>
      <geom type="cylinder" fromto="0 0 0  0 0 0.14" size="0.06"/>
      <body name="link1" pos="0 0 0.333">
        <inertial mass="4.970684" pos="0.003875 0.002081 -0.04762"
                  fullinertia="0.70337 0.70661 0.0091170 -0.00013900 0.0067720 0.019169"/>
        <joint name="joint1"/>
        <geom fromto="0 0 -0.19  0 0 0" size="0.055"/>
        <body name="link2" quat="1 -1 0 0">
          <inertial mass="0.646926" pos="-0.003141 -0.02872 0.003495"
                    fullinertia="0.0079620 2.8110e-2 2.5995e-2 -3.925e-3 1.0254e-2 7.04e-4"/>
          <joint name="joint2" range="-1.7628 1.7628"/>
          <geom fromto="0 0 -0.06  0 0 0.06" size="0.055"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0">
            <joint name="joint3"/>
            <inertial mass="3.228604" pos="2.7518e-2 3.9252e-2 -6.6502e-2"
                      fullinertia="3.7242e-2 3.6155e-2 1.083e-2 -4.761e-3 -1.1396e-2 -1.2805e-2"/>
            <geom fromto="0 0 -0.25  0 0 0" size="0.05"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0">
              <inertial mass="3.587895" pos="-5.317e-2 1.04419e-1 2.7454e-2"
                        fullinertia="2.5853e-2 1.9552e-2 2.8323e-2 7.796e-3 -1.332e-3 8.641e-3"/>
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <geom fromto="0 0 0  -0.0825 0.2 0" size="0.05"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
                <inertial mass="1.225946" pos="-1.1953e-2 4.1065e-2 -3.8437e-2"
                          fullinertia="3.5549e-2 2.9474e-2 8.627e-3 -2.117e-3 -4.037e-3 2.29e-4"/>
                <joint name="joint5"/>
                <geom fromto="0 0 -0.2  0 0 0" size="0.045"/>
                <body name="link6" quat="1 1 0 0">
                  <inertial mass="1.666555" pos="6.0149e-2 -1.4117e-2 -1.0517e-2"
                            fullinertia="1.964e-3 4.354e-3 5.433e-3 1.09e-4 -1.158e-3 3.41e-4"/>
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <geom fromto="0 0 0  0.088 0 0" size="0.04"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0">
                    <inertial mass="7.35522e-01" pos="1.0517e-2 -4.252e-3 6.1597e-2"
                              fullinertia="1.2516e-2 1.0027e-2 4.815e-3 -4.28e-4 -1.196e-3 -7.41e-4"/>
                    <joint name="joint7"/>
                    <geom type="cylinder" fromto="0 0 0.05  0 0 0.107" size="0.038" rgba="0.25 0.25 0.25 1"/>
                    <site name="flange" pos="0 0 0.107" size="0.005"/>
                    <body name="hand" pos="0 0 0.107" quat="0.9238795325112867 0 0 -0.3826834323650898">
                      <inertial mass="0.73" pos="-0.01 0 0.03" diaginertia="0.001 0.0025 0.0017"/>
                      <geom fromto="0 -0.09 0.03  0 0.09 0.03" size="0.03"/>
                      <site name="ft_mount" pos="0 0 0.1034" quat="0.7071067811865476 0 0 0.7071067811865476" size="0.01"/>
                      <body name="left_finger" pos="0 0.011 0.0584">
                        <inertial mass="0.015" pos="0 0 0" diaginertia="2.375e-6 2.375e-6 7.5e-7"/>
                        <geom fromto="0 0.008 0  0 0.008 0.05" size="0.008" rgba="0.25 0.25 0.25 1"/>
                      </body>
                      <body name="right_finger" pos="0 -0.011 0.0584">
                        <inertial mass="0.015" pos="0 0 0" diaginertia="2.375e-6 2.375e-6 7.5e-7"/>
                        <geom fromto="0 -0.008 0  0 -0.008 0.05" size="0.008" rgba="0.25 0.25 0.25 1"/>
                      </body>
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
    <motor name="joint1" class="panda" joint="joint1" ctrlrange="-87 87"/>
    <motor name="joint2" class="panda" joint="joint2" ctrlrange="-87 87"/>
    <motor name="joint3" class="panda" joint="joint3" ctrlrange="-87 87"/>
    <motor name="joint4" class="panda" joint="joint4" ctrlrange="-87 87"/>
    <motor name="joint5" class="panda" joint="joint5" ctrlrange="-12 12"/>
    <motor name="joint6" class="panda" joint="joint6" ctrlrange="-12 12"/>
    <motor name="joint7" class="panda" joint="joint7" ctrlrange="-12 12"/>
  </actuator>

</mujoco>
