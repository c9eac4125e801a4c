"""Recording stand-ins for the ROS ``launch`` / ``launch_ros`` classes the launch file uses.

``launch`` and ``launch_ros`` are not installable here (they are not on PyPI), so test_launch_file.py runs
launch/reach_nnmpc.launch.py against these: each class keeps its constructor arguments, with the keyword names of
the real classes (ros2/launch and ros2/launch_ros, Jazzy), so a misspelt keyword fails here too. Substitutions
and conditions evaluate the way the real ones do for plain values: a list of substitutions and text is their
concatenation, ``PythonExpression`` evaluates the concatenation with Python's ``eval``, ``IfCondition`` accepts
'true'/'false'/'1'/'0' (any case) and rejects anything else.

Only the launch API is stood in for; rclpy and the message packages are never replaced.
"""

from __future__ import annotations

import sys
import types
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any


def _check(kind: str, kwargs: Mapping[str, Any], allowed: set[str]) -> None:
    unknown = set(kwargs) - allowed
    if unknown:
        raise TypeError(f"{kind}() got unexpected keyword arguments {sorted(unknown)}")


def perform(value: Any, arguments: Mapping[str, str]) -> str:
    """The text a substitution (or list of them, or plain text) evaluates to for these launch arguments."""
    if isinstance(value, str):
        return value
    if isinstance(value, list | tuple):
        return "".join(perform(v, arguments) for v in value)
    return str(value.perform(arguments))


class LaunchConfiguration:
    def __init__(self, variable_name: str, *, default: Any = None) -> None:
        self.variable_name = variable_name

    def perform(self, arguments: Mapping[str, str]) -> str:
        return arguments[self.variable_name]


class PythonExpression:
    def __init__(self, expression: Any) -> None:
        self.expression = expression

    def perform(self, arguments: Mapping[str, str]) -> str:
        import math

        return str(eval(perform(self.expression, arguments), {"math": math}))


class FindExecutable:
    def __init__(self, *, name: str) -> None:
        self.name = name

    def perform(self, arguments: Mapping[str, str]) -> str:
        return self.name


class Command:
    def __init__(self, command: Any, *, on_stderr: str = "fail") -> None:
        self.command = command

    def perform(self, arguments: Mapping[str, str]) -> str:
        return perform(self.command, arguments)


class IfCondition:
    def __init__(self, predicate_expression: Any) -> None:
        self.predicate_expression = predicate_expression

    def evaluate(self, arguments: Mapping[str, str]) -> bool:
        text = perform(self.predicate_expression, arguments).strip().lower()
        if text not in ("true", "false", "1", "0"):
            raise ValueError(f"IfCondition: {text!r} is not a boolean expression")
        return text in ("true", "1")


class ParameterValue:
    def __init__(self, value: Any, *, value_type: Any = None) -> None:
        self.value = value
        self.value_type = value_type


_ACTION = {"condition"}


class DeclareLaunchArgument:
    def __init__(self, name: str, **kwargs: Any) -> None:
        _check("DeclareLaunchArgument", kwargs, {"default_value", "description", "choices"} | _ACTION)
        self.name = name
        self.kwargs = kwargs


class Node:
    def __init__(self, **kwargs: Any) -> None:
        _check("Node", kwargs, {"executable", "package", "name", "namespace", "exec_name", "parameters",
                                "remappings", "ros_arguments", "arguments", "output", "respawn", "respawn_delay",
                                "additional_env", "emulate_tty", "sigterm_timeout", "sigkill_timeout"} | _ACTION)
        if "executable" not in kwargs:
            raise TypeError("Node() missing required keyword argument 'executable'")
        self.kwargs = kwargs


class ExecuteProcess:
    def __init__(self, **kwargs: Any) -> None:
        _check("ExecuteProcess", kwargs, {"cmd", "name", "cwd", "env", "additional_env", "shell", "output",
                                          "respawn", "respawn_delay", "emulate_tty", "sigterm_timeout",
                                          "sigkill_timeout", "prefix"} | _ACTION)
        if "cmd" not in kwargs:
            raise TypeError("ExecuteProcess() missing required keyword argument 'cmd'")
        self.kwargs = kwargs


class LaunchDescription:
    def __init__(self, initial_entities: list[Any] | None = None) -> None:
        self.entities = list(initial_entities or [])


_MODULES: dict[str, dict[str, Any]] = {
    "launch": {"LaunchDescription": LaunchDescription},
    "launch.actions": {"DeclareLaunchArgument": DeclareLaunchArgument, "ExecuteProcess": ExecuteProcess},
    "launch.conditions": {"IfCondition": IfCondition},
    "launch.substitutions": {"LaunchConfiguration": LaunchConfiguration, "PythonExpression": PythonExpression,
                             "Command": Command, "FindExecutable": FindExecutable},
    "launch_ros": {},
    "launch_ros.actions": {"Node": Node},
    "launch_ros.parameter_descriptions": {"ParameterValue": ParameterValue},
}


@contextmanager
def recording_launch_modules() -> Iterator[None]:
    """``import launch`` etc. give the recording classes inside the block (refused if the real ones are here)."""
    saved = {name: sys.modules.get(name) for name in _MODULES}
    try:
        for name, attributes in _MODULES.items():
            module = types.ModuleType(name)
            module.__dict__.update(attributes)
            sys.modules[name] = module
        yield
    finally:
        for name, module in saved.items():
            if module is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = module
