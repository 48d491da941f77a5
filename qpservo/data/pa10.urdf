<?xml version="1.0"?>
<!-- Mitsubishi PA10 7-DOF arm of the 2016 RoVi1 workcell (RobWork PA10/pa10.xml, ScenePA10RoVi1.wc.xml),
     written in SI units. Each RobWork joint frame = parent * fixed transform * Rz(q); here the fixed
     transform is the joint origin and the axis is z. RobWork "RPY a b c" (deg) = Rz(a) Ry(b) Rx(c);
     URDF rpy="r p y" (rad) = Rz(y) Ry(p) Rx(r). Transform blocks [R | p] were converted to rpy exactly
     (all rotations are multiples of 90 deg). Limits: deg -> rad, deg/s -> rad/s. Acceleration limits
     (not part of URDF) are passed to Robot.from_urdf by qpservo.models.pa10(). -->
<robot name="pa10">
  <link name="world"/>
  <link name="pa10_base"/>
  <!-- WORLD -> Foot -> Robot (Pos 0 0 0.815, RPY -90 0 0 deg) -> PA10.Base -->
  <joint name="robot_mount" type="fixed">
    <parent link="world"/>
    <child link="pa10_base"/>
    <origin xyz="0 0 0.815" rpy="0 0 -1.5707963267948966"/>
  </joint>
  <link name="link1"/>
  <joint name="joint1" type="revolute">
    <parent link="pa10_base"/>
    <child link="link1"/>
    <origin xyz="0 0 0.211" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="1.5707963267948966" effort="1000"/>
  </joint>
  <link name="link2"/>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.105" rpy="-1.5707963267948966 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.6406094968746698" upper="1.6406094968746698" velocity="1.6406094968746698" effort="1000"/>
  </joint>
  <link name="link3"/>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.45 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="3.141592653589793" effort="1000"/>
  </joint>
  <link name="link4"/>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.4958208303518914" upper="2.4958208303518914" velocity="2.4958208303518914" effort="1000"/>
  </joint>
  <link name="link5"/>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.5 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.71238898038469" upper="4.71238898038469" velocity="4.71238898038469" effort="1000"/>
  </joint>
  <link name="link6"/>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="2.0943951023931953" effort="1000"/>
  </joint>
  <link name="link7"/>
  <joint name="joint7" type="revolute">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0.08 0 0" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="6.283185307179586" effort="1000"/>
  </joint>
  <!-- Tool = PA10.Joint7; Camera = Tool * Trans(0, 0, 0.055): the optical frame (x right, y down, z forward) -->
  <link name="tool"/>
  <joint name="tool_joint" type="fixed"><parent link="link7"/><child link="tool"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>
  <link name="camera"/>
  <joint name="camera_joint" type="fixed"><parent link="tool"/><child link="camera"/><origin xyz="0 0 0.055" rpy="0 0 0"/></joint>
  <!-- CameraSim = Camera * RPY(0, 0, 180 deg): RobWork's OpenGL-style camera, looking along its -z -->
  <link name="camera_sim"/>
  <joint name="camera_sim_joint" type="fixed"><parent link="camera"/><child link="camera_sim"/><origin xyz="0 0 0" rpy="3.141592653589793 0 0"/></joint>
</robot>
