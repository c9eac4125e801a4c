"""Training data that covers the benchmark: ``collect --payload random|random-body --mount random`` (sim/scenario.py)
records what it drew, and ``eval`` reports per payload class from it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from reach_nnmpc.cli import main
from reach_nnmpc.loop.collect import SUMMARY_FILE
from reach_nnmpc.model.modelfile import packaged_model_path
from reach_nnmpc.sim.params import ArmParams
from reach_nnmpc.sim.payloads import PAYLOAD_CLASSES
from reach_nnmpc.sim.scenario import resolve_scenario


def test_scenarios_are_reproducible_and_cover_every_class_and_mount() -> None:
    assert resolve_scenario("random", "random", "random", 5) == resolve_scenario("random", "random", "random", 5)
    drawn = [resolve_scenario("random", "random", "none", seed) for seed in range(40)]
    assert {s.payload_class for s in drawn} == set(PAYLOAD_CLASSES)
    assert {s.mount for s in drawn} == {"upright", "inverted"}
    for s in drawn:
        assert (s.payload is None) == (s.payload_class == "none") and s.base_motion is None
    body = resolve_scenario("random-body", "upright", "none", 3)
    assert body.payload_class == "random" and body.payload is not None and body.mount == "upright"
    assert resolve_scenario("wrench", "inverted", "random", 3).payload_class == "wrench"
    assert resolve_scenario("wrench", "inverted", "random", 3).base_motion is not None
    # the scenario's stream is its own: the plant of a seed does not depend on it
    assert ArmParams.randomised(3) == ArmParams.randomised(3)


def test_custom_payloads_and_bad_choices(tmp_path: Path) -> None:
    custom = tmp_path / "rock.yaml"
    custom.write_text("mass: 0.8\nvolume: 3.0e-4\n", encoding="utf-8")
    assert resolve_scenario(str(custom), "upright", "none", 1).payload_class == "custom"
    with pytest.raises(ValueError, match="mount"):
        resolve_scenario("none", "sideways", "none", 1)
    with pytest.raises(ValueError, match="unknown payload"):
        resolve_scenario("anvil", "upright", "none", 1)


def test_collect_records_the_draw_and_eval_reports_per_class(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    bags = []
    for seed, payload in ((11, "random-body"), (12, "weights")):
        out = tmp_path / f"bag_{seed}"
        assert main(["collect", "--duration", "4", "--seed", str(seed), "--payload", payload, "--mount", "random",
                     "--out", str(out), "--no-progress", "--no-plot"]) == 0
        summary = json.loads((out / SUMMARY_FILE).read_text())
        assert summary["payload_class"] == ("random" if payload == "random-body" else "weights")
        assert summary["mount"] in ("upright", "inverted") and summary["payload_spec"]["mass"] > 0
        bags.append(str(out))
    capsys.readouterr()
    assert main(["eval", "--model", str(packaged_model_path()), "--data", *bags, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["per_class"]) == {"random", "weights"}
    for per_class in report["per_class"].values():
        assert per_class["samples"] > 50 and len(per_class["rollout7_rmse_q"]) == 4
        assert "constant_velocity" in per_class["baselines"]
    assert main(["eval", "--model", str(packaged_model_path()), "--data", *bags]) == 0
    assert "class weights" in capsys.readouterr().out


def test_collect_rejects_simulation_choices_for_a_port(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["collect", "--duration", "1", "--port", "/dev/null", "--mount", "random",
                 "--out", str(tmp_path / "bag")]) == 2
    assert "not --port" in capsys.readouterr().err and not (tmp_path / "bag").exists()


def test_a_packaged_model_per_mount() -> None:
    from reach_nnmpc.model.modelfile import ModelFileError, load_model

    up, down = packaged_model_path(), packaged_model_path("inverted")
    assert (up.name, down.name) == ("default_model.npz", "default_model_inverted.npz") and up == packaged_model_path(
        "upright")
    assert load_model(down).fast.joint_names == load_model(up).fast.joint_names
    with pytest.raises(ModelFileError, match="mount"):
        packaged_model_path("sideways")
