<!--
  Shared part of dual_bar.xml and dual_bar_scale.xml (included by both; not a scene by
  itself): two PUMA 560 arms (puma560.xml attached twice, prefixes left_ / right_) rigidly
  holding one bar along world Y.

  Placement (chosen by scenes/_placement.py; see scenes/README.md):
    left base  at (0, -1.085, 0), yaw +90 deg (its x0 points along +Y, towards the bar)
    right base at (0, +1.085, 0), yaw -90 deg (the left one turned half a turn about Z)
    bar centre at (0, 0, 0.70), bar along world Y; bar ends (grasp points) at y = -/+0.49
    hand pointing straight down (ft z axis = -Z), its x axis at yaw -75.39 deg (left),
    which puts q6 = 0 at home; IK branch elbow up, no wrist flip.
  The scene is symmetric under a half turn about world Z, so both arms have the same joint
  angles at home and along the whole task. Over the task (bar down 0 ... 0.17 m, combined
  with turns of -0.35 ... 0.35 rad about the vertical through its centre) the margins are:
    min singular value of the 6x6 wrist Jacobian  0.229 (at home 0.246)
    min distance of any joint to its limit        41.3 deg (joint 3; joint 5: 42.4 deg)
    q5 stays in -57.6 ... -36.6 deg (wrist singularity at 0).

  The including file must declare the arm model asset, <model name="puma560"
  file="puma560.xml"/>: declared in here, mujoco 4.0.1 resolves its file against the
  including file's directory twice ("scenes/scenes/puma560.xml") when the scene is loaded by
  a relative path. Angles in degrees (the MJCF default).
-->
<mujoco>
  <!-- attach does not carry the child's <option> over: repeat puma560.xml's. -->
  <option timestep="1e-4" integrator="implicitfast" gravity="0 0 -9.81"/>

  <worldbody>
    <light name="top" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="2 2 0.05" contype="0" conaffinity="0" rgba="0.9 0.9 0.9 1"/>

    <frame name="left_mount" pos="0 -1.085 0" euler="0 0 90">
      <attach model="puma560" body="base" prefix="left_"/>
    </frame>
    <frame name="right_mount" pos="0 1.085 0" euler="0 0 -90">
      <attach model="puma560" body="base" prefix="right_"/>
    </frame>

    <!-- The bar of the paper's experiments: m = 0.5 kg, I = diag(0.04, 0.001, 0.04) about
         its centre, 0.98 m long along its own y axis (body frame = principal axes). -->
    <body name="bar" pos="0 0 0.70">
      <freejoint name="bar_free"/>
      <inertial pos="0 0 0" mass="0.5" diaginertia="0.04 0.001 0.04"/>
      <!-- Capsule, radius 15 mm, ends at y = -/+0.49. contype 2 / conaffinity 0: it touches
           only geoms whose conaffinity has bit 2 (the scale pad), never the arms. Contact
           parameters equal to the pad's, since MuJoCo mixes the two geoms' values. -->
      <geom name="bar_geom" type="capsule" fromto="0 -0.475 0  0 0.475 0" size="0.015"
            contype="2" conaffinity="0" condim="1" friction="0.8 0.005 0.0001"
            solref="0.002 1" solimp="0.95 0.99 0.001" rgba="0.2 0.4 0.8 1"/>
      <site name="bar_centre" pos="0 0 0" size="0.01"/>
      <!-- Grasp frames at the bar ends, oriented as the arm's `ft` site at home, so that at
           home sensor frame and grasp frame coincide (quaternions from _placement.py). -->
      <site name="grasp_left" pos="0 -0.49 0" quat="0 0.7912600312001042 -0.6114798140782818 0" size="0.012"/>
      <site name="grasp_right" pos="0 0.49 0" quat="0 0.6114798140782818 0.7912600312001042 0" size="0.012"/>
    </body>
  </worldbody>

  <equality>
    <!-- Rigid grasps. body1 = bar, body2 = the arm's ft_sensor body; relpose = pose of the
         sensor body in the bar frame = the grasp site's pos/quat, anchor = sensor origin. So
         the weld holds the ft frame on the grasp frame, and home is constraint-free.
         solref 0.002 s, damping ratio 1: stiff, yet 20 time steps of 1e-4 s (MuJoCo wants
         the time constant >= 2 dt). solimp 0.99 ... 0.999 over 1 mm: little leak of softness. -->
    <weld name="weld_left" body1="bar" body2="left_ft_sensor"
          relpose="0 -0.49 0  0 0.7912600312001042 -0.6114798140782818 0" anchor="0 0 0"
          solref="0.002 1" solimp="0.99 0.999 0.001"/>
    <weld name="weld_right" body1="bar" body2="right_ft_sensor"
          relpose="0 0.49 0  0 0.6114798140782818 0.7912600312001042 0" anchor="0 0 0"
          solref="0.002 1" solimp="0.99 0.999 0.001"/>
  </equality>
</mujoco>
