"""Bad input to the CLI is one clear line and exit 2, never a traceback; a failing child of ``demo`` is one line
naming it and its log; ``demo --out`` never writes into an earlier run's folder."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from reach_nnmpc.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _one_line_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str], *words: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize("duration", ["0", "-1", "nan"])
def test_arm_watch_refuses_a_duration_that_is_not_positive(duration: str, capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_exit_2(["arm", "watch", "--port", "/nonexistent/tty", "--duration", duration], capsys, "--duration")


def test_arm_watch_refuses_a_nan_rate(capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_exit_2(["arm", "watch", "--port", "/nonexistent/tty", "--rate", "nan"], capsys, "--rate")


def test_a_slow_rate_still_stops_at_the_duration() -> None:
    from reach_nnmpc.sim.emulator import ArmEmulator
    from reach_nnmpc.sim.simple_plant import SimplePlant

    with ArmEmulator(SimplePlant()) as emulator:
        port = emulator.start()
        # one state every 1000 s, for 0.3 s: one state, then it ends (before, it slept the 1000 s)
        result = subprocess.run([sys.executable, "-m", "reach_nnmpc.cli", "arm", "watch", "--port", port, "--rate",
                                 "0.001", "--duration", "0.3", "--json"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert len(result.stdout.splitlines()) == 1


def test_eval_refuses_a_horizon_below_one(capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_exit_2(["eval", "--model", "m.npz", "--data", "bag", "--horizon", "0"], capsys, "--horizon")


def test_eval_json_writes_null_where_a_metric_is_not_a_number() -> None:
    import numpy as np

    from reach_nnmpc.commands.evaluate import _json_safe

    report = {"rmse": np.array([0.1, math.nan]), "n": 3, "ratio": math.inf, "rows": [{"x": float("nan")}]}
    text = json.dumps(_json_safe(report), allow_nan=False)
    assert json.loads(text) == {"rmse": [0.1, None], "n": 3, "ratio": None, "rows": [{"x": None}]}


def test_sim_serve_refuses_nan_latency(capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_exit_2(["sim", "serve", "--plant", "simple", "--latency", "nan"], capsys, "latency")


@pytest.mark.parametrize(("text", "words"), [
    ("mass: [1, 2\n", ("not valid YAML", "line")),
    ("mass: 1000000.0\n", ("beyond", "2 kg")),
    ("mass: 0.5\ncom_offset: 3\n", ("com_offset",)),
    ("mass: heavy\n", ("mass",)),
])
def test_a_bad_payload_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str,
                                        words: tuple[str, ...]) -> None:
    payload = tmp_path / "payload.yaml"
    payload.write_text(text)
    _one_line_exit_2(["sim", "serve", "--payload", str(payload)], capsys, *words)
    _one_line_exit_2(["demo", "--payload", str(payload), "--out", str(tmp_path / "run")], capsys, *words)
    assert not (tmp_path / "run").exists()  # refused before anything was started or written


def test_collect_refuses_a_bad_payload_file_in_one_line(tmp_path: Path) -> None:
    payload = tmp_path / "payload.yaml"
    payload.write_text("mass: [1, 2\n")
    result = subprocess.run([sys.executable, "-m", "reach_nnmpc.cli", "collect", "--duration", "1", "--payload",
                             str(payload), "--out", str(tmp_path / "data")], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and "not valid YAML" in result.stderr


def test_demo_refuses_a_folder_that_holds_an_earlier_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    earlier = tmp_path / "demo"
    (earlier / "logs").mkdir(parents=True)
    (earlier / "logs" / "driver.log").write_text("an earlier run's log\n")
    _one_line_exit_2(["demo", "--out", str(earlier)], capsys, "not empty")
    assert (earlier / "logs" / "driver.log").read_text() == "an earlier run's log\n"
    assert sorted(p.name for p in earlier.rglob("*")) == ["driver.log", "logs"]


def test_demo_refuses_a_truncated_model_before_starting(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = tmp_path / "model.npz"
    model.write_bytes((ROOT / "test" / "data" / "model.npz").read_bytes()[:500])
    _one_line_exit_2(["demo", "--model", str(model), "--out", str(tmp_path / "run")], capsys, "model.npz")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("option", ["--driver-param", "--controller-param"])
def test_demo_refuses_a_node_parameter_without_assignment(option: str, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_exit_2(["demo", option, "command_sync", "--out", str(tmp_path / "run")], capsys, option, "NAME:=VALUE")
    assert not (tmp_path / "run").exists()


def test_a_failing_child_is_one_line_naming_it_and_its_log(tmp_path: Path) -> None:
    """A controller parameter only nnmpc_node can judge: the demo's child exits 2, the demo says so in one line."""
    env = {**os.environ, "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", "MPLBACKEND": "Agg"}
    env.setdefault("ROS_DOMAIN_ID", "198")
    argv = ["demo", "--payload", "none", "--duration", "1", "--controller-param", "horizon:=-3",
            "--out", str(tmp_path / "run")]
    result = subprocess.run([sys.executable, "-m", "reach_nnmpc.cli", *argv], capture_output=True, text=True,
                            timeout=300, env=env)
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    failed = [line for line in result.stderr.splitlines() if "failed:" in line]
    assert len(failed) == 1 and "controller exited with code 2" in failed[0], result.stderr
    assert str(tmp_path / "run" / "logs" / "controller.log") in failed[0]
