"""config/nnmpc.yaml is the one source of the NNMPC's tuned defaults: the library, the packaged copy and the node
agree with it, and a bad file is a clear one-line error."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import pytest
import yaml

from reach_nnmpc.interfaces import EmptyList
from reach_nnmpc.mpc.config import TUNED_FIELDS, MPCConfig, MPCConfigError
from reach_nnmpc.mpc.config_file import PACKAGED_CONFIG, ConfigFileError, node_parameters

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config" / "nnmpc.yaml"


def test_the_packaged_file_is_config_nnmpc_yaml() -> None:
    assert PACKAGED_CONFIG.read_bytes() == CONFIG.read_bytes()


def test_every_tuned_field_is_in_the_file_and_is_the_library_default() -> None:
    params = node_parameters(CONFIG)
    config = MPCConfig()
    for name in TUNED_FIELDS:
        assert name in params, f"config/nnmpc.yaml has no {name!r}"
        value = params[name]
        assert (tuple(value) if isinstance(value, list) else value) == getattr(config, name), name
    mpc_fields = {f.name for f in fields(MPCConfig)}
    in_file = {k for k in params if k in mpc_fields and k != "joints"}
    assert in_file == set(TUNED_FIELDS), "a controller key in the file that MPCConfig does not take from it"
    assert MPCConfig.from_yaml(CONFIG) == config


def test_the_node_declares_the_file_s_values() -> None:
    pytest.importorskip("rclpy")
    from reach_nnmpc.nodes.nnmpc_node import parameter_defaults

    params = node_parameters(CONFIG)
    defaults = parameter_defaults()
    config = MPCConfig()
    for name in TUNED_FIELDS:
        declared = defaults[name]
        # per-joint lists are declared empty (= MPCConfig's value, which is the file's)
        value = getattr(config, name) if isinstance(declared, EmptyList) else declared
        expected = params[name]
        assert (tuple(value) if isinstance(value, list | tuple) else value) == \
            (tuple(expected) if isinstance(expected, list) else expected), name


def test_from_yaml_reads_another_file(tmp_path: Path) -> None:
    loaded = yaml.safe_load(CONFIG.read_text(encoding="utf-8"))
    loaded["/**/nnmpc_node"]["ros__parameters"]["q1"] = [1.0, 2.0, 3.0, 4.0]
    loaded["/**/nnmpc_node"]["ros__parameters"]["max_evals"] = 77
    other = tmp_path / "nnmpc.yaml"
    other.write_text(yaml.safe_dump(loaded), encoding="utf-8")
    config = MPCConfig.from_yaml(other, horizon=5, blocks=(1, 4))
    assert config.q1 == (1.0, 2.0, 3.0, 4.0) and config.max_evals == 77 and config.horizon == 5


@pytest.mark.parametrize(("text", "error", "match"), [
    ("", ConfigFileError, "one section"),
    ("/**/nnmpc_node: {}\n", ConfigFileError, "ros__parameters"),
    ("a: [\n", ConfigFileError, "cannot read"),
    ("/**/nnmpc_node:\n  ros__parameters:\n    q1: [1.0]\n", MPCConfigError, "q1 has 1 values"),
])
def test_a_bad_file_is_a_clear_error(tmp_path: Path, text: str, error: type[Exception], match: str) -> None:
    bad = tmp_path / "nnmpc.yaml"
    bad.write_text(text, encoding="utf-8")
    with pytest.raises(error, match=match) as info:
        MPCConfig.from_yaml(bad)
    assert "\n" not in str(info.value)
