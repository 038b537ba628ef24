<!--
  TAGA's additions to Unitree's G1 URDF (example-robot-data, g1_29dof_rev_1_0.urdf).
  taga/envs/robot.py merges each <body name="..."> below into the URDF body of the same name,
  appends the <sensor> block, and adds the free joint, actuators and collision filtering in code
  (actuator gains come from G1RobotCfg). Frames are the URDF's fixed links, which MuJoCo fuses
  into their parents: imu_in_torso, imu_in_pelvis and d435_link.
-->
<mujoco>
  <worldbody>
    <body name="pelvis">
      <site name="imu_pelvis" pos="0.04525 0 -0.08339" size="0.01"/>
    </body>
    <body name="torso_link">
      <site name="imu_torso" pos="-0.03959 -0.00224 0.14792" size="0.01"/>
      <!-- d435_link: xyz (0.0576235 0.01753 0.42987), pitched 0.8307767 rad down about y.
           MuJoCo cameras look along their -z with +y up: x_cam = -y_link, y_cam = z_link, then the
           pitch: y_cam in the torso frame = (sin 0.8308, 0, cos 0.8308). -->
      <camera name="d435" pos="0.0576235 0.01753 0.42987" xyaxes="0 -1 0 0.738469 0 0.674288" fovy="58"/>
      <site name="d435" pos="0.0576235 0.01753 0.42987" size="0.01"/>
    </body>
    <body name="left_hip_pitch_link"><site name="left_hip_pitch" size="0.01"/></body>
    <body name="right_hip_pitch_link"><site name="right_hip_pitch" size="0.01"/></body>
    <!-- Sole centre, between the URDF's four sole spheres (x from -0.05 to 0.12, z = -0.03). -->
    <body name="left_ankle_roll_link"><site name="left_foot" pos="0.035 0 -0.035" size="0.01"/></body>
    <body name="right_ankle_roll_link"><site name="right_foot" pos="0.035 0 -0.035" size="0.01"/></body>
  </worldbody>

  <sensor>
    <gyro name="torso_gyro" site="imu_torso"/>
    <framequat name="torso_quat" objtype="site" objname="imu_torso"/>
    <framelinvel name="torso_linvel" objtype="site" objname="imu_torso"/>
    <framelinacc name="left_hip_pitch_acc" objtype="site" objname="left_hip_pitch"/>
    <framelinacc name="right_hip_pitch_acc" objtype="site" objname="right_hip_pitch"/>
    <framelinvel name="left_foot_linvel" objtype="site" objname="left_foot"/>
    <framelinvel name="right_foot_linvel" objtype="site" objname="right_foot"/>
    <contact name="left_foot_contact" body1="left_ankle_roll_link" data="force" reduce="netforce"/>
    <contact name="right_foot_contact" body1="right_ankle_roll_link" data="force" reduce="netforce"/>
  </sensor>
</mujoco>
