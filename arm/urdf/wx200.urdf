<?xml version="1.0"?>
<!-- WidowX 200 (wx200) kinematic model for Scensory.

     Joints, origins, axes and limits are those of Interbotix's wx200.urdf.xacro (ROS 2 humble
     branch), as collected in shared/ref/widowx200-dynamixel.md section 1. Meshes, inertias and
     the finger joints' transmissions are left out: Scensory needs kinematics, not rendering.
     Every rpy is 0, so all frames are parallel to base_link at the zero pose. The shoulder
     velocity limit is humble's 1 rad/s (the ROS 1 branch says pi). -->
<robot name="wx200">
  <link name="wx200/base_link"/>
  <link name="wx200/shoulder_link"/>
  <link name="wx200/upper_arm_link"/>
  <link name="wx200/forearm_link"/>
  <link name="wx200/wrist_link"/>
  <link name="wx200/gripper_link"/>
  <link name="wx200/ee_arm_link"/>
  <link name="wx200/gripper_prop_link"/>
  <link name="wx200/gripper_bar_link"/>
  <link name="wx200/fingers_link"/>
  <link name="wx200/left_finger_link"/>
  <link name="wx200/right_finger_link"/>
  <link name="wx200/ee_gripper_link"/>

  <joint name="waist" type="revolute">
    <parent link="wx200/base_link"/>
    <child link="wx200/shoulder_link"/>
    <origin xyz="0 0 0.072" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14158" upper="3.14158" velocity="3.14159" effort="8"/>
  </joint>
  <joint name="shoulder" type="revolute">
    <parent link="wx200/shoulder_link"/>
    <child link="wx200/upper_arm_link"/>
    <origin xyz="0 0 0.03865" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.88496" upper="1.97222" velocity="1.0" effort="18"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="wx200/upper_arm_link"/>
    <child link="wx200/forearm_link"/>
    <origin xyz="0.05 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.88496" upper="1.62316" velocity="3.14159" effort="13"/>
  </joint>
  <joint name="wrist_angle" type="revolute">
    <parent link="wx200/forearm_link"/>
    <child link="wx200/wrist_link"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.74533" upper="2.14675" velocity="3.14159" effort="5"/>
  </joint>
  <joint name="wrist_rotate" type="revolute">
    <parent link="wx200/wrist_link"/>
    <child link="wx200/gripper_link"/>
    <origin xyz="0.065 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.14158" upper="3.14158" velocity="3.14159" effort="1"/>
  </joint>
  <joint name="ee_arm" type="fixed">
    <parent link="wx200/gripper_link"/>
    <child link="wx200/ee_arm_link"/>
    <origin xyz="0.043 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="gripper" type="continuous">
    <parent link="wx200/ee_arm_link"/>
    <child link="wx200/gripper_prop_link"/>
    <origin xyz="0.0055 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit velocity="3.14159" effort="1"/>
  </joint>
  <joint name="gripper_bar" type="fixed">
    <parent link="wx200/ee_arm_link"/>
    <child link="wx200/gripper_bar_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="ee_bar" type="fixed">
    <parent link="wx200/gripper_bar_link"/>
    <child link="wx200/fingers_link"/>
    <origin xyz="0.023 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="left_finger" type="prismatic">
    <parent link="wx200/fingers_link"/>
    <child link="wx200/left_finger_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.015" upper="0.037" velocity="1" effort="5"/>
  </joint>
  <joint name="right_finger" type="prismatic">
    <parent link="wx200/fingers_link"/>
    <child link="wx200/right_finger_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.037" upper="-0.015" velocity="1" effort="5"/>
    <mimic joint="left_finger" multiplier="-1" offset="0"/>
  </joint>
  <joint name="ee_gripper" type="fixed">
    <parent link="wx200/fingers_link"/>
    <child link="wx200/ee_gripper_link"/>
    <origin xyz="0.027575 0 0" rpy="0 0 0"/>
  </joint>
</robot>
