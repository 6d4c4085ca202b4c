<?xml version="1.0"?>
<!-- Franka Emika Panda, written for torch-manifold from Franka's published modified-DH parameters
     (a, d, alpha per joint; the joint i origin is RotX(alpha) TransX(a) TransZ(d), i.e.
     xyz = (a, -d sin(alpha), d cos(alpha)), rpy = (alpha, 0, 0)) and joint limits.
     Frames: panda_link0 (base) ... panda_link7, panda_link8 (flange, d = 0.107),
     panda_hand (flange rotated -pi/4 about z), two prismatic fingers (the second mimics the first)
     and panda_hand_tcp (0.1034 m past the hand). Geometry: coarse primitives for pictures only. -->
<robot name="panda">
  <material name="panda_white"><color rgba="0.9 0.9 0.9 1"/></material>
  <material name="panda_dark"><color rgba="0.2 0.2 0.2 1"/></material>
  <link name="panda_link0">
    <visual><origin xyz="0 0 0.1" rpy="0 0 0"/><geometry><cylinder radius="0.07" length="0.2"/></geometry><material name="panda_white"/></visual>
    <collision><origin xyz="0 0 0.1" rpy="0 0 0"/><geometry><cylinder radius="0.07" length="0.2"/></geometry></collision>
  </link>
  <link name="panda_link1">
    <visual><origin xyz="0 0 -0.1" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.2"/></geometry><material name="panda_white"/></visual>
    <collision><origin xyz="0 0 -0.1" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.2"/></geometry></collision>
  </link>
  <link name="panda_link2">
    <visual><origin xyz="0 -0.1 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.06" length="0.2"/></geometry><material name="panda_white"/></visual>
    <collision><origin xyz="0 -0.1 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.06" length="0.2"/></geometry></collision>
  </link>
  <link name="panda_link3">
    <visual><origin xyz="0.04 0 -0.08" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.16"/></geometry><material name="panda_white"/></visual>
    <collision><origin xyz="0.04 0 -0.08" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.16"/></geometry></collision>
  </link>
  <link name="panda_link4">
    <visual><origin xyz="-0.04 0.08 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.06" length="0.16"/></geometry><material name="panda_white"/></visual>
    <collision><origin xyz="-0.04 0.08 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.06" length="0.16"/></geometry></collision>
  </link>
  <link name="panda_link5">
    <visual><origin xyz="0 0 -0.15" rpy="0 0 0"/><geometry><cylinder radius="0.055" length="0.22"/></geometry><material name="panda_white"/></visual>
    <collision><origin xyz="0 0 -0.15" rpy="0 0 0"/><geometry><cylinder radius="0.055" length="0.22"/></geometry></collision>
  </link>
  <link name="panda_link6">
    <visual><origin xyz="0.044 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.055" length="0.1"/></geometry><material name="panda_white"/></visual>
    <collision><origin xyz="0.044 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.055" length="0.1"/></geometry></collision>
  </link>
  <link name="panda_link7">
    <visual><origin xyz="0 0 0.05" rpy="0 0 0"/><geometry><cylinder radius="0.05" length="0.1"/></geometry><material name="panda_white"/></visual>
    <collision><origin xyz="0 0 0.05" rpy="0 0 0"/><geometry><cylinder radius="0.05" length="0.1"/></geometry></collision>
  </link>
  <link name="panda_link8"/>
  <link name="panda_hand">
    <visual><origin xyz="0 0 0.03" rpy="0 0 0"/><geometry><box size="0.06 0.2 0.06"/></geometry><material name="panda_dark"/></visual>
    <collision><origin xyz="0 0 0.03" rpy="0 0 0"/><geometry><box size="0.06 0.2 0.06"/></geometry></collision>
  </link>
  <link name="panda_leftfinger">
    <visual><origin xyz="0 0.01 0.025" rpy="0 0 0"/><geometry><box size="0.02 0.02 0.05"/></geometry><material name="panda_dark"/></visual>
    <collision><origin xyz="0 0.01 0.025" rpy="0 0 0"/><geometry><box size="0.02 0.02 0.05"/></geometry></collision>
  </link>
  <link name="panda_rightfinger">
    <visual><origin xyz="0 -0.01 0.025" rpy="0 0 0"/><geometry><box size="0.02 0.02 0.05"/></geometry><material name="panda_dark"/></visual>
    <collision><origin xyz="0 -0.01 0.025" rpy="0 0 0"/><geometry><box size="0.02 0.02 0.05"/></geometry></collision>
  </link>
  <link name="panda_hand_tcp"/>
  <joint name="panda_joint1" type="revolute">
    <parent link="panda_link0"/><child link="panda_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint2" type="revolute">
    <parent link="panda_link1"/><child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint3" type="revolute">
    <parent link="panda_link2"/><child link="panda_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint4" type="revolute">
    <parent link="panda_link3"/><child link="panda_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint5" type="revolute">
    <parent link="panda_link4"/><child link="panda_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>
  <joint name="panda_joint6" type="revolute">
    <parent link="panda_link5"/><child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.61"/>
  </joint>
  <joint name="panda_joint7" type="revolute">
    <parent link="panda_link6"/><child link="panda_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>
  <joint name="panda_joint8" type="fixed">
    <parent link="panda_link7"/><child link="panda_link8"/><origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
  <joint name="panda_hand_joint" type="fixed">
    <parent link="panda_link8"/><child link="panda_hand"/><origin xyz="0 0 0" rpy="0 0 -0.7853981633974483"/>
  </joint>
  <joint name="panda_hand_tcp_joint" type="fixed">
    <parent link="panda_hand"/><child link="panda_hand_tcp"/><origin xyz="0 0 0.1034" rpy="0 0 0"/>
  </joint>
  <joint name="panda_finger_joint1" type="prismatic">
    <parent link="panda_hand"/><child link="panda_leftfinger"/><origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 1 0"/><limit lower="0.0" upper="0.04" effort="100" velocity="0.2"/>
  </joint>
  <joint name="panda_finger_joint2" type="prismatic">
    <parent link="panda_hand"/><child link="panda_rightfinger"/><origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/><limit lower="0.0" upper="0.04" effort="100" velocity="0.2"/>
    <mimic joint="panda_finger_joint1"/>
  </joint>
</robot>
