<!--
  Shared part of the three-arm scenes (triple_*.xml; not a scene by itself): three PUMA 560
  arms (puma560.xml attached three times, prefixes a_ / b_ / c_) standing at 120 deg round
  a plate centred at (0, 0, 0.70). The including scene adds the plate (body `bar`, the
  plant's name for the object), its grasp sites, the grasps (equalities) and the key.

  Placement (scenes/_placement.py, `python -m scenes._placement --triple`): every arm has
  the geometry of the dual scenes' left arm, turned about world Z, so all three share its
  home joint angles and its margins over the descent:
    arm a: base at radius 0.945 m, azimuth -90 deg, yaw +90 deg (x0 towards the centre)
    arm b: azimuth  30 deg, yaw 210 deg;  arm c: azimuth 150 deg, yaw 330 deg
    grasp points on the plate's rim (radius 0.35 m) at the same azimuths, 0.595 m from
    each base axis (as the bar ends in the dual scenes), hand pointing straight down.
  The including file must declare the arm model asset (see _dual_bar_world.xml's header).
-->
<mujoco>
  <!-- attach does not carry the child's <option> over: repeat puma560.xml's. -->
  <option timestep="1e-4" integrator="implicitfast" gravity="0 0 -9.81"/>

  <worldbody>
    <light name="top" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="2 2 0.05" contype="0" conaffinity="0" rgba="0.9 0.9 0.9 1"/>

    <frame name="a_mount" pos="0 -0.945 0" euler="0 0 90">
      <attach model="puma560" body="base" prefix="a_"/>
    </frame>
    <frame name="b_mount" pos="0.8183940065762945 0.4725 0" euler="0 0 210">
      <attach model="puma560" body="base" prefix="b_"/>
    </frame>
    <frame name="c_mount" pos="-0.8183940065762945 0.4725 0" euler="0 0 330">
      <attach model="puma560" body="base" prefix="c_"/>
    </frame>
  </worldbody>
</mujoco>
