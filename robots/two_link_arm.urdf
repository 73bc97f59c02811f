<?xml version="1.0"?>
<!-- Planar two-link arm in the vertical x-z plane (joints about -y, so q1 = 0 points along +x and positive angles lift the arm). Links: 2.0 kg x 0.5 m and 1.5 kg x 0.4 m, uniform rods (centre of mass at mid-length, I = m l^2/12). Frame 'ee' at the tip. -->
<robot name="two_link_arm">
  <link name="base">
    <visual>
      <origin xyz="0 0 -0.05"/>
      <geometry><box size="0.12 0.12 0.1"/></geometry>
      <material name="grey"><color rgba="0.4 0.4 0.4 1"/></material>
    </visual>
  </link>
  <link name="link1">
    <inertial>
      <origin xyz="0.25 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0009" ixy="0" ixz="0" iyy="0.041666666666666664" iyz="0" izz="0.041666666666666664"/>
    </inertial>
    <visual>
      <origin xyz="0.25 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.5"/></geometry>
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
      <origin xyz="0.2 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.0006749999999999999" ixy="0" ixz="0" iyy="0.020000000000000004" iyz="0" izz="0.020000000000000004"/>
    </inertial>
    <visual>
      <origin xyz="0.2 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.4"/></geometry>
      <material name="copper"><color rgba="0.85 0.5 0.2 1"/></material>
    </visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0.5 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="30" velocity="4"/>
  </joint>
  <link name="ee">
    <visual>
      <geometry><sphere radius="0.04"/></geometry>
      <material name="red"><color rgba="0.9 0.2 0.2 1"/></material>
    </visual>
  </link>
  <joint name="ee_fixed" type="fixed">
    <parent link="link2"/><child link="ee"/>
    <origin xyz="0.4 0 0"/>
  </joint>
</robot>
