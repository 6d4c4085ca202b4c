<?xml version="1.0"?>
<!-- 3-link planar arm of torch-manifold: link lengths 0.3, 0.25, 0.2 m, continuous joints about z.
     The tip link is 0.2 m past joint 3; it matches torch_manifold.PlanarArm((0.3, 0.25, 0.2)). -->
<robot name="planar3">
  <link name="base"><visual><geometry><cylinder radius="0.03" length="0.02"/></geometry></visual></link>
  <link name="link1"><visual><origin xyz="0.15 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.015" length="0.3"/></geometry></visual></link>
  <link name="link2"><visual><origin xyz="0.125 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.015" length="0.25"/></geometry></visual></link>
  <link name="link3"><visual><origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.015" length="0.2"/></geometry></visual></link>
  <link name="tip"/>
  <joint name="joint1" type="continuous">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0.0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="joint2" type="continuous">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="joint3" type="continuous">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0.25 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <parent link="link3"/><child link="tip"/><origin xyz="0.2 0 0" rpy="0 0 0"/>
  </joint>
</robot>
