<?xml version="1.0"?>
<!-- A fixture on the table of demos/cell_fixture.toml: a block and a post, fixed to the world.
     Used as an obstacle through [[obstacles]] urdf = "cell/fixture.urdf" (docs/cell.md):
     every <collision> of a fixed link becomes one obstacle. Units: metres. -->
<robot name="fixture">
  <link name="world"/>
  <link name="block">
    <collision>
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <geometry><box size="0.12 0.30 0.20"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <geometry><box size="0.12 0.30 0.20"/></geometry>
    </visual>
  </link>
  <joint name="block_on_table" type="fixed">
    <parent link="world"/>
    <child link="block"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="post">
    <collision>
      <origin xyz="0 0 0.12" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.30"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.12" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.30"/></geometry>
    </visual>
  </link>
  <joint name="post_on_table" type="fixed">
    <parent link="world"/>
    <child link="post"/>
    <origin xyz="0 0.3 0" rpy="0 0 0"/>
  </joint>
</robot>
