<?xml version="1.0"?>
<!-- Written for NestDex by crates/kinematics/robots/make_robots.py; Apache-2.0. -->
<robot name="nestdex_arm">
  <link name="base"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="4.0"/><inertia ixx="4.000e-05" ixy="0" ixz="0" iyy="4.000e-05" iyz="0" izz="4.000e-05"/></inertial></link>
  <link name="arm_link1"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="2.0"/><inertia ixx="2.000e-05" ixy="0" ixz="0" iyy="2.000e-05" iyz="0" izz="2.000e-05"/></inertial><collision><origin xyz="0 0 0.0750" rpy="0 0 0"/><geometry><cylinder radius="0.05" length="0.1500"/></geometry></collision></link>
  <joint name="arm_joint1" type="revolute">
    <origin xyz="0 0 0.15" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="arm_link1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="6.0"/>
  </joint>
  <link name="arm_link2"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="2.0"/><inertia ixx="2.000e-05" ixy="0" ixz="0" iyy="2.000e-05" iyz="0" izz="2.000e-05"/></inertial><collision><origin xyz="0 0 0.0900" rpy="0 0 0"/><geometry><cylinder radius="0.05" length="0.1800"/></geometry></collision></link>
  <joint name="arm_joint2" type="revolute">
    <origin xyz="0 0 0.18" rpy="0 0 0"/>
    <parent link="arm_link1"/>
    <child link="arm_link2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.7628" upper="1.7628" effort="87" velocity="6.0"/>
  </joint>
  <link name="arm_link3"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="2.0"/><inertia ixx="2.000e-05" ixy="0" ixz="0" iyy="2.000e-05" iyz="0" izz="2.000e-05"/></inertial><collision><origin xyz="0 0 0.0800" rpy="0 0 0"/><geometry><cylinder radius="0.05" length="0.1600"/></geometry></collision></link>
  <joint name="arm_joint3" type="revolute">
    <origin xyz="0 0 0.16" rpy="0 0 0"/>
    <parent link="arm_link2"/>
    <child link="arm_link3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="6.0"/>
  </joint>
  <link name="arm_link4"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="2.0"/><inertia ixx="2.000e-05" ixy="0" ixz="0" iyy="2.000e-05" iyz="0" izz="2.000e-05"/></inertial><collision><origin xyz="0 0 0.0800" rpy="0 0 0"/><geometry><cylinder radius="0.05" length="0.1600"/></geometry></collision></link>
  <joint name="arm_joint4" type="revolute">
    <origin xyz="0.0 0 0.16" rpy="0 0 0"/>
    <parent link="arm_link3"/>
    <child link="arm_link4"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87" velocity="6.0"/>
  </joint>
  <link name="arm_link5"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="2.0"/><inertia ixx="2.000e-05" ixy="0" ixz="0" iyy="2.000e-05" iyz="0" izz="2.000e-05"/></inertial><collision><origin xyz="0 0 0.0700" rpy="0 0 0"/><geometry><cylinder radius="0.05" length="0.1400"/></geometry></collision></link>
  <joint name="arm_joint5" type="revolute">
    <origin xyz="0 0 0.14" rpy="0 0 0"/>
    <parent link="arm_link4"/>
    <child link="arm_link5"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="6.0"/>
  </joint>
  <link name="arm_link6"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="2.0"/><inertia ixx="2.000e-05" ixy="0" ixz="0" iyy="2.000e-05" iyz="0" izz="2.000e-05"/></inertial><collision><origin xyz="0 0 0.0700" rpy="0 0 0"/><geometry><cylinder radius="0.05" length="0.1400"/></geometry></collision></link>
  <joint name="arm_joint6" type="revolute">
    <origin xyz="0 0 0.14" rpy="0 0 0"/>
    <parent link="arm_link5"/>
    <child link="arm_link6"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.0175" upper="3.7525" effort="12" velocity="6.0"/>
  </joint>
  <link name="arm_link7"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="2.0"/><inertia ixx="2.000e-05" ixy="0" ixz="0" iyy="2.000e-05" iyz="0" izz="2.000e-05"/></inertial><collision><origin xyz="0 0 0.0400" rpy="0 0 0"/><geometry><cylinder radius="0.05" length="0.0800"/></geometry></collision></link>
  <joint name="arm_joint7" type="revolute">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="arm_link6"/>
    <child link="arm_link7"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="6.0"/>
  </joint>
  <link name="flange"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1.000e-06" ixy="0" ixz="0" iyy="1.000e-06" iyz="0" izz="1.000e-06"/></inertial></link>
  <joint name="flange_fixed" type="fixed">
    <origin xyz="0 0 0.06" rpy="0 0 0"/>
    <parent link="arm_link7"/>
    <child link="flange"/>
  </joint>
</robot>
