<?xml version="1.0"?>
<!-- The paper's agent: a 1 kg point mass in the horizontal x-y plane,
     driven by two prismatic joints. M = I (2x2), C = 0, g = 0. -->
<robot name="planar_point_mass">
  <link name="world"/>
  <link name="carriage_x"/>
  <link name="body">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/>
    </inertial>
    <visual>
      <geometry><sphere radius="1.0"/></geometry>
      <material name="blue"><color rgba="0.2 0.4 0.9 1"/></material>
    </visual>
  </link>
  <link name="ee"/>
  <joint name="x" type="prismatic">
    <parent link="world"/><child link="carriage_x"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1000" upper="1000" effort="1000" velocity="100"/>
  </joint>
  <joint name="y" type="prismatic">
    <parent link="carriage_x"/><child link="body"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1000" upper="1000" effort="1000" velocity="100"/>
  </joint>
  <joint name="ee_fixed" type="fixed">
    <parent link="body"/><child link="ee"/>
  </joint>
</robot>
