<!--
  A grasp set the law refuses (a test scene): the two arms and the bar of dual_bar.xml,
  but each hand holds the bar by a point contact with friction (connect equalities: force,
  no moment). Two point contacts cannot exert a moment about the line through them, the
  bar's axis, so `objimp_jax.plant.load_scene` refuses the scene with the law's rank
  message ("... it cannot turn the object about the axis along (0, 1, 0) through
  (0, 0, 0)"). Placement as _dual_bar_world.xml, written out here because that fragment
  carries the welds.
-->
<mujoco model="dual_point_bad">
  <asset>
    <model name="puma560" file="puma560.xml"/>
  </asset>
  <option timestep="1e-4" integrator="implicitfast" gravity="0 0 -9.81"/>

  <worldbody>
    <frame name="left_mount" pos="0 -1.085 0" euler="0 0 90">
      <attach model="puma560" body="base" prefix="left_"/>
    </frame>
    <frame name="right_mount" pos="0 1.085 0" euler="0 0 -90">
      <attach model="puma560" body="base" prefix="right_"/>
    </frame>
    <body name="bar" pos="0 0 0.70">
      <freejoint name="bar_free"/>
      <inertial pos="0 0 0" mass="0.5" diaginertia="0.04 0.001 0.04"/>
      <geom name="bar_geom" type="capsule" fromto="0 -0.475 0  0 0.475 0" size="0.015"
            contype="0" conaffinity="0" rgba="0.2 0.4 0.8 1"/>
      <site name="grasp_left" pos="0 -0.49 0" quat="0 0.7912600312001042 -0.6114798140782818 0" size="0.012"/>
      <site name="grasp_right" pos="0 0.49 0" quat="0 0.6114798140782818 0.7912600312001042 0" size="0.012"/>
    </body>
  </worldbody>

  <equality>
    <connect name="connect_left" site1="grasp_left" site2="left_ft" solref="0.002 1" solimp="0.99 0.999 0.001"/>
    <connect name="connect_right" site1="grasp_right" site2="right_ft" solref="0.002 1" solimp="0.99 0.999 0.001"/>
  </equality>

  <keyframe>
    <key name="home" qpos="0.2549374429188953 0.9777325694152781 -3.187754028661444 0 -0.9315711943436272 0
                           0.2549374429188953 0.9777325694152781 -3.187754028661444 0 -0.9315711943436272 0
                           0 0 0.7  1 0 0 0"/>
  </keyframe>
</mujoco>
