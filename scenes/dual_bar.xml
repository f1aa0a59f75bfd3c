<!--
  Experiment 1 of the paper: two PUMA 560 arms rigidly holding a bar, free motion (the bar
  descends 0.12 m, or turns about the vertical through its centre). Arms, bar, grasps and
  placement are in _dual_bar_world.xml; see scenes/README.md for names and margins.
-->
<mujoco model="dual_bar">
  <asset>
    <!-- Used by _dual_bar_world.xml (declared here, not there: see its header). -->
    <model name="puma560" file="puma560.xml"/>
  </asset>
  <include file="_dual_bar_world.xml"/>

  <keyframe>
    <!-- qpos: left_j1..j6, right_j1..j6 (equal, by the half-turn symmetry), bar_free
         (position, quaternion w x y z). Satisfies both welds to round-off. -->
    <key name="home" qpos="0.2549374429188953 0.9777325694152781 -3.187754028661444 0 -0.9315711943436272 0
                           0.2549374429188953 0.9777325694152781 -3.187754028661444 0 -0.9315711943436272 0
                           0 0 0.7  1 0 0 0"/>
  </keyframe>
</mujoco>
