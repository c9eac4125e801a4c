"""description_node: publishes the arm's URDF on /robot_description, where robot_state_publisher is not installed.

Parameters (defaults: reach_nnmpc.interfaces.DESCRIPTION_PARAMETERS; config/description.yaml repeats them)
  prefix        link and joint name prefix
  parent_link   the link base_link hangs from
  mount         upright | inverted
  xacro_file    "" = the packaged urdf/alpha5.urdf.xacro

Topics (names: reach_nnmpc.interfaces)
  pub  robot_description  std_msgs/String (reliable, transient local)

The URDF is expanded once at start (reach_nnmpc/description.py) and published latched, like robot_state_publisher
publishes it, so a late subscriber (Foxglove, RViz, the logger) still gets it. On the vehicle the launch file starts
robot_state_publisher instead, which also turns /joint_states into /tf. A bad argument is exit code 2.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from reach_nnmpc.description import DescriptionError, robot_description
from reach_nnmpc.interfaces import DESCRIPTION_NODE, DESCRIPTION_PARAMETERS, ROBOT_DESCRIPTION
from reach_nnmpc.nodes.params import ParameterError, declare_and_get
from reach_nnmpc.nodes.runner import run_node

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""robot_state_publisher's QoS for robot_description: one message, kept for late subscribers."""


class DescriptionNode(Node):
    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(DESCRIPTION_NODE, **node_kwargs)
        p = declare_and_get(self, DESCRIPTION_PARAMETERS)
        try:
            self.urdf = robot_description(p["prefix"], p["parent_link"], p["mount"], p["xacro_file"] or None)
        except DescriptionError as exc:
            raise ParameterError(str(exc)) from None
        self.publisher = self.create_publisher(String, ROBOT_DESCRIPTION, LATCHED)
        self.publisher.publish(String(data=self.urdf))
        self.get_logger().info(f"published robot_description ({len(self.urdf)} characters, mount {p['mount']}, "
                               f"prefix {p['prefix']!r})")


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(DESCRIPTION_NODE, DescriptionNode, argv)


if __name__ == "__main__":
    sys.exit(main())
