<!--
Two Pandas pressing the bar on a spring scale.
Built by scenes/build_panda.py (python -m objimp_jax.scenes.build_panda) with
objimp_jax.scenes.builder from scenes/panda.xml; do not edit by hand. See scenes/README.md.

Two Franka Emika Pandas (7 joints): left base at (-0.55, 0, 0), right base at (0.55, 0, 0)
turned half a turn about Z. Bar along X, centre (0, 0, 0.35), m = 0.4 kg,
I = diag(2.42e-05, 0.005345433, 0.005345433) kg m^2 about its centre, held rigidly 0.1 m either side of its centre,
each hand pointing down. Home: both arms at the same joint angles (the half-turn symmetry).
Scale: dual_bar_scale.xml's spring (2000 N/m, 40 N s/m, 0.2 kg platform), pad top at
z = 0.289, 0.05 m below the bar's lowest point at home, narrow along the bar.
-->
<mujoco model="panda_scale">
  <compiler angle="radian"/>

  <option timestep="0.0001" integrator="implicitfast"/>

  <default>
    <default class="left_main">
      <default class="left_panda">
        <joint range="-2.8973 2.8973" armature="0.1" damping="1" limited="true"/>
        <geom type="capsule" contype="0" conaffinity="0" group="1" rgba="0.9 0.92 0.93 1" density="0"/>
        <general ctrllimited="true"/>
      </default>
    </default>
    <default class="right_main">
      <default class="right_panda">
        <joint range="-2.8973 2.8973" armature="0.1" damping="1" limited="true"/>
        <geom type="capsule" contype="0" conaffinity="0" group="1" rgba="0.9 0.92 0.93 1" density="0"/>
        <general ctrllimited="true"/>
      </default>
    </default>
  </default>

  <worldbody>
    <geom name="floor" size="2 2 0.05" type="plane" contype="0" conaffinity="0" rgba="0.9 0.9 0.9 1"/>
    <geom name="scale_housing" size="0.04 0.07 0.137" pos="0 0 0.137" type="box" contype="0" conaffinity="0" rgba="0.35 0.35 0.35 1"/>
    <light name="top" pos="0 0 3" type="directional"/>
    <frame name="left_mount" pos="-0.55 0 0">
      <body name="left_base" childclass="left_panda">
        <inertial pos="-0.041018 -0.00014 0.049974" quat="0.00630474 0.751245 0.00741775 0.659952" mass="0.629769" diaginertia="0.00430465 0.00387984 0.00313051"/>
        <geom size="0.06 0.07" pos="0 0 0.07" quat="0 1 0 0" type="cylinder"/>
        <body name="left_link1" pos="0 0 0.333">
          <inertial pos="0.003875 0.002081 -0.04762" quat="0.711549 0.00634354 -0.0131122 0.702485" mass="4.97068" diaginertia="0.707137 0.703435 0.00852456"/>
          <joint name="left_j1"/>
          <geom size="0.055 0.095" pos="0 0 -0.095" quat="0 1 0 0"/>
          <body name="left_link2" quat="0.707107 -0.707107 0 0">
            <inertial pos="-0.003141 -0.02872 0.003495" quat="-0.168175 0.828366 -0.122878 0.520027" mass="0.646926" diaginertia="0.0310326 0.0283001 0.00273425"/>
            <joint name="left_j2" range="-1.7628 1.7628"/>
            <geom size="0.055 0.06" quat="0 1 0 0"/>
            <body name="left_link3" pos="0 -0.316 0" quat="0.707107 0.707107 0 0">
              <inertial pos="0.027518 0.039252 -0.066502" quat="0.662769 -0.00678333 0.252053 0.705096" mass="3.2286" diaginertia="0.0415014 0.0414793 0.00124635"/>
              <joint name="left_j3"/>
              <geom size="0.05 0.125" pos="0 0 -0.125" quat="0 1 0 0"/>
              <body name="left_link4" pos="0.0825 0 0" quat="0.707107 0.707107 0 0">
                <inertial pos="-0.05317 0.104419 0.027454" quat="0.65058 0.529822 -0.0962034 0.535518" mass="3.5879" diaginertia="0.0349596 0.0281483 0.0106201"/>
                <joint name="left_j4" range="-3.0718 -0.0698"/>
                <geom size="0.05 0.108174" pos="-0.04125 0.1 0" quat="0.707107 0.653677 0.269642 0"/>
                <body name="left_link5" pos="-0.0825 0.384 0" quat="0.707107 -0.707107 0 0">
                  <inertial pos="-0.011953 0.041065 -0.038437" quat="0.987313 -0.0121953 0.0719187 -0.141037" mass="1.22595" diaginertia="0.0367625 0.0288531 0.00803437"/>
                  <joint name="left_j5"/>
                  <geom size="0.045 0.1" pos="0 0 -0.1" quat="0 1 0 0"/>
                  <body name="left_link6" quat="0.707107 0.707107 0 0">
                    <inertial pos="0.060149 -0.014117 -0.010517" quat="0.101075 0.59332 0.0287227 0.798079" mass="1.66656" diaginertia="0.00584276 0.00431037 0.00159787"/>
                    <joint name="left_j6" range="-0.0175 3.7525"/>
                    <geom size="0.04 0.044" pos="0.044 0 0" quat="0.707107 0 -0.707107 0"/>
                    <body name="left_link7" pos="0.088 0 0" quat="0.707107 0.707107 0 0">
                      <inertial pos="0.010517 -0.004252 0.061597" quat="0.992939 -0.0762041 0.0733595 -0.0537067" mass="0.735522" diaginertia="0.0127345 0.0101055 0.00451803"/>
                      <joint name="left_j7"/>
                      <geom size="0.038 0.0285" pos="0 0 0.0785" quat="0 1 0 0" type="cylinder" rgba="0.25 0.25 0.25 1"/>
                      <site name="left_flange" pos="0 0 0.107"/>
                      <body name="left_hand" pos="0 0 0.107" quat="0.92388 0 0 -0.382683">
                        <inertial pos="-0.01 0 0.03" mass="0.73" diaginertia="0.001 0.0025 0.0017"/>
                        <geom size="0.03 0.09" pos="0 0 0.03" quat="0.707107 0.707107 0 0"/>
                        <site name="left_ft_mount" size="0.01" pos="0 0 0.1034" quat="0.707107 0 0 0.707107"/>
                        <body name="left_left_finger" pos="0 0.011 0.0584">
                          <inertial pos="0 0 0" mass="0.015" diaginertia="2.375e-06 2.375e-06 7.5e-07"/>
                          <geom size="0.008 0.025" pos="0 0.008 0.025" quat="0 1 0 0" rgba="0.25 0.25 0.25 1"/>
                        </body>
                        <body name="left_right_finger" pos="0 -0.011 0.0584">
                          <inertial pos="0 0 0" mass="0.015" diaginertia="2.375e-06 2.375e-06 7.5e-07"/>
                          <geom size="0.008 0.025" pos="0 -0.008 0.025" quat="0 1 0 0" rgba="0.25 0.25 0.25 1"/>
                        </body>
                        <body name="left_ft_sensor" pos="0 0 0.1034" quat="0.707107 0 0 0.707107">
                          <site name="left_ft" size="0.012"/>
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
    </frame>
    <frame name="right_mount" pos="0.55 0 0" quat="0 0 0 1">
      <body name="right_base" childclass="right_panda">
        <inertial pos="-0.041018 -0.00014 0.049974" quat="0.00630474 0.751245 0.00741775 0.659952" mass="0.629769" diaginertia="0.00430465 0.00387984 0.00313051"/>
        <geom size="0.06 0.07" pos="0 0 0.07" quat="0 1 0 0" type="cylinder"/>
        <body name="right_link1" pos="0 0 0.333">
          <inertial pos="0.003875 0.002081 -0.04762" quat="0.711549 0.00634354 -0.0131122 0.702485" mass="4.97068" diaginertia="0.707137 0.703435 0.00852456"/>
          <joint name="right_j1"/>
          <geom size="0.055 0.095" pos="0 0 -0.095" quat="0 1 0 0"/>
          <body name="right_link2" quat="0.707107 -0.707107 0 0">
            <inertial pos="-0.003141 -0.02872 0.003495" quat="-0.168175 0.828366 -0.122878 0.520027" mass="0.646926" diaginertia="0.0310326 0.0283001 0.00273425"/>
            <joint name="right_j2" range="-1.7628 1.7628"/>
            <geom size="0.055 0.06" quat="0 1 0 0"/>
            <body name="right_link3" pos="0 -0.316 0" quat="0.707107 0.707107 0 0">
              <inertial pos="0.027518 0.039252 -0.066502" quat="0.662769 -0.00678333 0.252053 0.705096" mass="3.2286" diaginertia="0.0415014 0.0414793 0.00124635"/>
              <joint name="right_j3"/>
              <geom size="0.05 0.125" pos="0 0 -0.125" quat="0 1 0 0"/>
              <body name="right_link4" pos="0.0825 0 0" quat="0.707107 0.707107 0 0">
                <inertial pos="-0.05317 0.104419 0.027454" quat="0.65058 0.529822 -0.0962034 0.535518" mass="3.5879" diaginertia="0.0349596 0.0281483 0.0106201"/>
                <joint name="right_j4" range="-3.0718 -0.0698"/>
                <geom size="0.05 0.108174" pos="-0.04125 0.1 0" quat="0.707107 0.653677 0.269642 0"/>
                <body name="right_link5" pos="-0.0825 0.384 0" quat="0.707107 -0.707107 0 0">
                  <inertial pos="-0.011953 0.041065 -0.038437" quat="0.987313 -0.0121953 0.0719187 -0.141037" mass="1.22595" diaginertia="0.0367625 0.0288531 0.00803437"/>
                  <joint name="right_j5"/>
                  <geom size="0.045 0.1" pos="0 0 -0.1" quat="0 1 0 0"/>
                  <body name="right_link6" quat="0.707107 0.707107 0 0">
                    <inertial pos="0.060149 -0.014117 -0.010517" quat="0.101075 0.59332 0.0287227 0.798079" mass="1.66656" diaginertia="0.00584276 0.00431037 0.00159787"/>
                    <joint name="right_j6" range="-0.0175 3.7525"/>
                    <geom size="0.04 0.044" pos="0.044 0 0" quat="0.707107 0 -0.707107 0"/>
                    <body name="right_link7" pos="0.088 0 0" quat="0.707107 0.707107 0 0">
                      <inertial pos="0.010517 -0.004252 0.061597" quat="0.992939 -0.0762041 0.0733595 -0.0537067" mass="0.735522" diaginertia="0.0127345 0.0101055 0.00451803"/>
                      <joint name="right_j7"/>
                      <geom size="0.038 0.0285" pos="0 0 0.0785" quat="0 1 0 0" type="cylinder" rgba="0.25 0.25 0.25 1"/>
                      <site name="right_flange" pos="0 0 0.107"/>
                      <body name="right_hand" pos="0 0 0.107" quat="0.92388 0 0 -0.382683">
                        <inertial pos="-0.01 0 0.03" mass="0.73" diaginertia="0.001 0.0025 0.0017"/>
                        <geom size="0.03 0.09" pos="0 0 0.03" quat="0.707107 0.707107 0 0"/>
                        <site name="right_ft_mount" size="0.01" pos="0 0 0.1034" quat="0.707107 0 0 0.707107"/>
                        <body name="right_left_finger" pos="0 0.011 0.0584">
                          <inertial pos="0 0 0" mass="0.015" diaginertia="2.375e-06 2.375e-06 7.5e-07"/>
                          <geom size="0.008 0.025" pos="0 0.008 0.025" quat="0 1 0 0" rgba="0.25 0.25 0.25 1"/>
                        </body>
                        <body name="right_right_finger" pos="0 -0.011 0.0584">
                          <inertial pos="0 0 0" mass="0.015" diaginertia="2.375e-06 2.375e-06 7.5e-07"/>
                          <geom size="0.008 0.025" pos="0 -0.008 0.025" quat="0 1 0 0" rgba="0.25 0.25 0.25 1"/>
                        </body>
                        <body name="right_ft_sensor" pos="0 0 0.1034" quat="0.707107 0 0 0.707107">
                          <site name="right_ft" size="0.012"/>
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
    </frame>
    <body name="bar" pos="0 0 0.35">
      <inertial pos="0 0 0" mass="0.4" diaginertia="2.42e-05 0.00534543 0.00534543"/>
      <joint name="bar_free" type="free"/>
      <geom name="bar_geom" size="0.011 0.189" quat="0.707107 0 0.707107 0" type="capsule" contype="2" conaffinity="0" condim="1" friction="0.8" solref="0.002" solimp="0.95 0.99" rgba="0.2 0.4 0.8 1" density="0"/>
      <site name="bar_centre" size="0.01"/>
      <site name="grasp_left" size="0.012" pos="-0.1 0 0" quat="0 0.707107 0.707107 0"/>
      <site name="grasp_right" size="0.012" pos="0.1 0 0" quat="0 -0.707107 0.707107 0"/>
    </body>
    <body name="scale_platform" pos="0 0 0.279">
      <inertial pos="0 0 0" mass="0.2" diaginertia="0.002 0.002 0.004"/>
      <joint name="scale_slide" type="slide" stiffness="2000" springref="0.000981005" damping="40"/>
      <body name="scale_pad">
        <inertial pos="0 0 0" mass="1e-06" diaginertia="1e-10 1e-10 1e-10"/>
        <geom name="scale_pad_geom" size="0.02 0.05 0.005" pos="0 0 0.005" type="box" contype="0" conaffinity="2" condim="1" friction="0.8" solref="0.002" solimp="0.95 0.99" rgba="0.8 0.3 0.2 1"/>
        <site name="scale_site" size="0.01" pos="0 0 0.01"/>
      </body>
    </body>
  </worldbody>

  <equality>
    <weld name="weld_left" body1="bar" body2="left_ft_sensor" relpose="-0.1 0 0 0 0.707107 0.707107 0" solref="0.002" solimp="0.99 0.999"/>
    <weld name="weld_right" body1="bar" body2="right_ft_sensor" relpose="0.1 0 0 0 -0.707107 0.707107 0" solref="0.002" solimp="0.99 0.999"/>
  </equality>

  <actuator>
    <general name="left_m1" class="left_panda" joint="left_j1" ctrlrange="-87 87"/>
    <general name="left_m2" class="left_panda" joint="left_j2" ctrlrange="-87 87"/>
    <general name="left_m3" class="left_panda" joint="left_j3" ctrlrange="-87 87"/>
    <general name="left_m4" class="left_panda" joint="left_j4" ctrlrange="-87 87"/>
    <general name="left_m5" class="left_panda" joint="left_j5" ctrlrange="-12 12"/>
    <general name="left_m6" class="left_panda" joint="left_j6" ctrlrange="-12 12"/>
    <general name="left_m7" class="left_panda" joint="left_j7" ctrlrange="-12 12"/>
    <general name="right_m1" class="right_panda" joint="right_j1" ctrlrange="-87 87"/>
    <general name="right_m2" class="right_panda" joint="right_j2" ctrlrange="-87 87"/>
    <general name="right_m3" class="right_panda" joint="right_j3" ctrlrange="-87 87"/>
    <general name="right_m4" class="right_panda" joint="right_j4" ctrlrange="-87 87"/>
    <general name="right_m5" class="right_panda" joint="right_j5" ctrlrange="-12 12"/>
    <general name="right_m6" class="right_panda" joint="right_j6" ctrlrange="-12 12"/>
    <general name="right_m7" class="right_panda" joint="right_j7" ctrlrange="-12 12"/>
  </actuator>

  <sensor>
    <force site="left_ft" name="left_ft_force"/>
    <torque site="left_ft" name="left_ft_torque"/>
    <force site="right_ft" name="right_ft_force"/>
    <torque site="right_ft" name="right_ft_torque"/>
    <force site="scale_site" name="scale_force"/>
  </sensor>
  <keyframe>
    <key name="home" qpos="0.10127494705441317 -0.31245305198337064 -0.09404433856830888 -2.347311246840485 -0.03230307899207456 2.035942077232651 -2.329942860939396 0.1012749470544132 -0.3124530519833711 -0.09404433856830896 -2.347311246840485 -0.032303078992074755 2.035942077232651 -2.329942860939397 0.0 0.0 0.35 1.0 0.0 0.0 0.0 0.0"/>
  </keyframe>
</mujoco>
