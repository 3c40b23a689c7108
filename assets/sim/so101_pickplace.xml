<mujoco model="so101_pickplace">
  <compiler angle="radian" autolimits="true"/>
  <!-- ref: so101_libero_calvin.md section 4: Euler at 2 ms, elliptic cone, impratio 10,
       a few noslip iterations against slip in the grasp. -->
  <option timestep="0.002" integrator="Euler" cone="elliptic" impratio="10"
          noslip_iterations="2" iterations="50" tolerance="1e-10"/>
  <size njmax="400" nconmax="120"/>
  <visual>
    <global offwidth="128" offheight="128" fovy="45"/>
    <quality offsamples="0" shadowsize="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0 0 0"/>
    <map znear="0.01" zfar="20"/>
  </visual>
  <asset>
    <material name="matte" specular="0" shininess="0" reflectance="0"/>
  </asset>
  <default>
    <!-- Visual-only geoms by default; collision geoms say so. Bits: world objects are
         contype 1 / conaffinity 3, gripper parts contype 2 / conaffinity 1, so the gripper
         touches the world but never itself. -->
    <geom contype="0" conaffinity="0" material="matte" rgba="0.92 0.92 0.9 1"/>
    <!-- STS3215-like servo (ref: so101_new_calib.xml class sts3215: armature 0.028,
         frictionloss 0.052). 2.2.2 has no actuator kv, so joint damping stands in for the
         servo's derivative term (so101_libero_calvin.md section 4). Damping also resists
         steady motion and caps the speed at forcerange / damping; the real +-3.35 N m would
         cap it at ~45 deg/s, far below the servo's ~270 deg/s no-load speed, so the force
         range is raised to +-10 N m (a ~140 deg/s cap). -->
    <joint damping="4" armature="0.03" frictionloss="0.052"/>
    <position kp="300" forcerange="-10 10"/>
    <default class="world">
      <geom contype="1" conaffinity="3" friction="1 0.005 0.0001" condim="4" solref="0.005 1"/>
    </default>
    <default class="grip">
      <geom contype="2" conaffinity="1" friction="1 0.005 0.0001" condim="4" solref="0.005 1"
            rgba="0.15 0.15 0.16 1"/>
    </default>
  </default>
  <worldbody>
    <light name="key" directional="true" castshadow="false" pos="0 0 1.5" dir="0 0 -1"
           diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <geom name="table" class="world" type="box" pos="0.15 0 -0.02" size="0.45 0.45 0.02"
          rgba="0.62 0.62 0.64 1"/>
    <camera name="front" pos="0.65 0 0.42" xyaxes="0 1 0 -0.5 0 1" fovy="45"/>
    <body name="base" pos="0 0 0">
      <geom type="cylinder" pos="0.039 0 0.031" size="0.042 0.031" rgba="0.2 0.2 0.22 1"/>
      <body name="shoulder" pos="0.039 0 0.062">
        <inertial pos="0.015 0 0.03" mass="0.10" diaginertia="1e-4 1e-4 1e-4"/>
        <joint name="shoulder_pan" axis="0 0 1" range="-1.91986 1.91986"/>
        <geom type="box" pos="0.015 0 0.025" size="0.03 0.028 0.03"/>
        <body name="upper_arm" pos="0.03 0 0.055">
          <inertial pos="0.014 0 0.056" mass="0.10" diaginertia="2e-4 2e-4 5e-5"/>
          <joint name="shoulder_lift" axis="0 1 0" range="-1.74533 1.74533"/>
          <geom type="capsule" fromto="0 0 0 0.028 0 0.112" size="0.018"/>
          <body name="lower_arm" pos="0.028 0 0.112">
            <inertial pos="0.0675 0 0.0025" mass="0.10" diaginertia="5e-5 2e-4 2e-4"/>
            <joint name="elbow_flex" axis="0 1 0" range="-1.69 1.69"/>
            <geom type="capsule" fromto="0 0 0 0.135 0 0.005" size="0.016"/>
            <body name="wrist" pos="0.135 0 0.005">
              <inertial pos="0.03 0 0" mass="0.05" diaginertia="2e-5 3e-5 3e-5"/>
              <joint name="wrist_flex" axis="0 1 0" range="-1.65806 1.65806"/>
              <geom type="box" pos="0.0305 0 0" size="0.0305 0.02 0.016"/>
              <body name="gripper_body" pos="0.061 0 0">
                <inertial pos="0.04 -0.005 0" mass="0.08" diaginertia="3e-5 5e-5 5e-5"/>
                <joint name="wrist_roll" axis="1 0 0" range="-2.74385 2.84121"/>
                <geom name="palm" class="grip" type="box" pos="0.025 0 0" size="0.022 0.024 0.018" rgba="0.92 0.92 0.9 1"/>
                <geom name="fixed_pad" class="grip" type="box" pos="0.08025 -0.017 0" size="0.03025 0.003 0.01"/>
                <site name="tcp" pos="0.098 0 0" size="0.002"/>
                <camera name="wrist" pos="0.03 0 0.045" xyaxes="0 -1 0 0.41 0 0.912" fovy="70"/>
                <body name="moving_jaw" pos="0.045 0.012 0">
                  <inertial pos="0.03 0.005 0" mass="0.02" diaginertia="5e-6 1e-5 1e-5"/>
                  <joint name="gripper" axis="0 0 1" range="-0.17453 1.74533" damping="0.1" armature="0.002" frictionloss="0.002"/>
                  <geom type="capsule" fromto="0 0.004 0 0.0423759 -0.00193003 0" size="0.005" rgba="0.92 0.92 0.9 1"/>
                  <geom name="moving_pad" class="grip" type="box" pos="0.0529698 -0.00393003 0" euler="0 0 -0.14" size="0.0125 0.003 0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="cube" pos="0.2 -0.08 0.0125">
      <freejoint name="cube"/>
      <geom name="cube" class="world" type="box" size="0.0125 0.0125 0.0125" mass="0.03" rgba="0.95 0.8 0.1 1"/>
    </body>
    <body name="target" pos="0.2 0.1 0">
      <geom name="box_floor" class="world" type="box" pos="0 0 0.002" size="0.045 0.045 0.002" rgba="0.30 0.26 0.24 1"/>
      <geom class="world" type="box" pos="0.0425 0 0.0165" size="0.0025 0.045 0.0125" rgba="0.30 0.26 0.24 1"/>
      <geom class="world" type="box" pos="-0.0425 0 0.0165" size="0.0025 0.045 0.0125" rgba="0.30 0.26 0.24 1"/>
      <geom class="world" type="box" pos="0 0.0425 0.0165" size="0.045 0.0025 0.0125" rgba="0.30 0.26 0.24 1"/>
      <geom class="world" type="box" pos="0 -0.0425 0.0165" size="0.045 0.0025 0.0125" rgba="0.30 0.26 0.24 1"/>
    </body>
  </worldbody>
  <actuator>
    <position name="shoulder_pan" joint="shoulder_pan" ctrlrange="-1.91986 1.91986"/>
    <position name="shoulder_lift" joint="shoulder_lift" ctrlrange="-1.74533 1.74533"/>
    <position name="elbow_flex" joint="elbow_flex" ctrlrange="-1.69 1.69"/>
    <position name="wrist_flex" joint="wrist_flex" ctrlrange="-1.65806 1.65806"/>
    <position name="wrist_roll" joint="wrist_roll" ctrlrange="-2.74385 2.84121"/>
    <position name="gripper" joint="gripper" kp="1" forcerange="-0.3 0.3" ctrlrange="-0.17453 1.74533"/>
  </actuator>
</mujoco>
