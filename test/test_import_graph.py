"""The package's import graph runs one way, down the layer table (README "Layout", docs/interfaces.md).

Every module of reach_nnmpc is parsed (ast, no import): every ``import`` / ``from ... import`` anywhere in it —
module level, inside functions, under ``TYPE_CHECKING`` — and every string that is a reach_nnmpc module name (how
``importlib.import_module`` or a plugin table hides an import) counts as an edge from its package to the package it
names. The rule:

- a package imports only from its own layer or the layers below it, never from a layer above;
- inside one layer the packages import each other one way only (no cycle, e.g. driver ⇄ recording);
- the package root (``reach_nnmpc/__init__.py``) imports nothing of the package (it names the replay package in
  pyserial's handler list: a name, not an import);
- the layers below the nodes import no ROS client library or message package (they run without ROS).
"""

from __future__ import annotations

import ast
import functools
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent.parent / "reach_nnmpc"

LAYERS: dict[str, int] = {
    "arm": 0, "interfaces": 0, "kinematics": 0, "trajectory": 0, "description": 0, "launch_spec": 0,
    "driver": 1, "recording": 1,
    "sim": 2, "model": 2,
    "mpc": 3,
    "loop": 4, "replay": 4,
    "nodes": 5, "commands": 5, "cli": 5,
}
"""Bottom to top, as in the layer table; a new package or top-level module must be placed here."""

MODULE_NAME = re.compile(r"reach_nnmpc(\.[A-Za-z_]\w*)+")
ROS_FREE = ("arm", "interfaces", "kinematics", "trajectory", "description", "launch_spec", "driver", "recording",
            "sim", "model", "mpc", "replay")
ROS_MODULES = ("rclpy", "rcl_interfaces", "std_msgs", "sensor_msgs", "diagnostic_msgs", "trajectory_msgs",
               "builtin_interfaces", "geometry_msgs", "visualization_msgs", "launch", "launch_ros")


@dataclass(frozen=True)
class Edge:
    source: str  # the importing package ("" = the package root)
    target: str  # the imported package of reach_nnmpc, or the top-level name of a third-party module
    internal: bool
    where: str  # file:line
    named: bool = False  # a module name in a string, not an import statement

    def __str__(self) -> str:
        return f"{self.where}: {self.source or 'reach_nnmpc'} → {self.target}"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_names(source: str, module: str, is_package: bool = False) -> Iterator[tuple[str, int, bool]]:
    """Absolute names of every module the code of ``module`` imports or names in a string: (name, line, named)."""
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno, False
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolved against the importing module's package
                parts = package.split(".")
                name = ".".join(parts[: len(parts) - (node.level - 1)] + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            yield name, node.lineno, False
            for alias in node.names:  # `from reach_nnmpc import replay` imports the package replay
                yield f"{name}.{alias.name}", node.lineno, False
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and MODULE_NAME.fullmatch(node.value):
            yield node.value, node.lineno, True  # a module named in a string: importlib.import_module, a plugin table


def is_part(name: str) -> bool:
    """``name`` (a component under reach_nnmpc) is one of its packages or top-level modules."""
    return (PACKAGE_DIR / name).is_dir() or (PACKAGE_DIR / f"{name}.py").is_file()


@functools.cache
def edges() -> list[Edge]:
    out = []
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        module = module_name(path)
        source = module.split(".")[1] if "." in module else ""
        for name, line, named in imported_names(path.read_text(encoding="utf-8"), module, path.name == "__init__.py"):
            where = f"{path.relative_to(PACKAGE_DIR.parent)}:{line}"
            top, _, rest = name.partition(".")
            if top != "reach_nnmpc":
                out.append(Edge(source, top, False, where, named))
            elif rest and is_part(target := rest.split(".")[0]) and target != source:
                out.append(Edge(source, target, True, where, named))
    return out


def test_the_parser_finds_the_edges_the_table_is_about() -> None:
    """A parser that found nothing would pass every rule; function-local imports count."""
    found = {(e.source, e.target) for e in edges() if e.internal}
    assert {("driver", "arm"), ("mpc", "model"), ("loop", "sim"), ("replay", "driver"), ("nodes", "mpc"),
            ("model", "recording"), ("replay", "mpc")} <= found  # the last two: imports inside functions
    code = ("import importlib\n\ndef f():\n    from ..mpc import config\n"
            "    importlib.import_module('reach_nnmpc.replay.protocol_replay')\n")
    names = [name for name, _, _ in imported_names(code, "reach_nnmpc.driver.link")]
    assert "reach_nnmpc.mpc" in names and "reach_nnmpc.replay.protocol_replay" in names  # relative, by string


def test_every_package_has_a_layer() -> None:
    packages = {module_name(p).split(".")[1] for p in PACKAGE_DIR.rglob("*.py") if "." in module_name(p)}
    assert packages - set(LAYERS) == set(), "place the new package in LAYERS (and in README's Layout table)"


def test_no_import_runs_up_the_layer_table() -> None:
    internal = [e for e in edges() if e.internal]
    upward = sorted({str(e) for e in internal if e.source and LAYERS[e.target] > LAYERS[e.source]})
    assert not upward, "imports from a higher layer:\n" + "\n".join(upward)
    from_root = sorted({str(e) for e in internal if not e.source and not e.named})
    assert not from_root, "reach_nnmpc/__init__.py imports the package:\n" + "\n".join(from_root)


def test_no_cycle_between_the_packages_of_a_layer() -> None:
    sideways: dict[str, set[str]] = {}
    evidence: dict[tuple[str, str], str] = {}
    for e in edges():
        if e.internal and e.source and LAYERS[e.target] == LAYERS[e.source]:
            sideways.setdefault(e.source, set()).add(e.target)
            evidence.setdefault((e.source, e.target), e.where)
    for start in sideways:
        stack, seen = [[start]], {start}
        while stack:
            route = stack.pop()
            for nxt in sideways.get(route[-1], ()):
                if nxt == start:
                    hops = zip(route, [*route[1:], start], strict=True)
                    raise AssertionError("import cycle: " + "; ".join(f"{a} → {b} ({evidence[a, b]})" for a, b in hops))
                if nxt not in seen:
                    seen.add(nxt)
                    stack.append([*route, nxt])


def test_the_layers_below_the_nodes_run_without_ros() -> None:
    ros = sorted({str(e) for e in edges() if e.source in ROS_FREE and e.target in ROS_MODULES})
    assert not ros, "ROS imported below the nodes:\n" + "\n".join(ros)
