"""launch/reach_nnmpc.launch.py compiles, and every executable and config file it names exists and is installed.

``launch`` / ``launch_ros`` are not installable here (ros2-conventions.md §4.1), so the file is checked by its AST.
"""

from __future__ import annotations

import ast
import configparser
import py_compile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / "launch" / "reach_nnmpc.launch.py"


def _setup_cfg() -> configparser.ConfigParser:
    config = configparser.ConfigParser()
    config.read(ROOT / "setup.cfg")
    return config


def _listed(value: str) -> list[str]:
    return [f.strip() for f in value.replace("\n", ",").split(",") if f.strip()]


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    def called(node: ast.Call) -> str:
        func = node.func
        return func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else ""

    return [n for n in ast.walk(tree) if isinstance(n, ast.Call) and called(n) == name]


def _keyword(call: ast.Call, name: str) -> ast.expr | None:
    return next((k.value for k in call.keywords if k.arg == name), None)


def _constants(tree: ast.AST) -> dict[str, object]:
    """Module-level NAME = "constant" assignments (the file may name its package once)."""
    out: dict[str, object] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    out[target.id] = node.value.value
    return out


def _value(node: ast.expr | None, constants: dict[str, object]) -> object:
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.Name):
        return constants.get(node.id)
    return None


def test_launch_file_compiles() -> None:
    py_compile.compile(str(LAUNCH), doraise=True)
    tree = ast.parse(LAUNCH.read_text())
    names = [n.name for n in tree.body if isinstance(n, ast.FunctionDef)]
    assert "generate_launch_description" in names


def test_every_executable_is_a_console_script() -> None:
    tree = ast.parse(LAUNCH.read_text())
    constants = _constants(tree)
    scripts = {line.split("=")[0].strip() for line in _listed(_setup_cfg()["options.entry_points"]["console_scripts"])}
    nodes = _calls(tree, "Node")
    executables = [_value(_keyword(n, "executable"), constants) for n in nodes]
    assert sorted(map(str, executables)) == ["driver_node", "logger_node", "nnmpc_node"]
    for node, executable in zip(nodes, executables, strict=True):
        assert _value(_keyword(node, "package"), constants) == "reach_nnmpc"
        assert executable in scripts, f"{executable} is not a console_scripts entry in setup.cfg"


def test_every_config_file_exists_and_is_installed() -> None:
    tree = ast.parse(LAUNCH.read_text())
    data_files = _setup_cfg()["options.data_files"]
    installed = {Path(f).name for f in _listed(data_files.get("share/reach_nnmpc/config", ""))}
    yamls = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
             and n.value.endswith(".yaml")]
    assert sorted(yamls) == ["driver.yaml", "logger.yaml", "nnmpc.yaml"]
    for name in yamls:
        assert (ROOT / "config" / name).is_file(), f"config/{name} does not exist"
        assert name in installed, f"config/{name} is not in setup.cfg data_files share/reach_nnmpc/config"
    assert "launch/reach_nnmpc.launch.py" in _listed(data_files.get("share/reach_nnmpc/launch", ""))


def test_port_and_model_are_launch_arguments() -> None:
    tree = ast.parse(LAUNCH.read_text())
    arguments = {}
    for call in _calls(tree, "DeclareLaunchArgument"):
        name = call.args[0].value if call.args and isinstance(call.args[0], ast.Constant) else None
        arguments[name] = _value(_keyword(call, "default_value"), {})
    assert arguments["port"] == "/dev/ttyUSB0"
    assert "model" in arguments
    used = {c.args[0].value for c in _calls(tree, "LaunchConfiguration") if isinstance(c.args[0], ast.Constant)}
    assert set(arguments) == used, "every declared argument is used, every used one declared"


def test_parameter_overrides_name_parameters_of_the_config_files() -> None:
    """A launch override of an unknown parameter name would be ignored silently by the node."""
    import yaml

    tree = ast.parse(LAUNCH.read_text())
    for node in _calls(tree, "Node"):
        params = _keyword(node, "parameters")
        assert isinstance(params, ast.List)
        files = [n.value for n in ast.walk(params) if isinstance(n, ast.Constant) and str(n.value).endswith(".yaml")]
        overrides = [k.value for d in params.elts if isinstance(d, ast.Dict) for k in d.keys
                     if isinstance(k, ast.Constant)]
        [config_file] = files
        config = yaml.safe_load((ROOT / "config" / str(config_file)).read_text())
        [section] = config.values()
        known = set(section["ros__parameters"])
        assert set(overrides) <= known, f"{config_file}: unknown parameters {set(overrides) - known}"


def test_nnmpc_yaml_repeats_the_mpc_defaults() -> None:
    """config/nnmpc.yaml says its values are MPCConfig's defaults; a stale copy would silently re-tune the arm."""
    import yaml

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
