# description_node parameters (reach_nnmpc/nodes/description_node.py). `/**/description_node:` matches the node in
# any namespace. On the vehicle the launch file starts robot_state_publisher instead (same xacro arguments).
/**/description_node:
  ros__parameters:
    prefix: ""            # prefix of every link and joint name of the description
    parent_link: world    # the link base_link hangs from
    mount: upright        # upright | inverted (base rolled by pi, hanging under the vehicle)
    xacro_file: ""        # "" = the packaged urdf/alpha5.urdf.xacro
