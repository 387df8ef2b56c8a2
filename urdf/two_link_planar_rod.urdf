<?xml version="1.0"?>
<!-- Uniform-rod variant of the note's arm: l1 = l2 = 4.5 m, m1 = m2 = 1.5075 kg, mass centre at mid-link, I_zz = m l^2 / 12 = 2.54390625 kg*m^2 about it (ixx, iyy set equal for a positive-definite tensor). -->
<robot name="two_link_planar_rod">
  <link name="base_link">
    <visual>
      <origin xyz="0 0 -0.3" rpy="0 0 0"/>
      <geometry><box size="0.8 0.8 0.2"/></geometry>
      <material name="base_grey"><color rgba="0.25 0.25 0.25 1.0"/></material>
    </visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000" velocity="10"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="2.25 0 0" rpy="0 0 0"/>
      <mass value="1.5075"/>
      <inertia ixx="2.54390625" ixy="0" ixz="0" iyy="2.54390625" iyz="0" izz="2.54390625"/>
    </inertial>
    <visual>
      <origin xyz="2.25 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.12" length="4.5"/></geometry>
      <material name="link1_blue"><color rgba="0.20 0.45 0.80 1.0"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.25" length="0.4"/></geometry>
      <material name="joint1_grey"><color rgba="0.35 0.35 0.35 1.0"/></material>
    </visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="4.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000" velocity="10"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="2.25 0 0" rpy="0 0 0"/>
      <mass value="1.5075"/>
      <inertia ixx="2.54390625" ixy="0" ixz="0" iyy="2.54390625" iyz="0" izz="2.54390625"/>
    </inertial>
    <visual>
      <origin xyz="2.25 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.12" length="4.5"/></geometry>
      <material name="link2_blue"><color rgba="0.20 0.45 0.80 1.0"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.25" length="0.4"/></geometry>
      <material name="joint2_grey"><color rgba="0.35 0.35 0.35 1.0"/></material>
    </visual>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="link2"/>
    <child link="end_effector"/>
    <origin xyz="4.5 0 0" rpy="0 0 0"/>
  </joint>
  <link name="end_effector">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.2"/></geometry>
      <material name="tip_orange"><color rgba="0.95 0.55 0.10 1.0"/></material>
    </visual>
  </link>
</robot>
