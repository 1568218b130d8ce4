<!-- CURI (Collaborative dUal-arm Robot manIpulator) for DGform Studio, built from primitives only.
     Board frame = world: origin at the board centre on the table, x right, y away from the robot,
     z up, metres. Two Franka Panda kinematics arms on a 3-DoF torso, pan/tilt head with a ZED 2i
     camera, a table with the board, and the rolling pin welded to both hands at its handles.
     Only pos/quat frames are used (no euler), so MuJoCo and Pinocchio read identical kinematics.
     dgform.robot.scene.CuriScene sets the pin (capsule, handle sites), the board size and the time
     step from its dgform.rig.Rig as it loads; the values here are the default rig's. -->
<mujoco model="curi">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <visual>
    <global offwidth="1280" offheight="720"/>
  </visual>
  <asset>
    <material name="white" rgba="0.92 0.92 0.92 1"/>
    <material name="dark" rgba="0.25 0.25 0.28 1"/>
    <material name="blue" rgba="0.2 0.35 0.6 1"/>
    <material name="wood" rgba="0.76 0.6 0.42 1"/>
    <material name="table" rgba="0.55 0.45 0.35 1"/>
    <material name="floor" rgba="0.8 0.8 0.8 1"/>
  </asset>
  <worldbody>
    <light name="top" pos="0 0 2.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" material="floor"/>
    <geom name="table" type="box" pos="0 0.1 -0.39" size="0.5 0.4 0.36" material="table"/>
    <geom name="board" type="box" pos="0 0 -0.015" size="0.4 0.3 0.015" material="wood"/>

    <!-- The mobile base is static here; its geoms sit in the world because Pinocchio drops the pose
         of a jointless body under the world, so the first torso link carries the base pose. The robot faces +y (its x axis), its left arm toward -x. -->
    <geom name="base_geom" type="box" pos="0 -0.55 -0.6" size="0.28 0.25 0.15" material="dark"/>
    <geom name="base_column" type="cylinder" fromto="0 -0.5 -0.45 0 -0.5 -0.35" size="0.09" material="dark"/>
    <body name="torso_link1" pos="0 -0.5 -0.35" quat="0.7071068 0 0 0.7071068">
        <inertial pos="0 0 0.1" mass="8" diaginertia="0.1 0.1 0.05"/>
        <joint name="torso_joint1" axis="0 0 1" range="-1.57 1.57" armature="0.5" damping="10"/>
        <geom name="torso_link1_geom" type="cylinder" fromto="0 0 0 0 0 0.2" size="0.1" material="blue"/>
        <body name="torso_link2" pos="0 0 0.2">
          <inertial pos="0 0 0.15" mass="8" diaginertia="0.15 0.15 0.05"/>
          <joint name="torso_joint2" axis="0 1 0" range="-1.2 0.5" armature="0.5" damping="10"/>
          <geom name="torso_link2_geom" type="capsule" fromto="0 0 0 0 0 0.3" size="0.09" material="blue"/>
          <body name="torso_link3" pos="0 0 0.3">
            <inertial pos="0 0 0.15" mass="10" diaginertia="0.2 0.15 0.1"/>
            <joint name="torso_joint3" axis="0 1 0" range="-0.9 0.9" armature="0.5" damping="10"/>
            <geom name="torso_link3_geom" type="capsule" fromto="0 0 0 0 0 0.2" size="0.09" material="blue"/>
            <body name="torso_end" pos="0 0 0.25">
              <geom name="chest_geom" type="box" pos="0 0 0.12" size="0.08 0.14 0.1" material="blue"/>
              <body name="head_pan_link" pos="0.01466 0 0.2775">
                <inertial pos="0 0 0.02" mass="0.5" diaginertia="0.002 0.002 0.002"/>
                <joint name="head_joint1" axis="0 0 1" range="-1.57 1.57" armature="0.01" damping="0.5"/>
                <geom name="neck_geom" type="cylinder" fromto="0 0 -0.06 0 0 0.03" size="0.03" material="dark"/>
                <body name="head_tilt_link" pos="0 0 0.05">
                  <inertial pos="0.03 0 0.03" mass="1.2" diaginertia="0.006 0.004 0.006"/>
                  <joint name="head_joint2" axis="0 1 0" range="-0.82 0.52" armature="0.01" damping="0.5"/>
                  <geom name="head_geom" type="box" pos="0.02 0 0.05" size="0.08 0.1 0.07" material="white"/>
                  <geom name="zed_geom" type="box" pos="0.105 0 0.05" size="0.015 0.088 0.015" material="dark"/>
                  <camera name="zed" pos="0.125 0 0.05" xyaxes="0 -1 0 0.5646425 0 0.8253356" fovy="70"/>
                </body>
              </body>
        <body name="left_link0" pos="0.02842 0.11216 0.19004" quat="0.6883129 -0.5824345 0.3718842 0.220675">
          <inertial pos="-0.04 0 0.06" mass="2.9" diaginertia="0.012 0.012 0.012"/>
          <geom name="left_link0_geom" type="cylinder" fromto="0 0 0 0 0 0.14" size="0.065" material="white"/>
          <body name="left_link1" pos="0 0 0.333">
            <inertial pos="0 -0.03 -0.07" mass="4.97" diaginertia="0.07 0.07 0.01"/>
            <joint name="left_joint1" axis="0 0 1" range="-2.8973 2.8973" armature="0.1" damping="1"/>
            <geom name="left_link1_geom" type="capsule" fromto="0 0 -0.19 0 0 -0.03" size="0.06" material="white"/>
            <body name="left_link2" quat="0.7071068 -0.7071068 0 0">
              <inertial pos="0 -0.07 0.03" mass="0.646" diaginertia="0.008 0.003 0.008"/>
              <joint name="left_joint2" axis="0 0 1" range="-1.7628 1.7628" armature="0.1" damping="1"/>
              <geom name="left_link2_geom" type="capsule" fromto="0 0 0 0 -0.25 0" size="0.06" material="white"/>
              <body name="left_link3" pos="0 -0.316 0" quat="0.7071068 0.7071068 0 0">
                <inertial pos="0.044 0.025 -0.038" mass="3.23" diaginertia="0.037 0.036 0.011"/>
                <joint name="left_joint3" axis="0 0 1" range="-2.8973 2.8973" armature="0.1" damping="1"/>
                <geom name="left_link3_geom" type="capsule" fromto="0 0 -0.1 0.0825 0 0" size="0.055" material="white"/>
                <body name="left_link4" pos="0.0825 0 0" quat="0.7071068 0.7071068 0 0">
                  <inertial pos="-0.038 0.04 0.027" mass="3.59" diaginertia="0.026 0.028 0.01"/>
                  <joint name="left_joint4" axis="0 0 1" range="-3.0718 -0.0698" armature="0.1" damping="1"/>
                  <geom name="left_link4_geom" type="capsule" fromto="0 0 0 -0.0825 0.1 0" size="0.055" material="white"/>
                  <body name="left_link5" pos="-0.0825 0.384 0" quat="0.7071068 -0.7071068 0 0">
                    <inertial pos="0 0.04 -0.11" mass="1.23" diaginertia="0.036 0.032 0.006"/>
                    <joint name="left_joint5" axis="0 0 1" range="-2.8973 2.8973" armature="0.1" damping="1"/>
                    <geom name="left_link5_geom" type="capsule" fromto="0 0 -0.28 0 0 -0.02" size="0.05" material="white"/>
                    <body name="left_link6" quat="0.7071068 0.7071068 0 0">
                      <inertial pos="0.06 -0.01 0.01" mass="1.67" diaginertia="0.002 0.004 0.005"/>
                      <joint name="left_joint6" axis="0 0 1" range="-0.0175 3.7525" armature="0.1" damping="1"/>
                      <geom name="left_link6_geom" type="capsule" fromto="0 0 -0.02 0.088 0 0" size="0.05" material="dark"/>
                      <body name="left_link7" pos="0.088 0 0" quat="0.7071068 0.7071068 0 0">
                        <inertial pos="0 0 0.09" mass="1.45" diaginertia="0.012 0.012 0.002"/>
                        <joint name="left_joint7" axis="0 0 1" range="-2.8973 2.8973" armature="0.1" damping="1"/>
                        <geom name="left_link7_geom" type="cylinder" fromto="0 0 0 0 0 0.107" size="0.045" material="white"/>
                        <body name="left_hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834">
                          <geom name="left_hand_geom" type="box" pos="0 0 0.03" size="0.025 0.1 0.03" material="white"/>
                          <geom name="left_finger_a" type="box" pos="0 0.035 0.08" size="0.01 0.01 0.027" material="dark"/>
                          <geom name="left_finger_b" type="box" pos="0 -0.035 0.08" size="0.01 0.01 0.027" material="dark"/>
                          <site name="left_tcp" pos="0 0 0.1034" quat="0 1 0 0" size="0.01"/>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
        <body name="right_link0" pos="0.02842 -0.11216 0.19004" quat="0.6883129 0.5824345 0.3718842 -0.220675">
          <inertial pos="-0.04 0 0.06" mass="2.9" diaginertia="0.012 0.012 0.012"/>
          <geom name="right_link0_geom" type="cylinder" fromto="0 0 0 0 0 0.14" size="0.065" material="white"/>
          <body name="right_link1" pos="0 0 0.333">
            <inertial pos="0 -0.03 -0.07" mass="4.97" diaginertia="0.07 0.07 0.01"/>
            <joint name="right_joint1" axis="0 0 1" range="-2.8973 2.8973" armature="0.1" damping="1"/>
            <geom name="right_link1_geom" type="capsule" fromto="0 0 -0.19 0 0 -0.03" size="0.06" material="white"/>
            <body name="right_link2" quat="0.7071068 -0.7071068 0 0">
              <inertial pos="0 -0.07 0.03" mass="0.646" diaginertia="0.008 0.003 0.008"/>
              <joint name="right_joint2" axis="0 0 1" range="-1.7628 1.7628" armature="0.1" damping="1"/>
              <geom name="right_link2_geom" type="capsule" fromto="0 0 0 0 -0.25 0" size="0.06" material="white"/>
              <body name="right_link3" pos="0 -0.316 0" quat="0.7071068 0.7071068 0 0">
                <inertial pos="0.044 0.025 -0.038" mass="3.23" diaginertia="0.037 0.036 0.011"/>
                <joint name="right_joint3" axis="0 0 1" range="-2.8973 2.8973" armature="0.1" damping="1"/>
                <geom name="right_link3_geom" type="capsule" fromto="0 0 -0.1 0.0825 0 0" size="0.055" material="white"/>
                <body name="right_link4" pos="0.0825 0 0" quat="0.7071068 0.7071068 0 0">
                  <inertial pos="-0.038 0.04 0.027" mass="3.59" diaginertia="0.026 0.028 0.01"/>
                  <joint name="right_joint4" axis="0 0 1" range="-3.0718 -0.0698" armature="0.1" damping="1"/>
                  <geom name="right_link4_geom" type="capsule" fromto="0 0 0 -0.0825 0.1 0" size="0.055" material="white"/>
                  <body name="right_link5" pos="-0.0825 0.384 0" quat="0.7071068 -0.7071068 0 0">
                    <inertial pos="0 0.04 -0.11" mass="1.23" diaginertia="0.036 0.032 0.006"/>
                    <joint name="right_joint5" axis="0 0 1" range="-2.8973 2.8973" armature="0.1" damping="1"/>
                    <geom name="right_link5_geom" type="capsule" fromto="0 0 -0.28 0 0 -0.02" size="0.05" material="white"/>
                    <body name="right_link6" quat="0.7071068 0.7071068 0 0">
                      <inertial pos="0.06 -0.01 0.01" mass="1.67" diaginertia="0.002 0.004 0.005"/>
                      <joint name="right_joint6" axis="0 0 1" range="-0.0175 3.7525" armature="0.1" damping="1"/>
                      <geom name="right_link6_geom" type="capsule" fromto="0 0 -0.02 0.088 0 0" size="0.05" material="dark"/>
                      <body name="right_link7" pos="0.088 0 0" quat="0.7071068 0.7071068 0 0">
                        <inertial pos="0 0 0.09" mass="1.45" diaginertia="0.012 0.012 0.002"/>
                        <joint name="right_joint7" axis="0 0 1" range="-2.8973 2.8973" armature="0.1" damping="1"/>
                        <geom name="right_link7_geom" type="cylinder" fromto="0 0 0 0 0 0.107" size="0.045" material="white"/>
                        <body name="right_hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834">
                          <geom name="right_hand_geom" type="box" pos="0 0 0.03" size="0.025 0.1 0.03" material="white"/>
                          <geom name="right_finger_a" type="box" pos="0 0.035 0.08" size="0.01 0.01 0.027" material="dark"/>
                          <geom name="right_finger_b" type="box" pos="0 -0.035 0.08" size="0.01 0.01 0.027" material="dark"/>
                          <site name="right_tcp" pos="0 0 0.1034" quat="0 0 1 0" size="0.01"/>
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
          </body>
        </body>
    </body>

    <body name="pin" pos="0 0 0.13">
      <freejoint name="pin_free"/>
      <inertial pos="0 0 0" mass="0.6" diaginertia="0.0002 0.0047 0.0047"/>
      <geom name="pin_geom" type="capsule" size="0.03 0.15" quat="0.7071068 0 0.7071068 0" material="wood"/>
      <site name="pin_left" pos="-0.15 0 0" size="0.012"/>
      <site name="pin_right" pos="0.15 0 0" size="0.012"/>
    </body>
  </worldbody>

  <equality>
    <weld name="grasp_left" site1="left_tcp" site2="pin_left" solref="0.005 1"/>
    <weld name="grasp_right" site1="right_tcp" site2="pin_right" solref="0.005 1"/>
  </equality>

  <actuator>
    <motor name="torso_motor1" joint="torso_joint1" ctrlrange="-400 400"/>
    <motor name="torso_motor2" joint="torso_joint2" ctrlrange="-400 400"/>
    <motor name="torso_motor3" joint="torso_joint3" ctrlrange="-400 400"/>
    <motor name="head_motor1" joint="head_joint1" ctrlrange="-20 20"/>
    <motor name="head_motor2" joint="head_joint2" ctrlrange="-20 20"/>
    <motor name="left_motor1" joint="left_joint1" ctrlrange="-87 87"/>
    <motor name="left_motor2" joint="left_joint2" ctrlrange="-87 87"/>
    <motor name="left_motor3" joint="left_joint3" ctrlrange="-87 87"/>
    <motor name="left_motor4" joint="left_joint4" ctrlrange="-87 87"/>
    <motor name="left_motor5" joint="left_joint5" ctrlrange="-12 12"/>
    <motor name="left_motor6" joint="left_joint6" ctrlrange="-12 12"/>
    <motor name="left_motor7" joint="left_joint7" ctrlrange="-12 12"/>
    <motor name="right_motor1" joint="right_joint1" ctrlrange="-87 87"/>
    <motor name="right_motor2" joint="right_joint2" ctrlrange="-87 87"/>
    <motor name="right_motor3" joint="right_joint3" ctrlrange="-87 87"/>
    <motor name="right_motor4" joint="right_joint4" ctrlrange="-87 87"/>
    <motor name="right_motor5" joint="right_joint5" ctrlrange="-12 12"/>
    <motor name="right_motor6" joint="right_joint6" ctrlrange="-12 12"/>
    <motor name="right_motor7" joint="right_joint7" ctrlrange="-12 12"/>
  </actuator>
</mujoco>
