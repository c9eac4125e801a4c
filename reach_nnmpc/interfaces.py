"""The names and defaults the nodes, the bag readers and the replay share: one definition each.

- Topic names as the nodes create them (``JOINT_STATES``, ``EFFORT_COMMANDS``, the private ``~/...`` ones), so that
  a namespace or a remap moves them all, and the names they get in a stack launched in the root namespace, which is
  what a bag holds (``*_TOPIC``: the readers, ``collect``, the replay).
- The names of the ``/diagnostics`` statuses other modules look for (``DRIVER_STATUS_NAME``).
- The nodes' parameter defaults (``DRIVER_PARAMETERS``, ``NNMPC_NODE_PARAMETERS``, ``LOGGER_PARAMETERS``,
  ``DESCRIPTION_PARAMETERS``);
  ``config/*.yaml`` repeats them for the launch file and a test checks that both agree. The NNMPC's tuned values
  (weights, bounds, budgets) are ``MPCConfig``'s defaults, not repeated here (``nodes/nnmpc_node.py`` declares them
  from it).

No ROS here: an empty list parameter is an :class:`EmptyList` of its element type (ROS needs the type of an empty
array), which ``nodes/params.py`` turns into the rclpy parameter type.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from reach_nnmpc.arm import CONTROLLED_JOINTS

# --- nodes ---------------------------------------------------------------------------------------------------------
DRIVER_NODE = "driver_node"
NNMPC_NODE = "nnmpc_node"
LOGGER_NODE = "logger_node"
DESCRIPTION_NODE = "description_node"

# --- topics, as the nodes create them --------------------------------------------------------------------------------
JOINT_STATES = "/joint_states"
"""driver_node → nnmpc_node: ``sensor_msgs/JointState`` of all five joints."""
EFFORT_COMMANDS = "effort_controller/commands"
"""nnmpc_node → driver_node: ``std_msgs/Float64MultiArray``, N·m per controlled joint (ros2_control's name,
relative so that a namespace moves it)."""
DIAGNOSTICS = "/diagnostics"
APPLIED_EFFORT = "~/applied_effort"
"""driver_node: the torque actually sent, after clamping."""
SERIAL_RX = "~/serial/rx"
SERIAL_TX = "~/serial/tx"
"""driver_node, with ``capture_serial``: the raw bytes of every read() / write(), ``std_msgs/UInt8MultiArray``."""
GRIPPER = "~/gripper"
"""driver_node: jaw opening [m] (``std_msgs/Float64``), 0–0.015, in position mode within the jaws' current limit."""
REFERENCE = "~/reference"
STATUS = "~/status"
PREDICTED = "~/predicted"
"""nnmpc_node: the reference it tracks, one status per solve, the predicted horizon."""
CONFIG = "~/config"
"""nnmpc_node: ``std_msgs/String`` (JSON, latched: transient local, published once) — the effective controller
configuration (every ``MPCConfig`` field) and the model file's sha256, what a replay of the bag must use."""
GOAL_POINT = "~/goal_point"
"""nnmpc_node: ``geometry_msgs/PointStamped`` in the base frame → inverse kinematics → the joint reference."""
JOINT_TRAJECTORY = "~/joint_trajectory"
"""nnmpc_node: ``trajectory_msgs/JointTrajectory`` (joint_trajectory_controller's convention) → the reference."""
MARKERS = "~/markers"
ACTIVE_REFERENCE = "~/active_reference"
SOLVE_MS = "~/solve_ms"
"""nnmpc_node: ``visualization_msgs/MarkerArray`` (arm, plan, reference, target), the reference each solve used
(``sensor_msgs/JointState``), each solve's time (``std_msgs/Float64``)."""
ROBOT_DESCRIPTION = "robot_description"
"""description_node (or robot_state_publisher): the URDF, ``std_msgs/String``, transient local."""


def resolve(name: str, node: str, namespace: str = "/") -> str:
    """The full name of topic ``name`` created by ``node`` in ``namespace`` (ROS 2 name resolution, no remaps)."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    if name.startswith("/"):
        return name
    if name.startswith("~/"):
        return f"{ns}/{node}/{name[2:]}"
    return f"{ns}/{name}"


# --- topics, as a stack launched in the root namespace records them (bags) ------------------------------------------
JOINT_STATES_TOPIC = resolve(JOINT_STATES, DRIVER_NODE)
EFFORT_COMMANDS_TOPIC = resolve(EFFORT_COMMANDS, NNMPC_NODE)
DIAGNOSTICS_TOPIC = resolve(DIAGNOSTICS, DRIVER_NODE)
APPLIED_EFFORT_TOPIC = resolve(APPLIED_EFFORT, DRIVER_NODE)
SERIAL_RX_TOPIC = resolve(SERIAL_RX, DRIVER_NODE)
SERIAL_TX_TOPIC = resolve(SERIAL_TX, DRIVER_NODE)
REFERENCE_TOPIC = resolve(REFERENCE, NNMPC_NODE)
STATUS_TOPIC = resolve(STATUS, NNMPC_NODE)
PREDICTED_TOPIC = resolve(PREDICTED, NNMPC_NODE)
CONFIG_TOPIC = resolve(CONFIG, NNMPC_NODE)
GOAL_POINT_TOPIC = resolve(GOAL_POINT, NNMPC_NODE)
JOINT_TRAJECTORY_TOPIC = resolve(JOINT_TRAJECTORY, NNMPC_NODE)
MARKERS_TOPIC = resolve(MARKERS, NNMPC_NODE)
ACTIVE_REFERENCE_TOPIC = resolve(ACTIVE_REFERENCE, NNMPC_NODE)
SOLVE_MS_TOPIC = resolve(SOLVE_MS, NNMPC_NODE)
ROBOT_DESCRIPTION_TOPIC = resolve(ROBOT_DESCRIPTION, DESCRIPTION_NODE)

# --- /diagnostics status names ---------------------------------------------------------------------------------------
DRIVER_STATUS_NAME = "reach_nnmpc/driver"
"""driver_node's status in /diagnostics; its values carry the driver's counters and ``command_sync``."""
NNMPC_SOLVER_STATUS_NAME = "nnmpc_node: solver"  # the ~/status of each solve
NNMPC_CONTROLLER_STATUS_NAME = "nnmpc_node: controller"  # nnmpc_node's /diagnostics
LOGGER_STATUS_NAME = "logger_node: recording"


# --- parameters ----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EmptyList:
    """The default of a list parameter that is empty unless set: ``element`` is the type of its items."""

    element: type


DRIVER_PARAMETERS: Mapping[str, Any] = MappingProxyType({
    "port": "/dev/ttyUSB0",  # a device or a pyserial URL (loop://, replay://BAG)
    "baud": 115200,
    "rate_hz": 20.0,  # state requests per second
    "joints": list(CONTROLLED_JOINTS),  # effort command order; axis_a (jaws) is reported, not controlled
    "publish_jaws": True,
    "command_timeout": 0.25,  # s without an effort command -> safe_action; also the oldest usable state
    "max_state_age": 0.1,  # s; /diagnostics WARN for older states (ERROR beyond command_timeout)
    "command_sync": "immediate",  # immediate: sent on arrival, in the same cycle | cycle: at the next cycle
    "safe_action": "hold",  # hold (VELOCITY 0) | disable | zero_current
    "reply_timeout": 0.035,  # s to wait for the replies of one cycle
    "capture_serial": False,  # publish the raw bytes on ~/serial/rx, ~/serial/tx (for replay)
    "diagnostics_period": 1.0,  # s
    "autostart": True,  # configure and activate at start (a lifecycle manager is then not needed)
    # per-joint torque <-> current constants in `joints` order; empty = the datasheet values of reach_nnmpc.arm
    "kt": EmptyList(float),
    "gear_ratio": EmptyList(float),
    "efficiency": EmptyList(float),
    "current_limit_ma": EmptyList(float),
})

NNMPC_NODE_PARAMETERS: Mapping[str, Any] = MappingProxyType({
    "model_path": "",  # "" = the packaged model of `mount` (reach_nnmpc/data/default_model[_inverted].npz)
    "mount": "upright",  # upright | inverted (base roll π): picks the packaged model and the PID's gravity feed-forward
    "adaptation": False,  # on-line weight adaptation (mpc/adaptation.py)
    "controller": "nnmpc",  # nnmpc | pid (the baseline, mpc/pid.py; no model needed)
    "state_timeout": 0.25,  # s; older / later states are not commanded on (the driver then holds position)
    "reference": EmptyList(float),  # initial reference [rad]; empty = hold the first measured position
    "diagnostics_period": 1.0,  # s
    "base_frame": "base_link",  # frame of ~/goal_point and ~/markers: the arm's base link (DH frame 0)
    "markers_period": 0.1,  # s between ~/markers (0 = off)
})
"""nnmpc_node's own parameters; the controller's (joints, horizon, weights, bounds, budgets) are MPCConfig's."""

DESCRIPTION_PARAMETERS: Mapping[str, Any] = MappingProxyType({
    "prefix": "",  # prefix of every link and joint name of the description
    "parent_link": "world",  # the link base_link hangs from
    "mount": "upright",  # upright | inverted (base rolled by pi, hanging under the vehicle)
    "xacro_file": "",  # "" = the packaged urdf/alpha5.urdf.xacro
})

LOGGER_PARAMETERS: Mapping[str, Any] = MappingProxyType({
    "output_dir": "",  # bag directory to create; "" = ./bags/reach_nnmpc_<YYYYmmdd-HHMMSS>
    "topics": EmptyList(str),  # topics to record; empty = every topic, new ones picked up as they appear
    "exclude_topics": EmptyList(str),  # fnmatch patterns never recorded
    "split_bytes": 0,  # start a new .mcap at this size (0 = never)
    "split_seconds": 60.0,  # ... or after this much log time (0 = never): a crash touches only the last file
    "flush_period_s": 0.5,  # longest a message waits in memory: what a hard kill or power cut can lose
    "compression": "zstd",  # zstd | lz4 | none (MCAP chunk compression)
    "discovery_period_s": 1.0,  # how often to look for new topics
    "diagnostics_period_s": 1.0,  # /diagnostics period
    "queue_depth": 100,  # history depth of each subscription
})
