<?xml version="1.0"?>
<!-- RABBIT, the five-link planar biped (Chevallereau et al., IEEE Control Systems Magazine 2003), with the
     mass properties of FROST's five-link walker example. Link frames sit at the proximal joint (the hip for
     the torso); legs hang along -z at zero angles; positive hip and knee angles swing the distal link
     backwards (rotation about +y). The planar base is two prismatic joints and a pitch joint from the world.
     Pitch inertias as published; the out-of-plane inertias are set equal to them (they never act). -->
<robot name="rabbit">
  <link name="world"/>
  <link name="base_x_link"/>
  <link name="base_z_link"/>
  <joint name="base_x" type="prismatic">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="base_x_link"/>
    <axis xyz="1 0 0"/>
    <limit lower="-100" upper="100" effort="0" velocity="100"/>
  </joint>
  <joint name="base_z" type="prismatic">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="base_x_link"/>
    <child link="base_z_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-10" upper="10" effort="0" velocity="100"/>
  </joint>
  <joint name="base_pitch" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="base_z_link"/>
    <child link="torso"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="0" velocity="100"/>
  </joint>
  <link name="torso">
    <inertial>
      <origin xyz="0 0 0.24" rpy="0 0 0"/>
      <mass value="12.0"/>
      <inertia ixx="1.33" ixy="0" ixz="0" iyy="1.33" iyz="0" izz="1.33"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.315" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.63"/></geometry>
    </visual>
  </link>
  <joint name="left_hip" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="torso"/>
    <child link="left_femur"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="1.6" effort="150" velocity="20"/>
  </joint>
  <link name="left_femur">
    <inertial>
      <origin xyz="0 0 -0.11" rpy="0 0 0"/>
      <mass value="6.8"/>
      <inertia ixx="0.47" ixy="0" ixz="0" iyy="0.47" iyz="0" izz="0.47"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.4"/></geometry>
    </visual>
  </link>
  <joint name="left_knee" type="revolute">
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
    <parent link="left_femur"/>
    <child link="left_tibia"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="2.6" effort="150" velocity="20"/>
  </joint>
  <link name="left_tibia">
    <inertial>
      <origin xyz="0 0 -0.24" rpy="0 0 0"/>
      <mass value="3.2"/>
      <inertia ixx="0.2" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.2"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <geometry><cylinder radius="0.015" length="0.4"/></geometry>
    </visual>
  </link>
  <joint name="right_hip" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="torso"/>
    <child link="right_femur"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="1.6" effort="150" velocity="20"/>
  </joint>
  <link name="right_femur">
    <inertial>
      <origin xyz="0 0 -0.11" rpy="0 0 0"/>
      <mass value="6.8"/>
      <inertia ixx="0.47" ixy="0" ixz="0" iyy="0.47" iyz="0" izz="0.47"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.4"/></geometry>
    </visual>
  </link>
  <joint name="right_knee" type="revolute">
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
    <parent link="right_femur"/>
    <child link="right_tibia"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="2.6" effort="150" velocity="20"/>
  </joint>
  <link name="right_tibia">
    <inertial>
      <origin xyz="0 0 -0.24" rpy="0 0 0"/>
      <mass value="3.2"/>
      <inertia ixx="0.2" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.2"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <geometry><cylinder radius="0.015" length="0.4"/></geometry>
    </visual>
  </link>
</robot>
