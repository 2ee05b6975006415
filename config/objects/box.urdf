<?xml version="1.0"?>
<!-- box: a free object, one link `box`, a box 0.3 x 0.1 x 0.1 m (long axis = x), mass 0.5 kg, -->
<!-- COM at the origin (the box centre). Faces: x = +-0.15, y = +-0.05, z = +-0.05. -->
<!-- Inertia of a solid box: ixx = m (0.1^2 + 0.1^2) / 12, iyy = izz = m (0.3^2 + 0.1^2) / 12. -->
<robot name="box">
  <material name="cardboard"><color rgba="0.78 0.6 0.38 1"/></material>
  <link name="box">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000833333333" ixy="0" ixz="0" iyy="0.00416666667" iyz="0" izz="0.00416666667"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.3 0.1 0.1"/></geometry>
      <material name="cardboard"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.3 0.1 0.1"/></geometry>
    </collision>
  </link>
</robot>
