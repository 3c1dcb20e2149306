<?xml version="1.0"?>
<!-- A three-link planar arm hanging under gravity: the examples' "your own URDF". -->
<robot name="three_link">
  <link name="base"/>
  <link name="upper">
    <inertial>
      <origin xyz="0 0 -0.15"/>
      <mass value="1.0"/>
      <inertia ixx="0.0075" iyy="0.0075" izz="0.0005" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <link name="fore">
    <inertial>
      <origin xyz="0 0 -0.125"/>
      <mass value="0.7"/>
      <inertia ixx="0.0037" iyy="0.0037" izz="0.0003" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <link name="hand">
    <inertial>
      <origin xyz="0 0 -0.05"/>
      <mass value="0.3"/>
      <inertia ixx="0.0003" iyy="0.0003" izz="0.0001" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="upper"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="30" velocity="8"/>
    <dynamics damping="0.05"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper"/>
    <child link="fore"/>
    <origin xyz="0 0 -0.3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="15" velocity="8"/>
    <dynamics damping="0.05"/>
  </joint>
  <joint name="wrist" type="revolute">
    <parent link="fore"/>
    <child link="hand"/>
    <origin xyz="0 0 -0.25"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" effort="5" velocity="8"/>
  </joint>
</robot>
