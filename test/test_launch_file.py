"""The launch description: its table (reach_nnmpc/launch_spec.py) and the launch file built from it.

The table: every argument documented in the README (``--show-args`` text), every node's executable a console
script, every parameter file installed and every parameter name one the node declares, every condition and value
naming a declared argument, and what starts for given argument values (``resolve``). The launch file: run against
recording stand-ins of ``launch`` / ``launch_ros`` (not installable here, test/launch_recorder.py) with the real
ament index over a temporary install prefix, it declares exactly the table's arguments and builds exactly the
table's actions, whose conditions select the same processes as ``resolve`` for every switch combination.
"""

from __future__ import annotations

import argparse
import configparser
import importlib.util
import itertools
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
import yaml
from launch_recorder import ExecuteProcess, Node, ParameterValue, perform, recording_launch_modules

from reach_nnmpc import launch_spec as spec

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / "launch" / "reach_nnmpc.launch.py"
OURS = [n for n in spec.NODES if n.package == spec.PACKAGE]


def _setup_cfg() -> configparser.ConfigParser:
    config = configparser.ConfigParser()
    config.read(ROOT / "setup.cfg")
    return config


def _listed(value: str) -> list[str]:
    return [f.strip() for f in value.replace("\n", ",").split(",") if f.strip()]


def _config_parameters(parameter_file: str) -> set[str]:
    [section] = yaml.safe_load((ROOT / parameter_file).read_text()).values()
    return set(section["ros__parameters"])


# --- the table -------------------------------------------------------------------------------------------------------
def test_readme_shows_the_arguments_as_show_args_does() -> None:
    readme = (ROOT / "README.md").read_text()
    assert spec.show_args() in readme, "README: paste `python -m reach_nnmpc.launch_spec` output"
    for argument in spec.ARGUMENTS:
        named = f"`{argument.name}`" in readme or f"`{argument.name}:=" in readme
        assert named, f"README's launch table lacks {argument.name}"


def test_every_executable_is_a_console_script() -> None:
    scripts = {line.split("=")[0].strip() for line in _listed(_setup_cfg()["options.entry_points"]["console_scripts"])}
    for node in OURS:
        assert node.executable in scripts, f"{node.executable} is not a console_scripts entry in setup.cfg"
    others = [n for n in spec.NODES if n.package != spec.PACKAGE]
    assert all(n.needs_package == n.package for n in others), "another package's node starts only where installed"


def test_every_parameter_file_exists_and_is_installed() -> None:
    data_files = _setup_cfg()["options.data_files"]
    for node in (n for n in OURS if not n.process):
        assert node.parameter_file is not None, f"{node.name}: give it a config/*.yaml"
        assert (ROOT / node.parameter_file).is_file(), node.parameter_file
        folder, name = node.parameter_file.rsplit("/", 1)
        assert node.parameter_file in _listed(data_files.get(f"share/reach_nnmpc/{folder}", "")), name
    assert "launch/reach_nnmpc.launch.py" in _listed(data_files.get("share/reach_nnmpc/launch", ""))
    assert "urdf/alpha5.urdf.xacro" in _listed(data_files.get("share/reach_nnmpc/urdf", ""))


def test_every_parameter_is_one_the_node_declares() -> None:
    """A parameter the node does not declare would be ignored silently; the YAML file holds the node's parameters
    (test_interfaces holds the YAML equal to the nodes' tables)."""
    for node in spec.NODES:
        known = _config_parameters(node.parameter_file) if node.parameter_file else set(spec.RSP_PARAMETERS)
        unknown = {name for name, _ in node.parameters} - known
        assert not unknown, f"{node.name}: unknown parameters {unknown}"


def _args_used(value: Any) -> set[str]:
    if isinstance(value, spec.Arg):
        return {value.name}
    if isinstance(value, spec.Concat):
        return set().union(*(_args_used(p) for p in value.parts))
    if isinstance(value, spec.Xacro):
        return set().union(*(_args_used(v) for _, v in value.args))
    return set()


def test_every_argument_is_declared_and_used() -> None:
    declared = [a.name for a in spec.ARGUMENTS]
    assert len(declared) == len(set(declared))
    used = {"namespace"}  # every node's namespace
    for node in spec.NODES:
        used |= {w.arg for w in node.when}
        for _, value in node.parameters:
            used |= _args_used(value)
        for part in node.arguments:
            used |= _args_used(part)
    assert used == set(declared)
    for argument in spec.ARGUMENTS:
        assert not argument.choices or argument.default in argument.choices, argument.name
        assert argument.description, argument.name


def test_the_defaults_start_the_vehicle_stack() -> None:
    started = spec.resolve()
    assert [s.spec.name for s in started] == ["driver_node", "nnmpc_node", "logger_node", "description_node"]
    driver = started[0]
    assert driver.parameters["port"] == "/dev/ttyUSB0"
    assert started[1].parameters["controller"] == "nnmpc"
    assert started[1].parameters["base_frame"] == "base_link"


def test_use_sim_starts_the_simulated_arm_and_points_the_driver_at_it() -> None:
    started = {s.spec.name: s for s in spec.resolve({"use_sim": "true", "sim_link": "/tmp/x_tty",
                                                     "serial_port": "/dev/ttyUSB7"})}
    assert started["driver_node"].parameters["port"] == "/tmp/x_tty"
    sim = started["sim"]
    assert sim.spec.process and sim.spec.executable == "reach-nnmpc"
    from reach_nnmpc.cli import build_parser

    parsed = build_parser().parse_args(list(sim.arguments))  # the real CLI accepts what the launch file runs
    assert isinstance(parsed, argparse.Namespace) and parsed.link == "/tmp/x_tty" and parsed.verb == "serve"


@pytest.mark.parametrize(("overrides", "absent"), [
    ({"controller": "none"}, "nnmpc_node"),
    ({"record": "false"}, "logger_node"),
    ({"use_sim": "false"}, "sim"),
])
def test_switches_leave_a_process_out(overrides: dict[str, str], absent: str) -> None:
    assert absent not in {s.spec.name for s in spec.resolve(overrides)}


def test_robot_state_publisher_replaces_description_node_where_installed() -> None:
    started = {s.spec.name: s for s in spec.resolve({"prefix": "alpha_", "mount": "inverted"},
                                                    installed=frozenset({spec.RSP}))}
    assert "description_node" not in started
    assert started[spec.RSP].parameters["robot_description"] == (
        "xacro", "urdf/alpha5.urdf.xacro", "prefix:=alpha_", "parent_link:=world", "mount:=inverted")
    assert started["nnmpc_node"].parameters["base_frame"] == "alpha_base_link"


@pytest.mark.parametrize("overrides", [{"controller": "mpc"}, {"mount": "sideways"}, {"no_such_argument": "1"}])
def test_bad_arguments_are_one_clear_error(overrides: dict[str, str]) -> None:
    with pytest.raises(ValueError, match="launch argument"):
        spec.resolve(overrides)


# --- the launch file -------------------------------------------------------------------------------------------------
def _install_prefix(tmp_path: Path, packages: tuple[str, ...]) -> Path:
    """An install prefix that the real ament index finds: the package markers, and our share directory."""
    prefix = tmp_path / "install"
    index = prefix / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True)
    for package in packages:
        (index / package).write_text("")
        (prefix / "share" / package).mkdir(parents=True, exist_ok=True)
    for folder in ("config", "urdf", "launch"):
        (prefix / "share" / spec.PACKAGE / folder).symlink_to(ROOT / folder)
    return prefix


def _load_launch_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, packages: tuple[str, ...]) -> list[Any]:
    prefix = _install_prefix(tmp_path, packages)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    with recording_launch_modules():
        module_spec = importlib.util.spec_from_file_location("reach_nnmpc_launch", LAUNCH)
        assert module_spec is not None and module_spec.loader is not None
        module = importlib.util.module_from_spec(module_spec)
        assert isinstance(module, ModuleType)
        module_spec.loader.exec_module(module)
        description = module.generate_launch_description()
    return list(description.entities)


def _started_names(actions: list[Any], arguments: dict[str, str]) -> list[str]:
    names = []
    for action in actions[len(spec.ARGUMENTS):]:
        condition = action.kwargs.get("condition")
        if condition is None or condition.evaluate(arguments):
            names.append(action.kwargs["name"])
    return names


@pytest.mark.parametrize("packages", [(spec.PACKAGE,), (spec.PACKAGE, spec.RSP)])
def test_the_launch_file_builds_the_table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                         packages: tuple[str, ...]) -> None:
    actions = _load_launch_file(tmp_path, monkeypatch, packages)
    declared = actions[:len(spec.ARGUMENTS)]
    assert [(a.name, a.kwargs["default_value"], a.kwargs["description"]) for a in declared] == [
        (a.name, a.default, a.description) for a in spec.ARGUMENTS]
    for action, argument in zip(declared, spec.ARGUMENTS, strict=True):
        assert action.kwargs.get("choices", []) == list(argument.choices)
    # every switch combination: the launch file's conditions start what resolve() says
    installed = frozenset(packages)
    switches = {"use_sim": ("true", "false"), "controller": spec.CONTROLLERS, "record": ("true", "false")}
    for values in itertools.product(*switches.values()):
        arguments = {**spec.defaults(), **dict(zip(switches, values, strict=True))}
        expected = [s.spec.name for s in spec.resolve(arguments, installed)]
        assert _started_names(actions, arguments) == expected, arguments


def test_the_launch_files_nodes_carry_the_tables_parameters(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    actions = _load_launch_file(tmp_path, monkeypatch, (spec.PACKAGE, spec.RSP))
    share = tmp_path / "install" / "share" / spec.PACKAGE
    arguments = {**spec.defaults(), "use_sim": "true", "prefix": "alpha_", "namespace": "arm"}
    built = actions[len(spec.ARGUMENTS):]
    assert len(built) == len(spec.NODES) - 1  # description_node is left out where robot_state_publisher is
    nodes = [n for n in spec.NODES if n.unless_package != spec.RSP]
    for node, action in zip(nodes, built, strict=True):
        assert action.kwargs["name"] == node.name
        if node.process:
            assert isinstance(action, ExecuteProcess)
            cmd = [perform(part, arguments) for part in action.kwargs["cmd"]]
            assert cmd[0].endswith(f"lib/{spec.PACKAGE}/{node.executable}")
            continue
        assert isinstance(action, Node)
        assert action.kwargs["executable"] == node.executable and action.kwargs["package"] == node.package
        assert perform(action.kwargs["namespace"], arguments) == "arm"
        parameters = action.kwargs["parameters"]
        if node.parameter_file is not None:
            assert Path(parameters[0]) == share / node.parameter_file and Path(parameters[0]).is_file()
        overrides = parameters[-1]
        assert set(overrides) == {name for name, _ in node.parameters}
        for value in overrides.values():  # typed: "" stays a string, "true" a bool (not YAML-parsed)
            assert isinstance(value, ParameterValue) and value.value_type in (str, bool)
        if node.name == spec.RSP:
            command = perform(overrides["robot_description"].value, arguments)
            assert command.startswith("xacro ") and "prefix:=alpha_" in command
            assert Path(command.split()[1]).is_file()
    [nnmpc] = [a for a in built if a.kwargs["name"] == "nnmpc_node"]
    base_frame = nnmpc.kwargs["parameters"][-1]["base_frame"]
    assert perform(base_frame.value, arguments) == "alpha_base_link" and base_frame.value_type is str


def test_nnmpc_yaml_repeats_the_mpc_defaults() -> None:
    """config/nnmpc.yaml says its values are MPCConfig's defaults; a stale copy would silently re-tune the arm."""
    from reach_nnmpc.mpc.config import MPCConfig

    [section] = yaml.safe_load((ROOT / "config" / "nnmpc.yaml").read_text()).values()
    params = section["ros__parameters"]
    defaults = MPCConfig().as_dict()
    shared = [k for k in params if k in defaults and params[k] not in ([], "")]
    assert {"q1", "r", "max_evals", "torque_integral_gain", "delay_steps"} <= set(shared)
    for key in shared:
        expected = defaults[key]
        value = tuple(params[key]) if isinstance(params[key], list) else params[key]
        assert value == expected, f"nnmpc.yaml {key}: {value} != MPCConfig {expected}"
