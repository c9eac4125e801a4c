<?xml version="1.0"?>
<!--
  Reach Alpha 5, standalone: `xacro alpha5.urdf.xacro [prefix:=alpha_] [parent_link:=world] [mount:=inverted]`.
  To put the arm on a vehicle description, include alpha5.macro.xacro there and call
  <xacro:alpha5 prefix="..." parent_link="vehicle_link" mount="inverted"/> instead.
-->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="alpha5">
  <xacro:arg name="prefix" default=""/>
  <xacro:arg name="parent_link" default="world"/>
  <xacro:arg name="mount" default="upright"/>
  <xacro:include filename="alpha5.macro.xacro"/>

  <link name="$(arg parent_link)"/>
  <xacro:alpha5 prefix="$(arg prefix)" parent_link="$(arg parent_link)" mount="$(arg mount)"/>
</robot>
