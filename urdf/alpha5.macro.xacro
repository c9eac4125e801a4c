<?xml version="1.0"?>
<!--
  Reach Alpha 5 (joints axis_e ... axis_a): the xacro macro of this project's own description.

  Written from the manufacturer's published kinematic and dynamic properties (standard DH table, link masses,
  centres of mass and inertias): docs/kinematics.md §1-§2 gives the numbers and their source. Geometry is primitive
  (20 mm radius cylinders along each link, boxes for the jaws): good for RViz / Foxglove, not a collision model.

  Frames. Each DH row i, T_i = Rz(theta_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i), is written as two joints:
    the revolute joint axis_<x>, origin Rz(offset_i), rotating about its z axis by the firmware's angle theta_i,
    into link_<x> (the frame the datasheet gives that link's mass properties in), then
    a fixed joint Tz(d_i) Tx(a_i) Rx(alpha_i) into link_<x>_dh (the DH frame after row i).
  So the joint angles are exactly the angles the arm reports, and link_<x> carries the datasheet inertial as is
  (products of inertia with the sign flipped: the datasheet gives +integral(xy dm), a URDF wants the tensor).
  base_link is the DH frame {0}; the mount joint places it in parent_link: upright (identity) or inverted
  (Rx(pi), hanging under the vehicle). tcp: 180 mm down the forearm, z out of the jaws.

  Limits: position, velocity and effort of the joint table, reach_nnmpc/arm.py (effort = current limit x Kt x Gr x eta);
  test/test_description.py holds them, the kinematics and the inertias equal to the Python side.
-->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">

  <!-- standard DH rows (m, rad), docs/kinematics.md §1.1 -->
  <xacro:property name="theta_c" value="${atan(40.0 / 145.3)}"/>
  <xacro:property name="dh_e_d" value="0.0462"/>
  <xacro:property name="dh_e_offset" value="${pi}"/>
  <xacro:property name="dh_e_a" value="0.020"/>
  <xacro:property name="dh_e_alpha" value="${pi / 2}"/>
  <xacro:property name="dh_d_d" value="0.0"/>
  <xacro:property name="dh_d_offset" value="${theta_c - pi / 2}"/>
  <xacro:property name="dh_d_a" value="${sqrt(0.040**2 + 0.1453**2)}"/>
  <xacro:property name="dh_d_alpha" value="${pi}"/>
  <xacro:property name="dh_c_d" value="0.0"/>
  <xacro:property name="dh_c_offset" value="${theta_c - pi / 2}"/>
  <xacro:property name="dh_c_a" value="0.020"/>
  <xacro:property name="dh_c_alpha" value="${-pi / 2}"/>
  <xacro:property name="dh_b_d" value="-0.180"/>
  <xacro:property name="dh_b_offset" value="${pi / 2}"/>
  <xacro:property name="dh_b_a" value="0.0"/>
  <xacro:property name="dh_b_alpha" value="${pi / 2}"/>
  <xacro:property name="link_radius" value="0.020"/>
  <xacro:property name="tcp_distance" value="0.180"/>

  <material name="alpha5_grey"><color rgba="0.25 0.25 0.27 1"/></material>
  <material name="alpha5_dark"><color rgba="0.08 0.08 0.08 1"/></material>

  <!-- A link's datasheet inertial: mass [kg], COM [mm], inertia about the COM [kg mm^2], products SolidWorks-signed -->
  <xacro:macro name="datasheet_inertial" params="mass x y z ixx iyy izz ixy ixz iyz">
    <inertial>
      <origin xyz="${x * 1e-3} ${y * 1e-3} ${z * 1e-3}" rpy="0 0 0"/>
      <mass value="${mass}"/>
      <inertia ixx="${ixx * 1e-6}" iyy="${iyy * 1e-6}" izz="${izz * 1e-6}"
               ixy="${-ixy * 1e-6}" ixz="${-ixz * 1e-6}" iyz="${-iyz * 1e-6}"/>
    </inertial>
  </xacro:macro>

  <!-- A cylinder from the link origin to (a, 0, d): the link's segment to the next joint -->
  <xacro:macro name="segment" params="a d">
    <xacro:property name="length" value="${sqrt(a**2 + d**2)}"/>
    <visual>
      <origin xyz="${a / 2} 0 ${d / 2}" rpy="0 ${atan2(a, d)} 0"/>
      <geometry><cylinder radius="${link_radius}" length="${length}"/></geometry>
      <material name="alpha5_grey"/>
    </visual>
    <collision>
      <origin xyz="${a / 2} 0 ${d / 2}" rpy="0 ${atan2(a, d)} 0"/>
      <geometry><cylinder radius="${link_radius}" length="${length}"/></geometry>
    </collision>
  </xacro:macro>

  <!-- One DH row: revolute joint (origin Rz(offset)) into the link, then the fixed Tz(d) Tx(a) Rx(alpha) -->
  <xacro:macro name="dh_row" params="prefix axis parent d offset a alpha lower upper velocity effort *inertial">
    <joint name="${prefix}axis_${axis}" type="revolute">
      <parent link="${parent}"/>
      <child link="${prefix}link_${axis}"/>
      <origin xyz="0 0 0" rpy="0 0 ${offset}"/>
      <axis xyz="0 0 1"/>
      <limit lower="${lower}" upper="${upper}" velocity="${velocity}" effort="${effort}"/>
    </joint>
    <link name="${prefix}link_${axis}">
      <xacro:insert_block name="inertial"/>
      <xacro:segment a="${a}" d="${d}"/>
    </link>
    <joint name="${prefix}link_${axis}_dh_joint" type="fixed">
      <parent link="${prefix}link_${axis}"/>
      <child link="${prefix}link_${axis}_dh"/>
      <origin xyz="${a} 0 ${d}" rpy="${alpha} 0 0"/>
    </joint>
    <link name="${prefix}link_${axis}_dh"/>
  </xacro:macro>

  <xacro:macro name="alpha5" params="prefix:='' parent_link mount:=upright">
    <xacro:if value="${mount not in ('upright', 'inverted')}">
      ${xacro.fatal("mount must be 'upright' or 'inverted', got '" + str(mount) + "'")}
    </xacro:if>
    <joint name="${prefix}mount" type="fixed">
      <parent link="${parent_link}"/>
      <child link="${prefix}base_link"/>
      <origin xyz="0 0 0" rpy="${pi if mount == 'inverted' else 0} 0 0"/>
    </joint>
    <!-- the fixed base housing, DS link 0 -->
    <link name="${prefix}base_link">
      <xacro:datasheet_inertial mass="0.234" x="-52.425" y="-7.120" z="-0.037"
          ixx="45.012" iyy="393.932" izz="397.995" ixy="2.832" ixz="-4.115" iyz="-0.010"/>
      <visual>
        <origin xyz="-0.0525 0 0" rpy="0 ${pi / 2} 0"/>
        <geometry><cylinder radius="${link_radius}" length="0.105"/></geometry>
        <material name="alpha5_grey"/>
      </visual>
      <collision>
        <origin xyz="-0.0525 0 0" rpy="0 ${pi / 2} 0"/>
        <geometry><cylinder radius="${link_radius}" length="0.105"/></geometry>
      </collision>
    </link>

    <xacro:dh_row prefix="${prefix}" axis="e" parent="${prefix}base_link" d="${dh_e_d}" offset="${dh_e_offset}"
        a="${dh_e_a}" alpha="${dh_e_alpha}" lower="0.0" upper="6.10" velocity="0.5236" effort="9.0980">
      <xacro:datasheet_inertial mass="0.161" x="7.746" y="0.112" z="25.038"
          ixx="109.469" iyy="122.362" izz="43.987" ixy="0.808" ixz="29.828" iyz="0.544"/>
    </xacro:dh_row>
    <xacro:dh_row prefix="${prefix}" axis="d" parent="${prefix}link_e_dh" d="${dh_d_d}" offset="${dh_d_offset}"
        a="${dh_d_a}" alpha="${dh_d_alpha}" lower="0.0" upper="3.49" velocity="0.5236" effort="9.0980">
      <xacro:datasheet_inertial mass="0.380" x="73.563" y="-0.091" z="-0.734"
          ixx="82.697" iyy="847.148" izz="868.483" ixy="-74.836" ixz="-1.866" iyz="0.317"/>
    </xacro:dh_row>
    <xacro:dh_row prefix="${prefix}" axis="c" parent="${prefix}link_d_dh" d="${dh_c_d}" offset="${dh_c_offset}"
        a="${dh_c_a}" alpha="${dh_c_alpha}" lower="0.0" upper="3.22" velocity="0.5236" effort="9.0980">
      <xacro:datasheet_inertial mass="0.142" x="11.188" y="-16.660" z="0.148"
          ixx="63.596" iyy="40.651" izz="75.158" ixy="-21.363" ixz="-0.802" iyz="0.337"/>
    </xacro:dh_row>
    <!-- link B: forearm, wrist and the closed jaws (the datasheet includes the jaws' mass here) -->
    <xacro:dh_row prefix="${prefix}" axis="b" parent="${prefix}link_c_dh" d="${dh_b_d}" offset="${dh_b_offset}"
        a="${dh_b_a}" alpha="${dh_b_alpha}" lower="0.0" upper="5.70" velocity="0.8727" effort="1.4206">
      <xacro:datasheet_inertial mass="0.355" x="-0.030" y="-1.482" z="-100.881"
          ixx="615.921" iyy="625.307" izz="62.574" ixy="0.067" ixz="-7.916" iyz="-0.428"/>
    </xacro:dh_row>

    <!-- the tool point: on the forearm axis, z out of the jaws (y = -y of link B) -->
    <joint name="${prefix}tcp_joint" type="fixed">
      <parent link="${prefix}link_b"/>
      <child link="${prefix}tcp"/>
      <origin xyz="0 0 ${-tcp_distance}" rpy="${pi} 0 0"/>
    </joint>
    <link name="${prefix}tcp"/>

    <!-- the jaws: one finger fixed to the wrist, one on the push rod axis_a (0-15 mm opening). Their mass is in
         link B's datasheet inertial, so the moving finger carries none. -->
    <link name="${prefix}jaw_fixed">
      <visual>
        <origin xyz="0 0 0" rpy="0 0 0"/>
        <geometry><box size="0.008 0.024 0.040"/></geometry>
        <material name="alpha5_dark"/>
      </visual>
    </link>
    <joint name="${prefix}jaw_fixed_joint" type="fixed">
      <parent link="${prefix}link_b"/>
      <child link="${prefix}jaw_fixed"/>
      <origin xyz="-0.012 0 ${-tcp_distance + 0.020}" rpy="0 0 0"/>
    </joint>
    <joint name="${prefix}axis_a" type="prismatic">
      <parent link="${prefix}link_b"/>
      <child link="${prefix}jaw_moving"/>
      <origin xyz="0.012 0 ${-tcp_distance + 0.020}" rpy="0 0 0"/>
      <axis xyz="1 0 0"/>
      <!-- effort: the jaw force is not published; URDF needs a value -->
      <limit lower="0.0" upper="0.015" velocity="0.003" effort="10.0"/>
    </joint>
    <link name="${prefix}jaw_moving">
      <visual>
        <origin xyz="0 0 0" rpy="0 0 0"/>
        <geometry><box size="0.008 0.024 0.040"/></geometry>
        <material name="alpha5_dark"/>
      </visual>
    </link>
  </xacro:macro>
</robot>
