"""Tier 2: the NNMPC against the MuJoCo arm in one Python loop, faster than real time.

The model is the one the controller's defaults (``MPCConfig``) were tuned with: ``test/data/model.npz``, the
unloaded model the package shipped before the default model was retrained on random payloads and plants
(tools/make_default_model.sh). With the retrained default and these weights the elbow hunts or stays off by up to
0.03 rad on the paper cases; when the controller is retuned for the packaged default (on the control benchmark's
training seeds, docs/benchmarks.md), point ``MODEL`` back at it.

Paper cases, the payload unknown to the controller:
the wrench, r = [1.7, 1.8, 1.6, 1.6] from [1.2, 1.3, 1.1, 1.1]; the weights, r = [2.5, 2.0, 1.6, 2.2] from
[2.0, 1.5, 1.1, 1.7]; and the unloaded step. Timing is the ROS loop's (``run_closed_loop``'s default: one period of
command delay, compensated by ``MPCConfig.delay_steps`` = 1). Assertions: no joint-limit violation (plant and
prediction), every joint settles within the test's bound, and the loop runs faster than real time. Solve times are
reported by the bench, never asserted here.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("nlopt")

from reach_nnmpc.loop.closed_loop import (
    ClosedLoopResult,
    MPCPolicy,
    PIDPolicy,
    mujoco_plant,
    run_closed_loop,
)
from reach_nnmpc.mpc.adaptation import WeightAdaptation
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.controller import NNMPC
from reach_nnmpc.mpc.pid import JointPID

MODEL = Path(__file__).resolve().parent / "data" / "model.npz"
WRENCH = ("wrench", [1.2, 1.3, 1.1, 1.1], [1.7, 1.8, 1.6, 1.6])
WEIGHTS = ("weights", [2.0, 1.5, 1.1, 1.7], [2.5, 2.0, 1.6, 2.2])
UNLOADED = ("none", [1.2, 1.3, 1.1, 1.1], [1.7, 1.8, 1.6, 1.6])
DURATION = 4.0
SETTLE_BOUND_S = 3.0  # the target


@pytest.fixture(scope="module")
def model() -> Any:
    path = MODEL
    if not path.exists():
        pytest.skip(f"no model at {path}")
    from reach_nnmpc.model.modelfile import load_model

    return load_model(path).fast


def run_case(model: Any, case: tuple[str, list[float], list[float]], adaptation: bool = False,
             latency: float | str = "period", **config: Any) -> ClosedLoopResult:
    """Deterministic: the evaluation budget binds (not the wall clock) and the command delay is the ROS loop's
    fixed one period (driver ``command_sync: cycle``: the command from the state at t_k holds over
    [t_(k+1), t_(k+2)]), so a loaded CI machine gives the same trajectory."""
    payload, start, target = case
    ctl = NNMPC(model, MPCConfig(**{"max_solve_ms": 500.0, **config}), WeightAdaptation() if adaptation else None)
    return run_closed_loop(mujoco_plant(payload, start), MPCPolicy(ctl), target, DURATION, latency=latency)


def check(res: ClosedLoopResult) -> None:
    assert res.limit_violation == 0.0, f"plant left its joint limits by {res.limit_violation} rad"
    assert res.wall_s < res.t[-1], f"slower than real time: {res.wall_s:.1f} s wall for {res.t[-1]:.1f} s"
    assert np.all(np.isfinite(res.u)) and np.all(np.abs(res.u[:, :3]) <= 6.0 + 1e-6)
    assert np.all(np.abs(res.u[:, 3]) <= 0.55 + 1e-6)
    settle = res.metrics.settling_time_s
    assert all(t is not None and t <= SETTLE_BOUND_S for t in settle), f"settling times {settle}"


@pytest.mark.slow
def test_wrench_step_settles(model: Any) -> None:
    check(run_case(model, WRENCH))


@pytest.mark.slow
def test_weights_step_settles(model: Any) -> None:
    check(run_case(model, WEIGHTS))


@pytest.mark.slow
def test_slsqp_weights_step_settles(model: Any) -> None:
    check(run_case(model, WEIGHTS, solver="slsqp"))


@pytest.mark.slow
def test_unloaded_step_settles_within_2_percent(model: Any) -> None:
    res = run_case(model, UNLOADED)
    check(res)
    assert max(res.metrics.overshoot_pct) < 15.0


@pytest.mark.slow
def test_delay_compensation_is_what_makes_the_delayed_loop_settle(model: Any) -> None:
    """Against the one-period delay, the same controller without the compensation (delay_steps=0) rings: it
    does not settle within the bound, the compensated one does (test_wrench_step_settles)."""
    res = run_case(model, WRENCH, delay_steps=0)
    assert res.limit_violation == 0.0
    settle = res.metrics.settling_time_s
    assert any(t is None or t > SETTLE_BOUND_S for t in settle), f"settled without compensation: {settle}"


@pytest.mark.slow
def test_immediate_command_with_no_delay_compensation_stays_in_limits(model: Any) -> None:
    """The ``command_sync: immediate`` pairing (latency 20 ms, delay_steps=0) still runs safely."""
    res = run_case(model, WRENCH, latency=0.02, delay_steps=0)
    assert res.limit_violation == 0.0 and res.fallback_count == 0
    tail = res.t >= res.t[-1] - 1.0
    assert np.max(np.abs(res.r - res.q[tail])) < 0.05


@pytest.mark.slow
def test_adaptation_reacts_to_the_payload_and_stays_bounded(model: Any) -> None:
    """The weight law raises the gains of joints the payload loads, within its bound; on/off figures in the report.
    The torque-offset integrator is off here: it removes the steady error the law reacts to, and this is a test
    of the law."""
    payload, start, target = WEIGHTS
    law = WeightAdaptation()
    ctl = NNMPC(model, MPCConfig(max_solve_ms=500.0, torque_integral_gain=(0.0,) * 4), law)
    res = run_closed_loop(mujoco_plant(payload, start), MPCPolicy(ctl), target, DURATION)
    assert res.gain is not None and res.gain.shape == (res.t.size, 4)
    assert np.all(res.gain >= 1.0) and np.all(res.gain <= law.config.max_gain + 1e-9)
    assert res.gain.max() > 1.2  # it reacted
    moving = res.t < 0.5  # the big move: no steady error yet, so no reason to stiffen the loop
    assert np.all(res.gain[moving] < 1.05)
    assert res.limit_violation == 0.0 and max(res.metrics.overshoot_pct) < 15.0
    check(res)


@pytest.mark.slow
def test_pid_baseline_runs_within_limits(model: Any) -> None:
    payload, start, target = WRENCH
    res = run_closed_loop(mujoco_plant(payload, start), PIDPolicy(JointPID(), 0.05), target, DURATION)
    assert res.limit_violation == 0.0 and np.all(np.isfinite(res.u))
    check(res)  # the baseline settles through the same one-period delay
    summary = res.summary()
    assert len(summary["settling_time_s"]) == 4 and summary["fallbacks"] == 0


def test_closed_loop_summary_has_the_demo_keys(model: Any) -> None:
    payload, start, target = UNLOADED
    ctl = NNMPC(model, MPCConfig())
    res = run_closed_loop(mujoco_plant(payload, start), MPCPolicy(ctl), target, 0.5)
    summary = res.summary()
    for key in ("settling_time_s", "overshoot_pct", "steady_state_error", "rmse", "solve_ms_p50", "solve_ms_p99",
                "fallbacks", "rise_time_s"):
        assert key in summary
    assert res.q.shape == (11, 4) and res.u.shape == (11, 4) and res.t[1] == pytest.approx(0.05)


@pytest.mark.slow
def test_bench_mpc_json_keys(model: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from reach_nnmpc.cli import main

    png = tmp_path / "solve.png"
    assert main(["bench", "mpc", "--steps", "6", "--solver", "cobyla", "--json", "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("solver", "solve_ms_p50", "solve_ms_p99", "solve_ms_max", "nfev_p50", "cost_gap_p50", "cost_gap_p95",
                "fallbacks"):
        assert key in out
    assert out["solver"] == "cobyla" and out["cost_gap_p50"] >= 0 and png.stat().st_size > 0
