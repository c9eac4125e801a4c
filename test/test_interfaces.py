"""``reach_nnmpc.interfaces``: config/*.yaml (what the launch file loads) agrees with the nodes' parameter tables,
and the recorded topic names are the nodes' names resolved as ROS does."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

import pytest
import yaml

from reach_nnmpc import interfaces
from reach_nnmpc.interfaces import (
    DRIVER_NODE,
    DRIVER_PARAMETERS,
    LOGGER_NODE,
    LOGGER_PARAMETERS,
    NNMPC_NODE,
    EmptyList,
    resolve,
)
from reach_nnmpc.mpc.config import MPCConfig

from ros_harness import RosHarness

CONFIG = Path(__file__).resolve().parent.parent / "config"

LAUNCH_ONLY: dict[str, dict[str, Any]] = {LOGGER_NODE: {"exclude_topics": ["/parameter_events"]}}
"""Deliberate differences of the launched stack from the nodes' defaults. The launched logger leaves out the
parameter-event chatter; started without the YAML (``reach-nnmpc demo``, which made test/data's bags, and the
tests) it records every topic, as it always has."""


def yaml_parameters(file: str, node: str) -> dict[str, Any]:
    loaded = yaml.safe_load((CONFIG / file).read_text(encoding="utf-8"))
    assert list(loaded) == [f"/**/{node}"], f"{file}: one `/**/{node}:` section (any namespace)"
    parameters = loaded[f"/**/{node}"]["ros__parameters"]
    assert isinstance(parameters, dict)
    return parameters


def as_yaml(default: Any) -> Any:
    """A parameter default as YAML writes it (an EmptyList is [])."""
    if isinstance(default, EmptyList):
        return []
    if isinstance(default, tuple):
        return list(default)
    return default


def assert_same(got: dict[str, Any], expected: dict[str, Any], file: str) -> None:
    assert sorted(got) == sorted(expected), f"{file}: parameters differ from the code's table"
    for key, value in expected.items():
        assert got[key] == value, f"{file}: {key} = {got[key]!r}, the code's default is {value!r}"
        # the same type too: ROS parameters are typed, and `rate_hz: 20` would declare an integer
        kinds = [type(v) for v in (got[key] if isinstance(got[key], list) else [got[key]])]
        expected_kinds = [type(v) for v in (value if isinstance(value, list) else [value])]
        assert kinds == expected_kinds, f"{file}: {key} = {got[key]!r} is not typed like {value!r}"


def test_driver_yaml_is_the_driver_s_defaults() -> None:
    expected = {k: as_yaml(v) for k, v in DRIVER_PARAMETERS.items()}
    assert_same(yaml_parameters("driver.yaml", DRIVER_NODE), expected, "driver.yaml")


def test_logger_yaml_is_the_logger_s_defaults_but_for_the_launch_overrides() -> None:
    expected = {k: as_yaml(v) for k, v in LOGGER_PARAMETERS.items()} | LAUNCH_ONLY[LOGGER_NODE]
    assert_same(yaml_parameters("logger.yaml", LOGGER_NODE), expected, "logger.yaml")


def test_nnmpc_yaml_is_the_node_s_defaults_with_mpcconfig_s_tuned_values() -> None:
    pytest.importorskip("rclpy")
    from reach_nnmpc.nodes.nnmpc_node import parameter_defaults

    config = MPCConfig()
    mpc_fields = {f.name for f in fields(MPCConfig)}
    expected = {}
    for key, default in parameter_defaults(config).items():
        # an empty list keeps MPCConfig's value: the YAML spells that value out for the reader
        expected[key] = as_yaml(getattr(config, key) if isinstance(default, EmptyList) and key in mpc_fields
                                else default)
    assert_same(yaml_parameters("nnmpc.yaml", NNMPC_NODE), expected, "nnmpc.yaml")


def test_description_yaml_is_the_description_node_s_defaults() -> None:
    expected = {k: as_yaml(v) for k, v in interfaces.DESCRIPTION_PARAMETERS.items()}
    assert_same(yaml_parameters("description.yaml", interfaces.DESCRIPTION_NODE), expected, "description.yaml")


def test_recorded_names_are_the_nodes_names_resolved() -> None:
    assert interfaces.JOINT_STATES_TOPIC == "/joint_states"
    assert interfaces.EFFORT_COMMANDS_TOPIC == "/effort_controller/commands"
    assert interfaces.APPLIED_EFFORT_TOPIC == "/driver_node/applied_effort"
    assert interfaces.SERIAL_RX_TOPIC == "/driver_node/serial/rx"
    assert interfaces.STATUS_TOPIC == "/nnmpc_node/status"
    assert interfaces.MARKERS_TOPIC == "/nnmpc_node/markers"
    assert interfaces.ROBOT_DESCRIPTION_TOPIC == "/robot_description"
    assert resolve(interfaces.EFFORT_COMMANDS, NNMPC_NODE, "/arm") == "/arm/effort_controller/commands"
    assert resolve(interfaces.APPLIED_EFFORT, DRIVER_NODE, "/arm/") == "/arm/driver_node/applied_effort"
    assert resolve(interfaces.JOINT_STATES, DRIVER_NODE, "/arm") == "/joint_states"


@pytest.mark.ros
@pytest.mark.parametrize("namespace", ["/", "/arm"])
def test_resolve_is_rclpy_s_name_resolution(ros: RosHarness, namespace: str) -> None:
    import rclpy
    from std_msgs.msg import Float64MultiArray

    for node_name, names in ((DRIVER_NODE, (interfaces.JOINT_STATES, interfaces.APPLIED_EFFORT, interfaces.SERIAL_RX,
                                            interfaces.DIAGNOSTICS)),
                             (NNMPC_NODE, (interfaces.EFFORT_COMMANDS, interfaces.STATUS, interfaces.PREDICTED,
                                           interfaces.REFERENCE))):
        node = ros.add(rclpy.create_node(node_name, namespace=namespace, context=ros.context))
        for name in names:
            publisher = node.create_publisher(Float64MultiArray, name, 1)
            assert publisher.topic_name == resolve(name, node_name, namespace), name
