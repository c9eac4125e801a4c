"""The NNMPC's tuned defaults come from one file: ``config/nnmpc.yaml``, nnmpc_node's parameter file.

The package ships it as ``reach_nnmpc/data/nnmpc.yaml`` (a link to ``config/nnmpc.yaml`` in the source tree; an
installed package carries a copy), so ``MPCConfig()``, ``MPCConfig.from_yaml(path)``, the node (which declares its
parameters from ``MPCConfig()``) and the launch file (which loads ``share/reach_nnmpc/config/nnmpc.yaml``) all read
the same values. How they were chosen: ``docs/tuning.md``.

The file is a ROS parameter file with one section, ``/**/nnmpc_node: ros__parameters: {...}``; the keys that are
``MPCConfig`` fields are the controller's, the others the node's own (``interfaces.NNMPC_NODE_PARAMETERS``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

PACKAGED_CONFIG = Path(__file__).resolve().parent.parent / "data" / "nnmpc.yaml"
NODE_SECTION = "/**/nnmpc_node"


class ConfigFileError(ValueError):
    """A missing or malformed nnmpc.yaml; the message names the file and what is wrong."""


def node_parameters(path: str | Path = PACKAGED_CONFIG) -> dict[str, Any]:
    """The ``ros__parameters`` of the file's nnmpc_node section."""
    path = Path(path)
    try:
        loaded = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        reason = " ".join(str(exc).split())  # YAML errors span lines: one line here
        raise ConfigFileError(f"{path}: cannot read the NNMPC configuration: {reason}") from None
    if not isinstance(loaded, dict) or len(loaded) != 1:
        raise ConfigFileError(f"{path}: expected one section `{NODE_SECTION}:`")
    [section] = loaded.values()
    params = section.get("ros__parameters") if isinstance(section, dict) else None
    if not isinstance(params, dict):
        raise ConfigFileError(f"{path}: the section has no `ros__parameters` mapping")
    return params


def controller_values(params: dict[str, Any], fields: set[str]) -> dict[str, Any]:
    """The entries of ``params`` that are ``MPCConfig`` fields, lists as tuples; an empty list or string means
    "the built-in value" and is left out."""
    out: dict[str, Any] = {}
    for key, value in params.items():
        if key not in fields or value in ([], ""):
            continue
        out[key] = tuple(value) if isinstance(value, list) else value
    return out


def packaged_values(fields: set[str]) -> dict[str, Any]:
    """The controller's values in the packaged file (read once, at import of ``mpc/config.py``)."""
    return controller_values(node_parameters(PACKAGED_CONFIG), fields)
