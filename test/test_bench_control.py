"""The control benchmark (loop/bench_cases.py, loop/benchmark.py, ``reach-nnmpc bench control``): reproducible
draws that respect their constraints, a feasibility filter that rejects what it must, per-run figures that mean
what they say, the JSON of a 2-case run, and results that do not depend on the number of workers."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import numpy as np
import pytest

from reach_nnmpc.cli import main
from reach_nnmpc.loop.bench_cases import (
    LIMIT_MARGIN,
    PAYLOAD_CLASSES,
    STEP_RANGE,
    TORQUE_FRACTION,
    DrawStats,
    delivered_torque,
    draw_case,
    draw_cases,
    net_mass,
    static_check,
)
from reach_nnmpc.loop.benchmark import STALL_ERROR_RAD, ControllerSpec, case_metrics, run_one
from reach_nnmpc.loop.closed_loop import ClosedLoopResult
from reach_nnmpc.loop.iae_floor import race_iae
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.metrics import step_metrics
from reach_nnmpc.sim import payloads, statics
from reach_nnmpc.sim.params import ArmParams
from reach_nnmpc.sim.payloads import RANDOM_COM_RADIUS, RANDOM_DENSITY, RANDOM_MASS, Payload, load_payload

CONFIG = MPCConfig()
U_MIN, U_MAX = CONFIG.u_min, CONFIG.u_max


def test_the_draw_is_reproducible_and_does_not_depend_on_the_count() -> None:
    first, stats_a = draw_cases(1000, 12, U_MIN, U_MAX)
    again, stats_b = draw_cases(1000, 12, U_MIN, U_MAX)
    assert [c.as_dict() for c in first] == [c.as_dict() for c in again] and stats_a == stats_b
    fewer, _ = draw_cases(1000, 5, U_MIN, U_MAX)
    assert [c.as_dict() for c in fewer] == [c.as_dict() for c in first[:5]]
    other, _ = draw_cases(1001, 12, U_MIN, U_MAX)
    assert [c.start for c in other] != [c.start for c in first]


@pytest.mark.parametrize("base_motion", [False, True])
def test_the_draw_respects_its_constraints(base_motion: bool) -> None:
    cases, stats = draw_cases(7, 48, U_MIN, U_MAX, base_motion)
    nominal = ArmParams.nominal()
    lo = np.asarray(nominal.position_min) + LIMIT_MARGIN - 1e-12
    hi = np.asarray(nominal.position_max) - LIMIT_MARGIN + 1e-12
    for case in cases:
        assert case.payload_class == PAYLOAD_CLASSES[case.index % 4]
        start, target = np.asarray(case.start), np.asarray(case.target)
        assert np.all((start >= lo) & (start <= hi) & (target >= lo) & (target <= hi))
        step = np.abs(target - start)
        assert np.all((step >= STEP_RANGE[0] - 1e-12) & (step <= STEP_RANGE[1] + 1e-12))
        params = case.params()
        assert abs(net_mass(case.payload, params)) <= 2.0
        if case.payload_class == "random":
            assert case.payload is not None
            assert RANDOM_MASS[0] <= case.payload.mass <= RANDOM_MASS[1]
            density = case.payload.mass / case.payload.volume
            assert RANDOM_DENSITY[0] * (1 - 1e-9) <= density <= RANDOM_DENSITY[1] * (1 + 1e-9)
            assert float(np.linalg.norm(case.payload.com_offset)) <= RANDOM_COM_RADIUS + 1e-12
        assert (case.base_motion is not None) == base_motion
        # feasible by recomputation: the static torque at start and target within 70 % of the delivered bound
        up, down = delivered_torque(params, U_MIN, U_MAX)
        for q in (case.start, case.target):
            tau = statics.holding_torque(q, params, case.payload)
            assert np.all(tau <= TORQUE_FRACTION * up + 1e-12) and np.all(-tau <= TORQUE_FRACTION * down + 1e-12)
    # every kind is drawn
    assert {c.mount for c in cases} == {"upright", "inverted"}
    assert any(c.plant_seed is None for c in cases) and any(c.plant_seed is not None for c in cases)
    assert stats.total == sum(stats.rejected_by_class.values())


def test_the_delivered_bound_follows_the_plant_map_deadband_and_saturation() -> None:
    nominal = ArmParams.nominal()
    weak = dataclasses.replace(nominal, torque_per_amp=tuple(0.57 * t for t in nominal.torque_per_amp),
                               current_deadband_ma=(0.0,) * 4)
    up, down = delivered_torque(weak, U_MIN, U_MAX)
    np.testing.assert_allclose(up[:3], 0.57 * np.array(U_MAX[:3]), rtol=1e-9)  # a 57 % map: 57 % of the bound
    np.testing.assert_allclose(down, up)
    banded = dataclasses.replace(nominal, current_deadband_ma=(43.0,) * 4)
    up, _ = delivered_torque(banded, U_MIN, U_MAX)
    amps = U_MAX[0] / nominal.torque_per_amp[0]
    assert up[0] == pytest.approx(nominal.torque_per_amp[0] * (amps - 0.043))
    saturated = dataclasses.replace(nominal, torque_limit=(2.0, 2.0, 2.0, 0.3))
    np.testing.assert_allclose(delivered_torque(saturated, U_MIN, U_MAX)[0], [2.0, 2.0, 2.0, 0.3])
    # beyond the driver's current clamp nothing more arrives
    clamp = delivered_torque(nominal, (-100.0,) * 4, (100.0,) * 4)[0]
    assert clamp[1] == pytest.approx(nominal.torque_per_amp[1] * (0.450 - 0.010))


def test_the_filter_rejects_what_it_must() -> None:
    lo, hi = (-6.0, -6.0, -6.0, -0.55), (6.0, 6.0, 6.0, 0.55)  # a fixed bound: the figures below are for it
    nominal = ArmParams.nominal()
    extended, pose = (1.7, 1.3, 2.8, 1.6), (1.7, 1.0, 1.2, 1.6)  # shoulder torque 6.8 and 2.4 N·m (2 kg, 1 kg)
    heavy = Payload("lead_2kg", 2.0, 2.0 / 11340.0)
    ok, figures = static_check(nominal, heavy, [pose, extended], lo, hi)
    assert figures["worst_static_pos"][1] > TORQUE_FRACTION * figures["delivered_pos"][1] and not ok
    weights = load_payload("weights")
    assert static_check(nominal, weights, [pose], lo, hi)[0]
    weak = dataclasses.replace(nominal, torque_per_amp=(11.0, 11.0, 11.0, 3.9), current_deadband_ma=(43.0,) * 4)
    tau_d = statics.holding_torque(pose, weak, weights)[1]
    up_d = delivered_torque(weak, lo, hi)[0][1]  # 2.8 N·m of the nominal 6
    assert tau_d > TORQUE_FRACTION * up_d and not static_check(weak, weights, [pose], lo, hi)[0]
    # the inverted mount needs the same torque the other way: the bound's negative side decides
    flipped = nominal.with_mount("inverted")
    assert static_check(flipped, weights, [pose], lo, hi)[0]
    assert not static_check(flipped, weights, [pose], (-1.0, -1.0, -1.0, -0.55), U_MAX)[0]
    foam = Payload("foam", 1.5, 1.5 / 300.0)
    assert net_mass(foam, nominal) < -2.0  # floats up with 3.5 kg: beyond the lift
    # a small bound (±2 N·m) rejects most draws with the 1 kg weights and counts them, by class
    stats = DrawStats()
    case = draw_case(3, 2, (-2.0, -2.0, -2.0, -0.55), (2.0, 2.0, 2.0, 0.55), stats=stats)
    assert stats.rejected["static_torque"] == case.attempt > 0 and stats.rejected_by_class["weights"] == stats.total


def test_a_floating_payload_beyond_the_lift_is_rejected(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = {"n": 0}
    real = payloads.random_payload

    def buoyant_first(rng: Any, name: str = "random") -> Payload:
        calls["n"] += 1
        return Payload("foam", 1.5, 1.5 / 300.0) if calls["n"] == 1 else real(rng, name)

    monkeypatch.setattr(payloads, "random_payload", buoyant_first)
    stats = DrawStats()
    case = draw_case(1000, 3, U_MIN, U_MAX, stats=stats)  # index 3: the random class
    assert stats.rejected["lift"] == 1 and case.attempt >= 1 and case.payload is not None


def _result(q: np.ndarray, r: np.ndarray, u: np.ndarray) -> ClosedLoopResult:
    t = np.arange(q.shape[0]) * 0.05
    return ClosedLoopResult("test", ("a", "b"), t, q, np.zeros_like(q), u, r, np.ones(t.size), np.zeros(t.size),
                            np.zeros(t.size), [None] * t.size, None, step_metrics(t, q, r), 0.0, 0.0)


def test_case_metrics_tell_success_stall_and_bound() -> None:
    t = np.arange(101) * 0.05
    r = np.array([1.0, 2.0])
    settling = np.column_stack([1.0 - 0.5 * np.exp(-t / 0.3), 2.0 + 0.5 * np.exp(-t / 0.3)])
    u = np.zeros((t.size, 2))
    m = case_metrics(_result(settling, r, u), (-1.0, -1.0), (1.0, 1.0))
    assert m["success"] and not m["stall"] and m["settle_s"] < 2.0 and m["at_bound_fraction"] == 0.0
    assert m["iae"] == pytest.approx(2 * 0.5 * 0.3, rel=0.15)
    stuck = settling.copy()
    stuck[:, 1] = 2.0 + np.maximum(0.5 * np.exp(-t / 0.3), 1.5 * STALL_ERROR_RAD)
    u[:, 1] = 1.0
    m = case_metrics(_result(stuck, r, u), (-1.0, -1.0), (1.0, 1.0))
    assert not m["success"] and m["stall"] and m["settle_s"] is None and m["at_bound_fraction"] == 1.0
    late = settling.copy()
    late[:, 0] = np.where(t < 3.5, 0.6, 1.0)
    m = case_metrics(_result(late, r, np.zeros((t.size, 2))), (-1.0, -1.0), (1.0, 1.0))
    assert not m["success"] and not m["stall"] and m["settle_s"] == pytest.approx(3.5)


@pytest.mark.slow
def test_the_iae_floor_is_below_the_controllers_and_rises_with_a_weaker_bound() -> None:
    """The race at the bound (bench/iae_floor.py) is a floor: below what the NNMPC reaches on the same case, higher
    with half the torque (only a little: the motors' speed limits the race more than the torque), and zero for a
    case that asks for no move."""
    for case in draw_cases(3, 2, U_MIN, U_MAX)[0]:
        floor = race_iae(case, U_MAX)
        nnmpc = run_one(case, ControllerSpec("nnmpc", "nnmpc", CONFIG))[0]["iae"]
        assert 0.0 < floor < nnmpc
        assert race_iae(case, np.asarray(U_MAX) / 2) > floor
        assert race_iae(dataclasses.replace(case, target=case.start), U_MAX) == 0.0


def _bench(capsys: pytest.CaptureFixture[str], workers: int) -> dict[str, Any]:
    assert main(["bench", "control", "--cases", "2", "--seed", "1000", "--workers", str(workers), "--json",
                 "--no-progress", "--duration", "3.5"]) == 0
    return json.loads(capsys.readouterr().out)


def _without_timing(report: dict[str, Any]) -> list[Any]:
    return [{**case, "results": {name: {k: v for k, v in res.items() if not k.startswith("solve_ms")}
                                 for name, res in case["results"].items()}} for case in report["cases"]]


def test_a_two_case_run_has_its_keys_and_does_not_depend_on_workers(capsys: pytest.CaptureFixture[str]) -> None:
    one = _bench(capsys, 1)
    assert one.keys() >= {"seed", "split", "cases_requested", "duration_s", "controllers", "draws", "summary",
                          "cases"}
    assert one["split"] == "validation" and len(one["cases"]) == 2 and set(one["controllers"]) == {"nnmpc", "pid"}
    group_keys = {"cases", "success", "success_rate", "stalls", "settle_s_p50", "settle_s_p90", "overshoot_pct_p50",
                  "overshoot_pct_p90", "iae_mean", "at_bound_fraction_mean", "limit_violations", "solve_ms_p50",
                  "solve_ms_p99", "fallbacks"}
    for name in ("nnmpc", "pid"):
        assert set(one["summary"][name]) == {*PAYLOAD_CLASSES, "all"}
        assert one["summary"][name]["all"].keys() >= group_keys and one["summary"][name]["all"]["cases"] == 2
    case = one["cases"][0]
    assert case.keys() >= {"index", "payload_class", "payload", "plant", "mount", "start", "target", "results"}
    assert case["results"]["nnmpc"].keys() >= {"success", "stall", "settle_s", "overshoot_pct", "iae",
                                               "at_bound_fraction", "limit_violation", "fallbacks",
                                               "solve_ms_p50", "solve_ms_p99"}
    assert all(math.isfinite(case["results"][n]["iae"]) for n in ("nnmpc", "pid"))
    two = _bench(capsys, 2)
    assert _without_timing(two) == _without_timing(one)


def test_bad_arguments_give_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "control", "--cases", "0", "--seed", "1"]) == 2
    assert main(["bench", "control", "--cases", "2", "--seed", "1", "--model", "/no/such.npz"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("error" in line for line in err)
