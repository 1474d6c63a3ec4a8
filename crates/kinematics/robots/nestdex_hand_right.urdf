<?xml version="1.0"?>
<!-- Written for NestDex by crates/kinematics/robots/make_robots.py; Apache-2.0. -->
<robot name="nestdex_hand_right">
  <link name="palm"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.17"/><inertia ixx="1.700e-06" ixy="0" ixz="0" iyy="1.700e-06" iyz="0" izz="1.700e-06"/></inertial></link>
  <link name="thumb_link1"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.004"/><inertia ixx="4.000e-08" ixy="0" ixz="0" iyy="4.000e-08" iyz="0" izz="4.000e-08"/></inertial></link>
  <link name="thumb_link2"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.025"/><inertia ixx="2.500e-07" ixy="0" ixz="0" iyy="2.500e-07" iyz="0" izz="2.500e-07"/></inertial><collision><origin xyz="0 0 0.0174" rpy="0 0 0"/><geometry><cylinder radius="0.009" length="0.0347"/></geometry></collision></link>
  <link name="thumb_link3"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.016"/><inertia ixx="1.600e-07" ixy="0" ixz="0" iyy="1.600e-07" iyz="0" izz="1.600e-07"/></inertial><collision><origin xyz="0 0 0.0147" rpy="0 0 0"/><geometry><cylinder radius="0.008" length="0.0295"/></geometry></collision></link>
  <link name="thumb_link4"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.016"/><inertia ixx="1.600e-07" ixy="0" ixz="0" iyy="1.600e-07" iyz="0" izz="1.600e-07"/></inertial><collision><origin xyz="0 0 0.0157" rpy="0 0 0"/><geometry><cylinder radius="0.0075" length="0.0313"/></geometry></collision></link>
  <link name="thumb_tip"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.001"/><inertia ixx="1.000e-08" ixy="0" ixz="0" iyy="1.000e-08" iyz="0" izz="1.000e-08"/></inertial></link>
  <joint name="thumb_mcp" type="revolute">
    <origin xyz="0.012 0.022 0.03" rpy="-0.95 0.0 0.0"/>
    <parent link="palm"/>
    <child link="thumb_link1"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0475" upper="1.6033" effort="0.6" velocity="6.0"/>
  </joint>
  <joint name="thumb_abd" type="revolute">
    <origin xyz="0 0 0.004" rpy="0 0 0"/>
    <parent link="thumb_link1"/>
    <child link="thumb_link2"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.1387" upper="0.9324" effort="0.18" velocity="6.0"/>
  </joint>
  <joint name="thumb_pip" type="revolute">
    <origin xyz="0 0 0.0347" rpy="0 0 0"/>
    <parent link="thumb_link2"/>
    <child link="thumb_link3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.4642" upper="1.5623" effort="0.22" velocity="6.0"/>
  </joint>
  <joint name="thumb_dip" type="revolute">
    <origin xyz="0 0 0.0295" rpy="0 0 0"/>
    <parent link="thumb_link3"/>
    <child link="thumb_link4"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.4699" upper="1.5568" effort="0.2" velocity="6.0"/>
  </joint>
  <joint name="thumb_tip_fixed" type="fixed">
    <origin xyz="0 0 0.0313" rpy="0 0 0"/>
    <parent link="thumb_link4"/>
    <child link="thumb_tip"/>
  </joint>
  <link name="index_link1"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.004"/><inertia ixx="4.000e-08" ixy="0" ixz="0" iyy="4.000e-08" iyz="0" izz="4.000e-08"/></inertial></link>
  <link name="index_link2"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.025"/><inertia ixx="2.500e-07" ixy="0" ixz="0" iyy="2.500e-07" iyz="0" izz="2.500e-07"/></inertial><collision><origin xyz="0 0 0.0220" rpy="0 0 0"/><geometry><cylinder radius="0.009" length="0.0440"/></geometry></collision></link>
  <link name="index_link3"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.016"/><inertia ixx="1.600e-07" ixy="0" ixz="0" iyy="1.600e-07" iyz="0" izz="1.600e-07"/></inertial><collision><origin xyz="0 0 0.0147" rpy="0 0 0"/><geometry><cylinder radius="0.008" length="0.0295"/></geometry></collision></link>
  <link name="index_link4"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.016"/><inertia ixx="1.600e-07" ixy="0" ixz="0" iyy="1.600e-07" iyz="0" izz="1.600e-07"/></inertial><collision><origin xyz="0 0 0.0134" rpy="0 0 0"/><geometry><cylinder radius="0.0075" length="0.0267"/></geometry></collision></link>
  <link name="index_tip"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.001"/><inertia ixx="1.000e-08" ixy="0" ixz="0" iyy="1.000e-08" iyz="0" izz="1.000e-08"/></inertial></link>
  <joint name="index_mcp" type="revolute">
    <origin xyz="0.0 0.029 0.092" rpy="-0.08 0.0 0.0"/>
    <parent link="palm"/>
    <child link="index_link1"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.16" upper="1.56" effort="0.6" velocity="6.0"/>
  </joint>
  <joint name="index_abd" type="revolute">
    <origin xyz="0 0 0.004" rpy="0 0 0"/>
    <parent link="index_link1"/>
    <child link="index_link2"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.37" upper="0.37" effort="0.18" velocity="6.0"/>
  </joint>
  <joint name="index_pip" type="revolute">
    <origin xyz="0 0 0.044" rpy="0 0 0"/>
    <parent link="index_link2"/>
    <child link="index_link3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.47" upper="1.55" effort="0.22" velocity="6.0"/>
  </joint>
  <joint name="index_dip" type="revolute">
    <origin xyz="0 0 0.0295" rpy="0 0 0"/>
    <parent link="index_link3"/>
    <child link="index_link4"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.47" upper="1.57" effort="0.2" velocity="6.0"/>
  </joint>
  <joint name="index_tip_fixed" type="fixed">
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
    <parent link="index_link4"/>
    <child link="index_tip"/>
  </joint>
  <link name="middle_link1"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.004"/><inertia ixx="4.000e-08" ixy="0" ixz="0" iyy="4.000e-08" iyz="0" izz="4.000e-08"/></inertial></link>
  <link name="middle_link2"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.025"/><inertia ixx="2.500e-07" ixy="0" ixz="0" iyy="2.500e-07" iyz="0" izz="2.500e-07"/></inertial><collision><origin xyz="0 0 0.0220" rpy="0 0 0"/><geometry><cylinder radius="0.009" length="0.0440"/></geometry></collision></link>
  <link name="middle_link3"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.016"/><inertia ixx="1.600e-07" ixy="0" ixz="0" iyy="1.600e-07" iyz="0" izz="1.600e-07"/></inertial><collision><origin xyz="0 0 0.0147" rpy="0 0 0"/><geometry><cylinder radius="0.008" length="0.0295"/></geometry></collision></link>
  <link name="middle_link4"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.016"/><inertia ixx="1.600e-07" ixy="0" ixz="0" iyy="1.600e-07" iyz="0" izz="1.600e-07"/></inertial><collision><origin xyz="0 0 0.0134" rpy="0 0 0"/><geometry><cylinder radius="0.0075" length="0.0267"/></geometry></collision></link>
  <link name="middle_tip"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.001"/><inertia ixx="1.000e-08" ixy="0" ixz="0" iyy="1.000e-08" iyz="0" izz="1.000e-08"/></inertial></link>
  <joint name="middle_mcp" type="revolute">
    <origin xyz="0.0 0.008 0.095" rpy="0.0 0.0 0.0"/>
    <parent link="palm"/>
    <child link="middle_link1"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.16" upper="1.56" effort="0.6" velocity="6.0"/>
  </joint>
  <joint name="middle_abd" type="revolute">
    <origin xyz="0 0 0.004" rpy="0 0 0"/>
    <parent link="middle_link1"/>
    <child link="middle_link2"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.37" upper="0.37" effort="0.18" velocity="6.0"/>
  </joint>
  <joint name="middle_pip" type="revolute">
    <origin xyz="0 0 0.044" rpy="0 0 0"/>
    <parent link="middle_link2"/>
    <child link="middle_link3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.47" upper="1.55" effort="0.22" velocity="6.0"/>
  </joint>
  <joint name="middle_dip" type="revolute">
    <origin xyz="0 0 0.0295" rpy="0 0 0"/>
    <parent link="middle_link3"/>
    <child link="middle_link4"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.47" upper="1.57" effort="0.2" velocity="6.0"/>
  </joint>
  <joint name="middle_tip_fixed" type="fixed">
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
    <parent link="middle_link4"/>
    <child link="middle_tip"/>
  </joint>
  <link name="ring_link1"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.004"/><inertia ixx="4.000e-08" ixy="0" ixz="0" iyy="4.000e-08" iyz="0" izz="4.000e-08"/></inertial></link>
  <link name="ring_link2"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.025"/><inertia ixx="2.500e-07" ixy="0" ixz="0" iyy="2.500e-07" iyz="0" izz="2.500e-07"/></inertial><collision><origin xyz="0 0 0.0210" rpy="0 0 0"/><geometry><cylinder radius="0.009" length="0.0420"/></geometry></collision></link>
  <link name="ring_link3"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.016"/><inertia ixx="1.600e-07" ixy="0" ixz="0" iyy="1.600e-07" iyz="0" izz="1.600e-07"/></inertial><collision><origin xyz="0 0 0.0140" rpy="0 0 0"/><geometry><cylinder radius="0.008" length="0.0280"/></geometry></collision></link>
  <link name="ring_link4"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.016"/><inertia ixx="1.600e-07" ixy="0" ixz="0" iyy="1.600e-07" iyz="0" izz="1.600e-07"/></inertial><collision><origin xyz="0 0 0.0130" rpy="0 0 0"/><geometry><cylinder radius="0.0075" length="0.0260"/></geometry></collision></link>
  <link name="ring_tip"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.001"/><inertia ixx="1.000e-08" ixy="0" ixz="0" iyy="1.000e-08" iyz="0" izz="1.000e-08"/></inertial></link>
  <joint name="ring_mcp" type="revolute">
    <origin xyz="0.0 -0.013 0.089" rpy="0.07 0.0 0.0"/>
    <parent link="palm"/>
    <child link="ring_link1"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.16" upper="1.56" effort="0.6" velocity="6.0"/>
  </joint>
  <joint name="ring_abd" type="revolute">
    <origin xyz="0 0 0.004" rpy="0 0 0"/>
    <parent link="ring_link1"/>
    <child link="ring_link2"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.37" upper="0.37" effort="0.18" velocity="6.0"/>
  </joint>
  <joint name="ring_pip" type="revolute">
    <origin xyz="0 0 0.042" rpy="0 0 0"/>
    <parent link="ring_link2"/>
    <child link="ring_link3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.47" upper="1.55" effort="0.22" velocity="6.0"/>
  </joint>
  <joint name="ring_dip" type="revolute">
    <origin xyz="0 0 0.028" rpy="0 0 0"/>
    <parent link="ring_link3"/>
    <child link="ring_link4"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.47" upper="1.57" effort="0.2" velocity="6.0"/>
  </joint>
  <joint name="ring_tip_fixed" type="fixed">
    <origin xyz="0 0 0.026" rpy="0 0 0"/>
    <parent link="ring_link4"/>
    <child link="ring_tip"/>
  </joint>
  <link name="little_link1"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.004"/><inertia ixx="4.000e-08" ixy="0" ixz="0" iyy="4.000e-08" iyz="0" izz="4.000e-08"/></inertial></link>
  <link name="little_link2"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.025"/><inertia ixx="2.500e-07" ixy="0" ixz="0" iyy="2.500e-07" iyz="0" izz="2.500e-07"/></inertial><collision><origin xyz="0 0 0.0180" rpy="0 0 0"/><geometry><cylinder radius="0.009" length="0.0360"/></geometry></collision></link>
  <link name="little_link3"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.016"/><inertia ixx="1.600e-07" ixy="0" ixz="0" iyy="1.600e-07" iyz="0" izz="1.600e-07"/></inertial><collision><origin xyz="0 0 0.0120" rpy="0 0 0"/><geometry><cylinder radius="0.008" length="0.0240"/></geometry></collision></link>
  <link name="little_link4"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.016"/><inertia ixx="1.600e-07" ixy="0" ixz="0" iyy="1.600e-07" iyz="0" izz="1.600e-07"/></inertial><collision><origin xyz="0 0 0.0115" rpy="0 0 0"/><geometry><cylinder radius="0.0075" length="0.0230"/></geometry></collision></link>
  <link name="little_tip"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.001"/><inertia ixx="1.000e-08" ixy="0" ixz="0" iyy="1.000e-08" iyz="0" izz="1.000e-08"/></inertial></link>
  <joint name="little_mcp" type="revolute">
    <origin xyz="0.0 -0.033 0.078" rpy="0.14 0.0 0.0"/>
    <parent link="palm"/>
    <child link="little_link1"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.16" upper="1.56" effort="0.6" velocity="6.0"/>
  </joint>
  <joint name="little_abd" type="revolute">
    <origin xyz="0 0 0.004" rpy="0 0 0"/>
    <parent link="little_link1"/>
    <child link="little_link2"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.37" upper="0.37" effort="0.18" velocity="6.0"/>
  </joint>
  <joint name="little_pip" type="revolute">
    <origin xyz="0 0 0.036" rpy="0 0 0"/>
    <parent link="little_link2"/>
    <child link="little_link3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.47" upper="1.55" effort="0.22" velocity="6.0"/>
  </joint>
  <joint name="little_dip" type="revolute">
    <origin xyz="0 0 0.024" rpy="0 0 0"/>
    <parent link="little_link3"/>
    <child link="little_link4"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.47" upper="1.57" effort="0.2" velocity="6.0"/>
  </joint>
  <joint name="little_tip_fixed" type="fixed">
    <origin xyz="0 0 0.023" rpy="0 0 0"/>
    <parent link="little_link4"/>
    <child link="little_tip"/>
  </joint>
</robot>
