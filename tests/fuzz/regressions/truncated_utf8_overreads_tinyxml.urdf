<?xml version="1.0"eayŒßÒÒÁõÃrobot" type="revolute">
    <origin xyz="0 0.00017505 -0.10593" rpy="1.5708 9.2076E-28 -8.2157E-15"/>
    <parent link="left_spherical_wrist_1_link"/>
    <child link="left_spherical_wrist_2_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.09" upper="2.09" effort="9" velocity="1.2218" acceleration="8.6"/>
  </joint>
  <joint name="left_joint_7" type="continuous">
    <origin xyz="0 -0.10593 -0.00017505" rpy="-1.5708 -5.5511E-17 9.6396E-17"/>
    <parent link="left_spherical_wrist_2_link"/>
    <child link="left_bracelet_link"/>
    <axis xyz="0 0 1"/>
    <limit effort="9" velocity="1.2218" acceleration="8.6"/>
  </joint>
  <link name="left_end_effector_link"/>
  <joint name="left_end_effector" type="fixed">
    <origin xyz="0 0 -0.0615250000000001" rpy="3.14159265358979 1.09937075168372E-32 0"/>
    <parent link="left_bracelet_link"/>
    <child link="left_end_effector_link"/>
  </joint>
  <link name="left_gripper_link">
    <collision>
      <origin xyz="0 0 0.060" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.12"/></geometry>
    </collision>
  </link>
  <joint name="left_gripper_mount" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="left_end_effector_link"/>
    <child link="left_gripper_link"/>
  </joint>
  <link name="left_tool_frame"/>
  <joint name="left_tool_frame_joint" type="fixed">
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
    <parent link="left_end_effector_link"/>
    <child link="left_tool_frame"/>
  </joint>
  <joint name="left_mount" type="fixed">
    <origin xyz="0 0.053 1.03" rpy="-2.007 0 0"/>
    <parent link="torso_link"/>
    <child link="left_base_link"/>
  </joint>
  <link name="right_base_link">
    <collision>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.15"/></geometry>
    </collision>
  </link>
  <link name="right_shoulder_link">
    <collision>
      <origin xyz="0 0.0027 -0.064" rpy="0 0 0"/>
      <geometry><cylinder radius="0.047" length="0.128"/></geometry>
    </collision>
  </link>
  <link name="right_half_arm_1_link">
    <collision>
      <origin xyz="0 -0.105 -0.0032" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.047" length="0.21"/></geometry>
    </collision>
  </link>
  <link name="right_half_arm_2_link">
    <collision>
      <origin xyz="0 0.0032 -0.105" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.21"/></geometry>
    </collision>
  </link>
  <link name="right_forearm_link">
    <collision>
      <origin xyz="0 -0.104 -0.0032" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.042" length="0.208"/></geometry>
    </collision>
  </link>
  <link name="right_spherical_wrist_1_link">
    <collision>
      <origin xyz="0 0 -0.053" rpy="0 0 0"/>
      <geometry><cylinder radius="0.038" length="0.106"/></geometry>
    </collision>
  </link>
  <link name="right_spherical_wrist_2_link">
    <collision>
      <origin xyz="0 -0.053 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.038" length="0.106"/></geometry>
    </collision>
  </link>
  <link name="right_bracelet_link">
    <collision>
      <origin xyz="0 0 -0.031" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.062"/></geometry>
    </collision>
  </link>
  <joint name="right_joint_1" type="continuous">
    <origin xyz="0 0 0.15643" rpy="3.1416 2.7629E-18 -4.9305E-36"/>
    <parent link="right_base_link"/>
    <child link="right_shoulder_link"/>
    <axis xyz="0 0 1"/>
    <limit effort="39" velocity="1.3963" acceleration="8.6"/>
  </joint>
  <joint name="right_joint_2" type="revolute">
    <origin xyz="0 0.005375 -0.12838" rpy="1.5708 2.1343E-17 -1.1102E-16"/>
    <parent link="right_shoulder_link"/>
    <child link="right_half_arm_1_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.24" upper="2.24" effort="39" velocity="1.3963" acceleration="8.6"/>
  </joint>
  <joint name="right_joint_3" type="continuous">
    <origin xyz="0 -0.21038 -0.006375" rpy="-1.5708 1.2326E-32 -2.9122E-16"/>
    <parent link="right_half_arm_1_link"/>
    <child link="right_half_arm_2_link"/>
    <axis xyz="0 0 1"/>
    <limit effort="39" velocity="1.3963" acceleration="8.6"/>
  </joint>
  <joint name="right_joint_4" type="revolute">
  <parent link="right_half_arm_2_link"/>
    <child link="right_forearm_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.57" upper="2.57" effort="39" velocity="1.3963" acceleration="8.6"/>
  </joint>
  <joint name="right_joint_5" type="continuous">
    <origin xyz="0 -0.20843 -0.006375" rpy="-1.57á