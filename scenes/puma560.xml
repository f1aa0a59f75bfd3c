<!--
  One PUMA 560, following shared/puma560/PARAMETERS.md (Corke's Robotics Toolbox for Python
  1.5.0, roboticstoolbox.models.DH.Puma560; dynamics from Corke and Armstrong-Helouvry 1994).

  Frames. Standard DH. Body `base` is DH frame 0 (the pedestal is included in d1); body
  `linkI` IS DH frame I, so the toolbox's link masses, centres of mass and inertias (about
  the COM, in the link frame) are written below unchanged. With theta = 0 the body sits at
  Tz(d) Tx(a) Rx(alpha) in its parent; its hinge turns about the parent's z axis, which in
  the child's own frame is axis (0, sin alpha, cos alpha) through the point
  -Rx(alpha)^T (a, 0, d) (any point on that line; we give the simplest).

  Joint side drive: armature = Jm G^2, damping = B G^2 (viscous).
  Coulomb friction: MuJoCo's frictionloss is SYMMETRIC (one magnitude for both directions),
  whereas the toolbox's Coulomb friction is ASYMMETRIC (Tc+ != -Tc-). We use the mean
  magnitude, frictionloss = |G| (Tc+ - Tc-) / 2.

  Motors m1..m6: joint torques, gear 1, limits from the Webots Puma560 model
  (97.6, 186.4, 89.4, 24.2, 20.1, 21.3 N m); the toolbox itself gives none.

  Checked against the toolbox by tests/test_scene_puma.py (M(q), gravity, Coriolis, FK).
-->
<mujoco model="puma560">
  <compiler angle="degree"/>

  <!-- 1e-4 s: the welds and contacts of the multi-arm scenes use 2 ms time constants,
       which need dt well below them. implicitfast treats the joint damping implicitly. -->
  <option timestep="1e-4" integrator="implicitfast" gravity="0 0 -9.81"/>

  <default>
    <!-- Looks only: never collides, carries no mass (every body has an explicit inertial). -->
    <default class="visual">
      <geom type="capsule" contype="0" conaffinity="0" group="1" density="0" rgba="0.75 0.75 0.78 1"/>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0">
      <!-- Pedestal, static. -->
      <geom class="visual" type="cylinder" fromto="0 0 0  0 0 0.55" size="0.1" rgba="0.3 0.3 0.35 1"/>

      <!-- Link 1: d = 0.67183, a = 0, alpha = +90. Toolbox: m = 0, I = diag(0, 0.35, 0).
           Only the moment about the joint-1 axis (y1) acts, so a small mass at the frame
           origin (on the axis, which is fixed in space) and a physical inertia with the same
           axial moment, diag(0.175, 0.35, 0.175), give exactly the same dynamics. -->
      <body name="link1" pos="0 0 0.67183" euler="90 0 0">
        <joint name="j1" type="hinge" pos="0 0 0" axis="0 1 0" limited="true" range="-160 160"
               armature="0.784029968642" damping="5.8018217679508" frictionloss="25.9836065"/>
        <inertial pos="0 0 0" mass="1e-3" diaginertia="0.175 0.35 0.175"/>
        <geom class="visual" type="cylinder" fromto="0 -0.12 0  0 0.02 0" size="0.09"/>
        <geom class="visual" fromto="0 0 -0.02  0 0 0.2" size="0.08"/>

        <!-- Link 2: d = 0, a = 0.4318, alpha = 0. -->
        <body name="link2" pos="0.4318 0 0">
          <joint name="j2" type="hinge" pos="-0.4318 0 0" axis="0 0 1" limited="true" range="-45 225"
                 armature="2.324814845" damping="9.496868641825" frictionloss="10.6197775"/>
          <inertial pos="-0.3638 0.006 0.2275" mass="17.4" diaginertia="0.13 0.524 0.539"/>
          <geom class="visual" fromto="-0.4318 0 0.2  0 0 0.2" size="0.07"/>
          <geom class="visual" fromto="0 0 0.05  0 0 0.2" size="0.06"/>

          <!-- Link 3: d = 0.15005, a = 0.0203, alpha = -90. Toolbox I = diag(0.066, 0.086,
               0.0125) breaks the triangle inequality (0.066 + 0.0125 < 0.086). y3 is the
               joint-3 axis and link 3 turns about it at exactly -(q2' + q3'), so the body keeps
               Iyy = 0.078 (physical) and the excess 0.008 rides on tendon `j23_excess` below
               (armature over q2 + q3). -->
          <body name="link3" pos="0.0203 0 0.15005" euler="-90 0 0">
            <joint name="j3" type="hinge" pos="-0.0203 0 0" axis="0 -1 0" limited="true" range="-225 45"
                   armature="0.576873331938" damping="3.9804259903722" frictionloss="6.36419655"/>
            <inertial pos="-0.0203 -0.0141 0.070" mass="4.8" diaginertia="0.066 0.078 0.0125"/>
            <geom class="visual" fromto="0 0 -0.05  0 0 0.38" size="0.05"/>

            <!-- Link 4: d = 0.4318, a = 0, alpha = +90. -->
            <body name="link4" pos="0 0 0.4318" euler="90 0 0">
              <joint name="j4" type="hinge" pos="0 0 0" axis="0 1 0" limited="true" range="-110 170"
                     armature="0.190790626123680" damping="0.411645229697152" frictionloss="1.06831142"/>
              <inertial pos="0 0.019 0" mass="0.82" diaginertia="1.8e-3 1.3e-3 1.8e-3"/>
              <geom class="visual" fromto="0 0.04 0  0 -0.04 0" size="0.04"/>

              <!-- Link 5: d = 0, a = 0, alpha = -90. -->
              <body name="link5" pos="0 0 0" euler="-90 0 0">
                <joint name="j5" type="hinge" pos="0 0 0" axis="0 -1 0" limited="true" range="-100 100"
                       armature="0.170706291657" damping="0.427283020935400" frictionloss="0.85444524"/>
                <inertial pos="0 0 0" mass="0.34" diaginertia="0.3e-3 0.4e-3 0.3e-3"/>
                <geom class="visual" type="sphere" size="0.04"/>

                <!-- Link 6: d = 0, a = 0, alpha = 0. The toolbox's end frame is the wrist
                     centre (d6 = 0). -->
                <body name="link6" pos="0 0 0">
                  <joint name="j6" type="hinge" pos="0 0 0" axis="0 0 1" limited="true" range="-266 266"
                         armature="0.194064505668" damping="0.2158232532732" frictionloss="0.55443978"/>
                  <inertial pos="0 0 0.032" mass="0.09" diaginertia="0.15e-3 0.15e-3 0.04e-3"/>
                  <geom class="visual" fromto="0 0 0  0 0 0.05" size="0.025"/>
                  <site name="wrist" pos="0 0 0" size="0.01"/>

                  <!-- Flange, 0.056 m along z6, and the wrist force/torque sensor on it. Both
                       nearly massless (1e-7 kg) so that M(q) stays the toolbox's (to ~1e-7, relative);
                       a grasp is welded to `ft_sensor`, so `ft_force`/`ft_torque` read the
                       wrench that the flange exerts on the sensor body, in the `ft` frame. -->
                  <body name="flange" pos="0 0 0.056">
                    <inertial pos="0 0 0" mass="1e-7" diaginertia="1e-11 1e-11 1e-11"/>
                    <geom class="visual" type="cylinder" fromto="0 0 -0.006  0 0 0" size="0.035"
                          rgba="0.2 0.2 0.2 1"/>
                    <body name="ft_sensor" pos="0 0 0">
                      <inertial pos="0 0 0" mass="1e-7" diaginertia="1e-11 1e-11 1e-11"/>
                      <geom class="visual" type="cylinder" fromto="0 0 0  0 0 0.03" size="0.04"
                            rgba="0.85 0.55 0.1 1"/>
                      <site name="ft" pos="0 0 0" size="0.012"/>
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

  <tendon>
    <!-- Link 3's excess axial inertia (0.086 - 0.078) as armature on q2 + q3: adds
         0.008 [0 1 1 0 0 0]^T [0 1 1 0 0 0] to M(q), exactly the missing term. -->
    <fixed name="j23_excess" armature="0.008">
      <joint joint="j2" coef="1"/>
      <joint joint="j3" coef="1"/>
    </fixed>
  </tendon>

  <actuator>
    <motor name="m1" joint="j1" gear="1" ctrllimited="true" ctrlrange="-97.6 97.6"/>
    <motor name="m2" joint="j2" gear="1" ctrllimited="true" ctrlrange="-186.4 186.4"/>
    <motor name="m3" joint="j3" gear="1" ctrllimited="true" ctrlrange="-89.4 89.4"/>
    <motor name="m4" joint="j4" gear="1" ctrllimited="true" ctrlrange="-24.2 24.2"/>
    <motor name="m5" joint="j5" gear="1" ctrllimited="true" ctrlrange="-20.1 20.1"/>
    <motor name="m6" joint="j6" gear="1" ctrllimited="true" ctrlrange="-21.3 21.3"/>
  </actuator>

  <sensor>
    <!-- Wrench exerted by the flange on the sensor body (and what it carries), in frame `ft`. -->
    <force name="ft_force" site="ft"/>
    <torque name="ft_torque" site="ft"/>
  </sensor>
</mujoco>
