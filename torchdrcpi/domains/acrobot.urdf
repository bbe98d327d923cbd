<?xml version="1.0"?>
<!--
  The acrobot of the paper: two links in the x-y plane hanging from a pivot at the
  origin, y pointing up. Both joints rotate about z; at zero angles both links hang
  straight down (-y). Joint "shoulder" is θ (unactuated), joint "elbow" is ψ
  (actuated, relative to link 1). Frames: link1_com / link2_com at the centres of
  mass, elbow at the end of link 1 (start of link 2), tip at the end of link 2.
  Lengths are the paper's (l1 = l2 = 1, lc1 = lc2 = 0.5, m1 = m2 = 1, I1 = I2 = 1);
  torchdrcpi rewrites the joint origins when the domain's parameters differ.
-->
<robot name="acrobot">
  <link name="base"/>

  <link name="link1">
    <inertial>
      <origin xyz="0 -0.5 0"/>
      <mass value="1.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="1.0"/>
    </inertial>
  </link>
  <link name="link1_com"/>

  <link name="link2">
    <inertial>
      <origin xyz="0 -0.5 0"/>
      <mass value="1.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="1.0"/>
    </inertial>
  </link>
  <link name="link2_com"/>
  <link name="tip"/>

  <joint name="shoulder" type="continuous">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="link1_com_joint" type="fixed">
    <parent link="link1"/>
    <child link="link1_com"/>
    <origin xyz="0 -0.5 0"/>
  </joint>
  <joint name="elbow" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 -1.0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="link2_com_joint" type="fixed">
    <parent link="link2"/>
    <child link="link2_com"/>
    <origin xyz="0 -0.5 0"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="0 -1.0 0"/>
  </joint>
</robot>
