"""What ``ros2 launch reach_nnmpc reach_nnmpc.launch.py`` starts, as data: declared arguments and nodes.

``launch/reach_nnmpc.launch.py`` turns these tables into launch actions (``DeclareLaunchArgument``, ``Node``,
``ExecuteProcess`` with ``IfCondition``s); nothing else decides what runs. The tables import nothing from ROS, so they
are tested where ``launch`` is not installed (test/test_launch_file.py), and :func:`resolve` says, for given argument
values, which processes start with which parameters — the same decision the launch file leaves to ``launch``.

``python -m reach_nnmpc.launch_spec`` prints the arguments as ``ros2 launch --show-args`` does (README).
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass, field

PACKAGE = "reach_nnmpc"
RSP = "robot_state_publisher"


@dataclass(frozen=True)
class Argument:
    name: str
    default: str
    description: str
    choices: tuple[str, ...] = ()


@dataclass(frozen=True)
class Arg:
    """The value of a launch argument (``LaunchConfiguration``)."""

    name: str


@dataclass(frozen=True)
class Concat:
    """Strings and argument values joined (a list of substitutions)."""

    parts: tuple[str | Arg, ...]


@dataclass(frozen=True)
class Xacro:
    """The output of ``xacro <share>/<file> name:=value ...`` (a ``Command`` substitution), as a string."""

    file: str
    args: tuple[tuple[str, str | Arg], ...]


Value = str | int | float | bool | Arg | Concat | Xacro


@dataclass(frozen=True)
class When:
    """Holds when argument ``arg`` is one of ``values`` (or, with ``negate``, none of them). Case-insensitive."""

    arg: str
    values: tuple[str, ...]
    negate: bool = False

    def holds(self, arguments: Mapping[str, str]) -> bool:
        inside = arguments[self.arg].strip().lower() in self.values
        return inside != self.negate


@dataclass(frozen=True)
class NodeSpec:
    """One ``launch_ros.actions.Node``, or with ``process`` a plain ``ExecuteProcess`` of the package's executable
    (``<prefix>/lib/<package>/<executable> <arguments>``: not a ROS node, takes no ``--ros-args``)."""

    name: str
    executable: str
    package: str = PACKAGE
    process: bool = False
    arguments: tuple[str | Arg, ...] = ()
    parameter_file: str | None = None
    """A YAML file under the package's share directory (``config/...``), loaded before ``parameters``."""
    parameters: tuple[tuple[str, Value], ...] = ()
    remappings: tuple[tuple[str, str], ...] = ()
    when: tuple[When, ...] = ()
    """All must hold."""
    needs_package: str | None = None
    """Started only where this package is installed (decided when the launch file runs)."""
    unless_package: str | None = None
    """Started only where this package is *not* installed."""
    description: str = ""


TRUE = ("true", "1", "yes", "on")
CONTROLLERS = ("nnmpc", "pid", "none")
SIM_LINK = "/tmp/reach_nnmpc_sim_tty"

ARGUMENTS: tuple[Argument, ...] = (
    Argument("serial_port", "/dev/ttyUSB0", "the arm's serial port: a device or a pyserial URL (ignored with "
             "use_sim:=true)"),
    Argument("use_sim", "false", "start the simulated arm (MuJoCo behind a pty) and point the driver at it",
             ("true", "false")),
    Argument("sim_payload", "none", "payload of the simulated arm: none, wrench, weights or a payload YAML"),
    Argument("sim_link", SIM_LINK, "device path the simulated arm creates (use_sim:=true)"),
    Argument("controller", "nnmpc", "nnmpc (the NNMPC), pid (the baseline) or none (no controller: the driver "
             "holds position until commands arrive)", CONTROLLERS),
    Argument("model", "", "NNMPC model file ('' = the packaged default model)"),
    Argument("record", "true", "run the logger: every topic into a rosbag2 MCAP bag", ("true", "false")),
    Argument("bag", "", "bag directory ('' = ./bags/reach_nnmpc_<time>)"),
    Argument("capture_serial", "true", "publish the raw serial bytes (a recording then replays byte for byte)",
             ("true", "false")),
    Argument("namespace", "", "namespace of every node ('' = none); /diagnostics stays global"),
    Argument("prefix", "", "prefix of the description's link and joint names (and the markers' base frame)"),
    Argument("parent_link", "world", "link the arm's base_link is attached to in the description"),
    Argument("mount", "upright", "upright, or inverted (hanging under the vehicle: base rolled by pi)",
             ("upright", "inverted")),
)

_DESCRIPTION_ARGS: tuple[tuple[str, str | Arg], ...] = (
    ("prefix", Arg("prefix")), ("parent_link", Arg("parent_link")), ("mount", Arg("mount")))
# /joint_states is an absolute name in the nodes; remapped to the relative name so that `namespace` moves it too
# (and robot_state_publisher, which subscribes to the relative `joint_states`, finds it).
_JOINT_STATES = (("/joint_states", "joint_states"),)
_SIM = When("use_sim", TRUE)
_NOT_SIM = When("use_sim", TRUE, negate=True)

NODES: tuple[NodeSpec, ...] = (
    NodeSpec("sim", "reach-nnmpc", process=True,
             arguments=("sim", "serve", "--link", Arg("sim_link"), "--payload", Arg("sim_payload"), "--mount",
                        Arg("mount")),
             when=(_SIM,), description="the simulated arm on a pty (reach-nnmpc sim serve)"),
    NodeSpec("driver_node", "driver_node", parameter_file="config/driver.yaml",
             parameters=(("port", Arg("serial_port")), ("capture_serial", Arg("capture_serial"))),
             remappings=_JOINT_STATES, when=(_NOT_SIM,), description="the driver on the arm's serial port"),
    NodeSpec("driver_node", "driver_node", parameter_file="config/driver.yaml",
             parameters=(("port", Arg("sim_link")), ("capture_serial", Arg("capture_serial"))),
             remappings=_JOINT_STATES, when=(_SIM,), description="the driver on the simulated arm"),
    NodeSpec("nnmpc_node", "nnmpc_node", parameter_file="config/nnmpc.yaml",
             parameters=(("controller", Arg("controller")), ("model_path", Arg("model")),
                         ("base_frame", Concat((Arg("prefix"), "base_link")))),
             remappings=_JOINT_STATES, when=(When("controller", ("none",), negate=True),),
             description="the controller (NNMPC or PID)"),
    NodeSpec("logger_node", "logger_node", parameter_file="config/logger.yaml",
             parameters=(("output_dir", Arg("bag")),), when=(When("record", TRUE),),
             description="the recorder"),
    NodeSpec(RSP, RSP, package=RSP,
             parameters=(("robot_description", Xacro("urdf/alpha5.urdf.xacro", _DESCRIPTION_ARGS)),),
             needs_package=RSP, description="/robot_description and /tf from /joint_states"),
    NodeSpec("description_node", "description_node", parameter_file="config/description.yaml",
             parameters=_DESCRIPTION_ARGS, unless_package=RSP,
             description="/robot_description only (robot_state_publisher is not installed)"),
)

RSP_PARAMETERS = frozenset({"robot_description", "publish_frequency", "ignore_timestamp", "frame_prefix"})
"""robot_state_publisher's parameters (ros/robot_state_publisher, src/robot_state_publisher.cpp)."""


@dataclass(frozen=True)
class Started:
    """One process :func:`resolve` starts, with its argument values substituted."""

    spec: NodeSpec
    parameters: dict[str, object] = field(default_factory=dict)
    arguments: tuple[str, ...] = ()
    namespace: str = ""


def defaults() -> dict[str, str]:
    return {a.name: a.default for a in ARGUMENTS}


def _value(value: Value, arguments: Mapping[str, str]) -> object:
    if isinstance(value, Arg):
        return arguments[value.name]
    if isinstance(value, Concat):
        return "".join(arguments[p.name] if isinstance(p, Arg) else p for p in value.parts)
    if isinstance(value, Xacro):
        return ("xacro", value.file, *(f"{k}:={_value(v, arguments)}" for k, v in value.args))
    return value


def resolve(overrides: Mapping[str, str] | None = None, installed: frozenset[str] = frozenset()) -> list[Started]:
    """What runs for these argument values (``name:=value`` overrides of the defaults) when the packages in
    ``installed`` are there. Unknown argument names and values outside an argument's choices raise ``ValueError``."""
    arguments = defaults()
    for name, value in (overrides or {}).items():
        if name not in arguments:
            raise ValueError(f"unknown launch argument {name!r}; known: {sorted(arguments)}")
        arguments[name] = value
    for argument in ARGUMENTS:
        if argument.choices and arguments[argument.name] not in argument.choices:
            raise ValueError(f"launch argument {argument.name}:={arguments[argument.name]!r} is not one of "
                             f"{list(argument.choices)}")
    started = []
    for spec in NODES:
        if spec.needs_package is not None and spec.needs_package not in installed:
            continue
        if spec.unless_package is not None and spec.unless_package in installed:
            continue
        if not all(w.holds(arguments) for w in spec.when):
            continue
        started.append(Started(spec, {k: _value(v, arguments) for k, v in spec.parameters},
                               tuple(str(_value(c, arguments)) for c in spec.arguments), arguments["namespace"]))
    return started


def show_args() -> str:
    """The arguments in ``ros2 launch <package> <file> --show-args`` format."""
    lines = ["Arguments (pass arguments as '<name>:=<value>'):", ""]
    for argument in ARGUMENTS:
        lines.append(f"    '{argument.name}':")
        description = argument.description
        if argument.choices:
            description += ". Valid choices are: " + str(list(argument.choices))
        lines.append(f"        {description}")
        lines.append(f"        (default: '{argument.default}')")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


if __name__ == "__main__":
    sys.stdout.write(show_args())
