<?xml version="1.0"?>
<!-- A 1 kg point mass in space on three prismatic joints (x, y, z).
     M = I (3x3), C = 0, g = (0, 0, 9.81) N: gravity acts on z. -->
<robot name="point_mass_3d">
  <link name="world"/>
  <link name="carriage_x"/>
  <link name="carriage_y"/>
  <link name="body">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.05"/></geometry>
      <material name="orange"><color rgba="0.95 0.55 0.1 1"/></material>
    </visual>
  </link>
  <link name="ee"/>
  <joint name="x" type="prismatic">
    <parent link="world"/><child link="carriage_x"/>
    <axis xyz="1 0 0"/>
    <limit lower="-100" upper="100" effort="200" velocity="10"/>
  </joint>
  <joint name="y" type="prismatic">
    <parent link="carriage_x"/><child link="carriage_y"/>
    <axis xyz="0 1 0"/>
    <limit lower="-100" upper="100" effort="200" velocity="10"/>
  </joint>
  <joint name="z" type="prismatic">
    <parent link="carriage_y"/><child link="body"/>
    <axis xyz="0 0 1"/>
    <limit lower="-100" upper="100" effort="200" velocity="10"/>
  </joint>
  <joint name="ee_fixed" type="fixed">
    <parent link="body"/><child link="ee"/>
  </joint>
</robot>
