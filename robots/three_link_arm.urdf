<?xml version="1.0"?>
<!-- Planar three-link arm in the vertical x-z plane (joints about -y). Links: 2.0 kg x 0.4 m, 1.5 kg x 0.35 m, 0.8 kg x 0.25 m, uniform rods. Frame 'ee' at the tip. -->
<robot name="three_link_arm">
  <link name="base">
    <visual>
      <origin xyz="0 0 -0.05"/>
      <geometry><box size="0.12 0.12 0.1"/></geometry>
      <material name="grey"><color rgba="0.4 0.4 0.4 1"/></material>
    </visual>
  </link>
  <link name="link1">
    <inertial>
      <origin xyz="0.2 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0009" ixy="0" ixz="0" iyy="0.026666666666666672" iyz="0" izz="0.026666666666666672"/>
    </inertial>
    <visual>
      <origin xyz="0.2 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.4"/></geometry>
      <material name="steel"><color rgba="0.3 0.5 0.8 1"/></material>
    </visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0.0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="60" velocity="4"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.175 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.0006749999999999999" ixy="0" ixz="0" iyy="0.015312499999999998" iyz="0" izz="0.015312499999999998"/>
    </inertial>
    <visual>
      <origin xyz="0.175 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.35"/></geometry>
      <material name="copper"><color rgba="0.85 0.5 0.2 1"/></material>
    </visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0.4 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="30" velocity="4"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.125 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.00035999999999999997" ixy="0" ixz="0" iyy="0.004166666666666667" iyz="0" izz="0.004166666666666667"/>
    </inertial>
    <visual>
      <origin xyz="0.125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.25"/></geometry>
      <material name="olive"><color rgba="0.4 0.7 0.3 1"/></material>
    </visual>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0.35 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="10" velocity="4"/>
  </joint>
  <link name="ee">
    <visual>
      <geometry><sphere radius="0.04"/></geometry>
      <material name="red"><color rgba="0.9 0.2 0.2 1"/></material>
    </visual>
  </link>
  <joint name="ee_fixed" type="fixed">
    <parent link="link3"/><child link="ee"/>
    <origin xyz="0.25 0 0"/>
  </joint>
</robot>
