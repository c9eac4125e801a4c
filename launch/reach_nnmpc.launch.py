"""The vehicle stack: driver_node ⇄ the arm (or the simulated arm), nnmpc_node, logger_node, the arm description.

    ros2 launch reach_nnmpc reach_nnmpc.launch.py serial_port:=/dev/ttyUSB0
    ros2 launch reach_nnmpc reach_nnmpc.launch.py use_sim:=true controller:=pid namespace:=alpha
    ros2 launch reach_nnmpc reach_nnmpc.launch.py --show-args

What starts, with which parameters and under which condition, is the table in ``reach_nnmpc/launch_spec.py``; this
file only turns it into launch actions. Parameters come from the installed config/*.yaml (``/**/<node>:`` keys),
then the table's overrides. robot_state_publisher is started where it is installed (it publishes
/robot_description and /tf); elsewhere description_node publishes /robot_description.
"""

from __future__ import annotations

import os
from typing import Any

from ament_index_python.packages import PackageNotFoundError, get_package_prefix, get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.conditions import IfCondition
from launch.substitutions import Command, FindExecutable, LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from reach_nnmpc import launch_spec as spec


def _installed(package: str) -> bool:
    try:
        get_package_share_directory(package)
    except PackageNotFoundError:
        return False
    return True


def _substitution(value: Any, share: str) -> Any:
    """A table value as a launch substitution (a list of substitutions and text is their concatenation)."""
    if isinstance(value, spec.Arg):
        return LaunchConfiguration(value.name)
    if isinstance(value, spec.Concat):
        return [_substitution(part, share) for part in value.parts]
    if isinstance(value, spec.Xacro):
        command: list[Any] = [FindExecutable(name="xacro"), " ", os.path.join(share, value.file)]
        for name, arg in value.args:
            command += [f" {name}:=", _substitution(arg, share)]
        return Command(command)
    return value


def _parameter(value: Any, share: str) -> Any:
    if isinstance(value, (spec.Arg, spec.Concat, spec.Xacro)):
        # typed, so that "" stays a string and "true" a bool (launch_ros would YAML-parse an untyped substitution)
        kind = bool if isinstance(value, spec.Arg) and value.name in _BOOLEAN_ARGUMENTS else str
        return ParameterValue(_substitution(value, share), value_type=kind)
    return value


_BOOLEAN_ARGUMENTS = {a.name for a in spec.ARGUMENTS if a.choices == ("true", "false")}


def _condition(conditions: tuple[spec.When, ...]) -> IfCondition | None:
    if not conditions:
        return None
    terms: list[Any] = []
    for when in conditions:
        if terms:
            terms.append(" and ")
        terms += ["('", LaunchConfiguration(when.arg), f"'.strip().lower() {'not in' if when.negate else 'in'} "
                  f"{when.values!r})"]
    return IfCondition(PythonExpression(terms))


def _action(node: spec.NodeSpec, share: str) -> Any:
    condition = _condition(node.when)
    if node.process:
        executable = os.path.join(get_package_prefix(node.package), "lib", node.package, node.executable)
        return ExecuteProcess(cmd=[executable, *(_substitution(part, share) for part in node.arguments)],
                              name=node.name, output="screen", condition=condition)
    parameters: list[Any] = []
    if node.parameter_file is not None:
        parameters.append(os.path.join(share, node.parameter_file))
    if node.parameters:
        parameters.append({name: _parameter(value, share) for name, value in node.parameters})
    return Node(package=node.package, executable=node.executable, name=node.name,
                namespace=LaunchConfiguration("namespace"), output="screen", parameters=parameters,
                remappings=list(node.remappings), condition=condition)


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory(spec.PACKAGE)
    actions: list[Any] = [
        DeclareLaunchArgument(a.name, default_value=a.default, description=a.description,
                              **({"choices": list(a.choices)} if a.choices else {}))
        for a in spec.ARGUMENTS
    ]
    for node in spec.NODES:
        if node.needs_package is not None and not _installed(node.needs_package):
            continue
        if node.unless_package is not None and _installed(node.unless_package):
            continue
        actions.append(_action(node, share))
    return LaunchDescription(actions)
