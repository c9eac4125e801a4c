"""Declare a node's parameters from a table of defaults and read them back type-checked.

A parameter file with ``rate_hz: 20`` (an int where a double is expected) is fine; ``rate_hz: fast`` is a
``ParameterError`` that names the parameter, the value and the expected type, and the node exits non-zero.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from reach_nnmpc.interfaces import EmptyList

_ARRAY_TYPES = {
    Parameter.Type.DOUBLE_ARRAY: float,
    Parameter.Type.INTEGER_ARRAY: int,
    Parameter.Type.STRING_ARRAY: str,
    Parameter.Type.BOOL_ARRAY: bool,
}
_EMPTY_LIST_TYPES = {element: kind for kind, element in _ARRAY_TYPES.items()}


class ParameterError(ValueError):
    """A malformed or inconsistent parameter; the message names it."""


def _coerce_scalar(name: str, value: Any, kind: type) -> Any:
    if kind is bool:
        if isinstance(value, bool):
            return value
    elif kind is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            if not math.isfinite(float(value)):
                raise ParameterError(f"parameter {name!r} must be finite, got {value!r}")
            return float(value)
    elif kind is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif kind is str and isinstance(value, str):
        return value
    raise ParameterError(f"parameter {name!r} must be {kind.__name__}, got {value!r} ({type(value).__name__})")


def declare_and_get(node: Node, defaults: Mapping[str, Any]) -> dict[str, Any]:
    """Declare every parameter (a value default, or an ``EmptyList`` / ``Parameter.Type`` array type for a list that
    defaults to empty) and read it back.

    List defaults must be non-empty (their element type is the expected type).
    """
    values: dict[str, Any] = {}
    dynamic = ParameterDescriptor(dynamic_typing=True)  # coerce ints to doubles ourselves, with clear errors
    for name, default in defaults.items():
        element: type | None
        if isinstance(default, EmptyList):
            default = _EMPTY_LIST_TYPES[default.element]
        if isinstance(default, Parameter.Type):
            node.declare_parameter(name, None, dynamic)
            element = _ARRAY_TYPES[default]
            raw = node.get_parameter(name).value
            raw = [] if raw is None else raw
        else:
            node.declare_parameter(name, default, dynamic)
            raw = node.get_parameter(name).value
            element = type(default[0]) if isinstance(default, list) else None
        if element is not None:
            if not isinstance(raw, list | tuple) and not hasattr(raw, "tolist"):
                raise ParameterError(f"parameter {name!r} must be a list of {element.__name__}, got {raw!r}")
            items = raw.tolist() if hasattr(raw, "tolist") else list(raw)
            values[name] = [_coerce_scalar(name, item, element) for item in items]
        else:
            values[name] = _coerce_scalar(name, raw, type(default))
    return values
