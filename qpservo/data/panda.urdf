<?xml version="1.0"?>
<!-- Franka Emika Panda 7-DOF arm with a camera on its flange, for qpservo.

     Kinematics: written by hand from the modified Denavit-Hartenberg table (Craig's convention) of
     Franka's documentation ("Robot and interface specifications", Denavit-Hartenberg parameters),
     not copied from another URDF:

       joint   a [m]     d [m]    alpha [rad]   theta
       1       0         0.333    0             q1
       2       0         0        -pi/2         q2
       3       0         0.316    pi/2          q3
       4       0.0825    0        pi/2          q4
       5       -0.0825   0.384    -pi/2         q5
       6       0         0        pi/2          q6
       7       0.088     0        pi/2          q7
       flange  0         0.107    0             0

     Frame i = frame (i-1) * RotX(alpha) * TransX(a) * RotZ(theta_i) * TransZ(d). RotZ and TransZ
     commute, so each joint's URDF origin is RotX(alpha) TransX(a) TransZ(d): rpy = (alpha, 0, 0),
     xyz = (a, -d sin(alpha), d cos(alpha)), and the joint turns about its own z axis. panda_link{i}
     is the DH frame i; panda_link8 is the flange (Franka's F frame). The base panda_link0 sits at
     the world origin.

     Limits (Franka, "Robot and interface specifications", joint space, Panda):
       q_min [rad]      -2.8973 -1.7628 -2.8973 -3.0718 -2.8973 -0.0175 -2.8973
       q_max [rad]       2.8973  1.7628  2.8973 -0.0698  2.8973  3.7525  2.8973
       qdot_max [rad/s]  2.1750  2.1750  2.1750  2.1750  2.6100  2.6100  2.6100
       qddot_max [rad/s^2]  15  7.5  10  12.5  15  20  20
       qdddot_max [rad/s^3] 7500 3750 5000 6250 7500 10000 10000
       tau_max [N m]     87 87 87 87 12 12 12
     URDF carries position, velocity and effort; qpservo.models.panda() passes the acceleration
     limits to Robot.from_urdf and exposes the jerk limits as PANDA_JERK_LIMITS (qpservo has no jerk
     limit).

     Camera (qpservo's choice, not a Franka part): the optical frame "camera" (x right, y down,
     z forward along the flange's z) is flange * RotZ(45 deg) * Trans(0, -0.06, 0.04) m: 4 cm in front
     of the flange face, 6 cm off its axis on the image's top side, its image x axis 45 deg from the
     flange's x (at the ready pose: image x = world -y, image y = world -x, looking down). -->
<robot name="panda">
  <link name="world"/>
  <link name="panda_link0"/>
  <joint name="panda_base" type="fixed">
    <parent link="world"/>
    <child link="panda_link0"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="panda_link1"/>
  <joint name="panda_joint1" type="revolute">
    <parent link="panda_link0"/>
    <child link="panda_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87"/>
  </joint>
  <link name="panda_link2"/>
  <joint name="panda_joint2" type="revolute">
    <parent link="panda_link1"/>
    <child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" velocity="2.175" effort="87"/>
  </joint>
  <link name="panda_link3"/>
  <joint name="panda_joint3" type="revolute">
    <parent link="panda_link2"/>
    <child link="panda_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87"/>
  </joint>
  <link name="panda_link4"/>
  <joint name="panda_joint4" type="revolute">
    <parent link="panda_link3"/>
    <child link="panda_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" velocity="2.175" effort="87"/>
  </joint>
  <link name="panda_link5"/>
  <joint name="panda_joint5" type="revolute">
    <parent link="panda_link4"/>
    <child link="panda_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="12"/>
  </joint>
  <link name="panda_link6"/>
  <joint name="panda_joint6" type="revolute">
    <parent link="panda_link5"/>
    <child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" velocity="2.61" effort="12"/>
  </joint>
  <link name="panda_link7"/>
  <joint name="panda_joint7" type="revolute">
    <parent link="panda_link6"/>
    <child link="panda_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="12"/>
  </joint>
  <link name="panda_link8"/>
  <joint name="panda_joint8" type="fixed">
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
  <link name="camera"/>
  <!-- Rz(45 deg) * (0, -0.06, 0.04) = (0.06 sin 45, -0.06 cos 45, 0.04) -->
  <joint name="camera_mount" type="fixed">
    <parent link="panda_link8"/>
    <child link="camera"/>
    <origin xyz="0.04242640687119285 -0.04242640687119285 0.04" rpy="0 0 0.7853981633974483"/>
  </joint>
</robot>
