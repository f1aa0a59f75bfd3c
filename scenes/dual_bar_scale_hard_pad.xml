<!--
  The previous scale of experiment 2 (dual_bar_scale.xml has the one fig5 runs on): the same
  spring scale with a flat, stiff pad. Experiment 2 of the paper: the two arms and the bar of dual_bar.xml (shared through
  _dual_bar_world.xml) plus a compliant scale under the bar, which the bar is lowered onto
  and pressed against (commanded 10 N along Z).

  The scale: a spring scale, a 0.2 kg platform on a vertical slide with a 2000 N/m spring
  (5 mm per 10 N), damping 40 N s/m (critical for the platform alone: 2 sqrt(k m) = 40),
  springref = (m g) / k so that it rests at slide position 0 under gravity. Why this soft:
  the paper's gains make the bar behave like an ideal 1 kg object with k_v = 18 N s/m,
  updated every 2.2 ms; pressing on an environment much stiffer than about 1e4 N/m that
  loop chatters (the bar bounces on and off: measured here with 1e5 N/m), softer ones it
  tracks the commanded force. A real spring scale is this soft. Its child `scale_pad` (1e-6 kg, welded to the
  platform, no joint) carries the contact box; the FORCE sensor `scale_force` on site
  `scale_site` reads the force between platform and pad, i.e. the contact force on the pad,
  like a load cell: it is the force that the platform exerts on the pad, in the site frame
  (world axes), so a bar pressing down with N newtons reads (0, 0, +N).

  Heights: bar centre 0.70, bar radius 0.015, so its lowest point is at 0.685; pad top at
  0.56, 0.125 m below it. Contact: bar (contype 2) against pad (conaffinity 2) only, condim
  1 (frictionless: the pan passes only the normal force, like a scale pan on a parallel
  guide; with friction 0.8 the sticking contact is a stiff lateral environment and the
  paper's force loop chattered sideways, measured here), solref 0.002 s / damping ratio 1
  (stiff, 20 steps of 1e-4 s).
-->
<mujoco model="dual_bar_scale_hard_pad">
  <asset>
    <!-- Used by _dual_bar_world.xml (declared here, not there: see its header). -->
    <model name="puma560" file="puma560.xml"/>
  </asset>
  <include file="_dual_bar_world.xml"/>

  <worldbody>
    <!-- Scale housing, looks only. -->
    <geom name="scale_housing" type="box" pos="0 0 0.27" size="0.12 0.12 0.27"
          contype="0" conaffinity="0" rgba="0.35 0.35 0.35 1"/>
    <!-- Platform centre 0.55 (half height 0.005) at rest. -->
    <body name="scale_platform" pos="0 0 0.55">
      <joint name="scale_slide" type="slide" axis="0 0 1" stiffness="2000" damping="40"
             springref="9.81004905e-04"/>
      <inertial pos="0 0 0" mass="0.2" diaginertia="0.002 0.002 0.004"/>
      <body name="scale_pad" pos="0 0 0">
        <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-10 1e-10 1e-10"/>
        <!-- Pad top at 0.55 + 0.01 = 0.56. -->
        <geom name="scale_pad_geom" type="box" pos="0 0 0.005" size="0.10 0.02 0.005"
              contype="0" conaffinity="2" condim="1" friction="0.8 0.005 0.0001"
              solref="0.002 1" solimp="0.95 0.99 0.001" rgba="0.8 0.3 0.2 1"/>
        <site name="scale_site" pos="0 0 0.01" size="0.01"/>
      </body>
    </body>
  </worldbody>

  <sensor>
    <force name="scale_force" site="scale_site"/>
  </sensor>

  <keyframe>
    <!-- qpos: left_j1..j6, right_j1..j6, bar_free (position, quaternion w x y z),
         scale_slide. Arms and bar as in dual_bar.xml; scale at rest. -->
    <key name="home" qpos="0.2549374429188953 0.9777325694152781 -3.187754028661444 0 -0.9315711943436272 0
                           0.2549374429188953 0.9777325694152781 -3.187754028661444 0 -0.9315711943436272 0
                           0 0 0.7  1 0 0 0
                           0"/>
  </keyframe>
</mujoco>
