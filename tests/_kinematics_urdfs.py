"""Small URDF strings for the kinematics tests (not a test module)."""

# A branched robot with what real files contain: package:// meshes (never loaded), a fixed world
# joint, non-z and unnormalised axes, a prismatic joint, a continuous joint, two fingers (the
# second mimics the first with multiplier and offset) and a second end effector (a camera).
BRANCHED = """<?xml version="1.0"?>
<robot name="branched">
  <link name="world"/>
  <link name="base">
    <visual><geometry><mesh filename="package://fake_description/meshes/base.dae"/></geometry></visual>
    <collision><geometry><mesh filename="package://fake_description/meshes/base.stl" scale="0.001 0.001 0.001"/></geometry></collision>
  </link>
  <link name="l1"/>
  <link name="l2"><visual><geometry><mesh filename="package://fake_description/meshes/l2.obj"/></geometry></visual></link>
  <link name="l3"/>
  <link name="l4"/>
  <link name="palm"/>
  <link name="finger_a"/>
  <link name="finger_b"/>
  <link name="tool"/>
  <link name="camera"/>
  <joint name="world_joint" type="fixed">
    <parent link="world"/><child link="base"/><origin xyz="0.1 -0.2 0.05" rpy="0 0 0.3"/>
  </joint>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/><origin xyz="0 0 0.2" rpy="0.1 -0.2 0.3"/>
    <axis xyz="0 0 1"/><limit lower="-2.0" upper="2.0" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/><origin xyz="0.05 0.1 0.3" rpy="1.5707963267948966 0 0.2"/>
    <axis xyz="0 2 0"/><limit lower="-7" upper="7" effort="1" velocity="1"/>
  </joint>
  <joint name="j3" type="prismatic">
    <parent link="l2"/><child link="l3"/><origin xyz="0.2 0 0" rpy="0 0.4 0"/>
    <axis xyz="1 0 0"/><limit lower="-0.1" upper="0.3" effort="1" velocity="1"/>
  </joint>
  <joint name="j4" type="continuous">
    <parent link="l3"/><child link="l4"/><origin xyz="0 0.1 0.15" rpy="-0.3 0.2 0.1"/>
    <axis xyz="0.6 0 0.8"/>
  </joint>
  <joint name="palm_joint" type="fixed">
    <parent link="l4"/><child link="palm"/><origin xyz="0 0 0.1" rpy="0 0 -0.7853981633974483"/>
  </joint>
  <joint name="finger_a_joint" type="prismatic">
    <parent link="palm"/><child link="finger_a"/><origin xyz="0 0 0.05"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="1" velocity="1"/>
  </joint>
  <joint name="finger_b_joint" type="prismatic">
    <parent link="palm"/><child link="finger_b"/><origin xyz="0 0 0.05"/>
    <axis xyz="0 -1 0"/><limit lower="0" upper="0.04" effort="1" velocity="1"/>
    <mimic joint="finger_a_joint" multiplier="1.5" offset="0.01"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="palm"/><child link="tool"/><origin xyz="0.01 0.02 0.12" rpy="0.5 0 0"/>
  </joint>
  <joint name="camera_joint" type="fixed">
    <parent link="l1"/><child link="camera"/><origin xyz="0 0.05 0.1" rpy="0 1.0 0"/>
  </joint>
</robot>
"""

NO_MOVING_JOINT = """<robot name="r"><link name="a"/><link name="b"/>
<joint name="f" type="fixed"><parent link="a"/><child link="b"/></joint></robot>"""

UNKNOWN_LINK = """<robot name="r"><link name="a"/>
<joint name="j" type="revolute"><parent link="a"/><child link="ghost"/></joint></robot>"""

NOT_A_ROBOT = """<model name="r"><link name="a"/></model>"""

TRUNCATED = """<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="revolute">"""

FLOATING = """<robot name="r"><link name="a"/><link name="b"/>
<joint name="j" type="floating"><parent link="a"/><child link="b"/></joint></robot>"""
