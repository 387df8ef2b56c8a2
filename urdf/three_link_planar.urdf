<?xml version="1.0"?>
<!-- A redundant three-link planar space arm for flexarm's n-DOF examples: l1 = l2 = l3 = 3.0 m (the same 9 m reach as the note's arm, so the note's square fits), m1 = m2 = m3 = 1.005 kg (the note's total of 3.015 kg), each link's mass concentrated at its distal end as in the note's two-link model (tiny 1e-6 kg*m^2 rotational inertias keep the inertia tensors positive definite). Joint axes along z, no gravity; the end effector is the frame tool_tip. -->
<robot name="three_link_planar">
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
      <origin xyz="3.0 0 0" rpy="0 0 0"/>
      <mass value="1.005"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/>
    </inertial>
    <visual>
      <origin xyz="1.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.12" length="3.0"/></geometry>
      <material name="link1_colour"><color rgba="0.20 0.45 0.80 1.0"/></material>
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
    <origin xyz="3.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000" velocity="10"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="3.0 0 0" rpy="0 0 0"/>
      <mass value="1.005"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/>
    </inertial>
    <visual>
      <origin xyz="1.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.12" length="3.0"/></geometry>
      <material name="link2_colour"><color rgba="0.20 0.60 0.55 1.0"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.25" length="0.4"/></geometry>
      <material name="joint2_grey"><color rgba="0.35 0.35 0.35 1.0"/></material>
    </visual>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="3.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000" velocity="10"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="3.0 0 0" rpy="0 0 0"/>
      <mass value="1.005"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/>
    </inertial>
    <visual>
      <origin xyz="1.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.12" length="3.0"/></geometry>
      <material name="link3_colour"><color rgba="0.45 0.35 0.80 1.0"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.25" length="0.4"/></geometry>
      <material name="joint3_grey"><color rgba="0.35 0.35 0.35 1.0"/></material>
    </visual>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="link3"/>
    <child link="tool_tip"/>
    <origin xyz="3.0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool_tip">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.2"/></geometry>
      <material name="tip_orange"><color rgba="0.95 0.55 0.10 1.0"/></material>
    </visual>
  </link>
</robot>
