"""Tier 2: the NNMPC (and the PID baseline) against the MuJoCo arm in one Python loop, with the shipped model.

Timing is the ROS loop's for the configuration (``run_closed_loop``'s default ``latency=None``, ``loop_latency``:
by default the driver's ``command_sync: immediate``, the command applied ``delay_fraction`` of a period after the
state it was computed from; with ``delay_steps`` = 1 the one-period delay of ``command_sync: cycle``). The
wall-clock cut-off of a solve is lifted so that the evaluation budget binds: a run does not depend on how busy the
machine is.

The assertions are properties, not tuned margins:

- safety: the plant never leaves its joint limits, every command is finite and inside the torque bounds;
- the error shrinks: over the last second every joint's mean |r − q| is below a tenth of its step and below its
  mean over the first half second;
- offset-free: with a constant unknown input torque the mean error over the last second is within one encoder count
  (0.1°) and the estimate moves by the torque (expected to fail: a stick-slip of a count or so remains); with three
  times the nominal Coulomb friction and the largest current dead-band, within ``FRICTION_TAIL_COUNTS`` on each of
  four sensor-noise seeds;
- settling: the paper's two cases settle (every joint inside its 2 % band and staying) within ``SETTLE_BOUND_S``,
  which is the largest slowest-joint settling time measured over ``bench/closed_loop_settling.py``'s distribution
  (both cases × 12 sensor-noise seeds with the default configuration, bench/results/closed_loop_settling.json)
  plus a margin of 1 s.

Solve times are reported by the benches, never asserted here.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("nlopt")

from reach_nnmpc.arm import CONTROLLED_JOINTS, joint_by_name
from reach_nnmpc.driver.protocol import Mode
from reach_nnmpc.loop.closed_loop import (
    ClosedLoopResult,
    MPCPolicy,
    PIDPolicy,
    loop_latency,
    mujoco_plant,
    run_closed_loop,
    unloaded_gravity,
)
from reach_nnmpc.mpc.adaptation import WeightAdaptation
from reach_nnmpc.mpc.config import SAME_CYCLE_DELAY_FRACTION, MPCConfig
from reach_nnmpc.mpc.controller import NNMPC
from reach_nnmpc.mpc.pid import JointPID, load_pid_config
from reach_nnmpc.sim.plant import DeviceReading

DATA = Path(__file__).resolve().parent.parent / "reach_nnmpc" / "data"
WRENCH = ("wrench", [1.2, 1.3, 1.1, 1.1], [1.7, 1.8, 1.6, 1.6])
WEIGHTS = ("weights", [2.0, 1.5, 1.1, 1.7], [2.5, 2.0, 1.6, 2.2])
UNLOADED = ("none", [1.2, 1.3, 1.1, 1.1], [1.7, 1.8, 1.6, 1.6])
DURATION = 5.0
SETTLE_BOUND_S = 3.1
"""Largest slowest-joint settling time of the measured distribution (see the module docstring; 2.1 s over 24 runs,
bench/results/closed_loop_settling.json) + 1 s."""
ENCODER_COUNT = math.radians(0.1)  # rad: the arm reports positions in 0.1° steps (docs/physics.md §4)


@pytest.fixture(scope="module")
def model() -> Any:
    path = DATA / "default_model.npz"
    if not path.exists():
        pytest.skip(f"no shipped default model at {path} (the model engineer's `reach-nnmpc train` output)")
    from reach_nnmpc.model.modelfile import load_model

    return load_model(path).fast


def untimed(**changes: Any) -> MPCConfig:
    return MPCConfig(**{"max_solve_ms": 1000.0, **changes})


def run_case(model: Any, case: tuple[str, list[float], list[float]], config: MPCConfig | None = None,
             adaptation: WeightAdaptation | None = None, latency: float | str | None = None, seed: int = 0,
             duration: float = DURATION) -> ClosedLoopResult:
    payload, start, target = case
    ctl = NNMPC(model, config or untimed(), adaptation)
    return run_closed_loop(mujoco_plant(payload, start, seed=seed), MPCPolicy(ctl), target, duration, latency=latency)


def assert_safe(res: ClosedLoopResult, config: MPCConfig) -> None:
    assert res.limit_violation == 0.0, f"plant left its joint limits by {res.limit_violation} rad"
    assert np.all(np.isfinite(res.u))
    # u rows are the torques after the driver's mA conversion (float32): a rounding's worth of tolerance
    assert np.all(res.u <= np.asarray(config.u_max) + 1e-5) and np.all(res.u >= np.asarray(config.u_min) - 1e-5)


def assert_error_shrinks(res: ClosedLoopResult) -> None:
    err = np.abs(res.r[None, :] - res.q)
    step = np.abs(res.r - res.q[0])
    first = err[res.t < 0.5].mean(axis=0)
    last = err[res.t >= res.t[-1] - 1.0].mean(axis=0)
    assert np.all(last < 0.1 * step), f"mean |e| over the last second {last} vs steps {step}"
    assert np.all(last < first), f"mean |e| over the last second {last} not below the first half second's {first}"


@pytest.mark.slow
@pytest.mark.parametrize("case", [WRENCH, WEIGHTS, UNLOADED], ids=["wrench", "weights", "unloaded"])
def test_paper_cases_are_safe_converge_and_settle(model: Any, case: tuple[str, list[float], list[float]]) -> None:
    config = untimed()
    res = run_case(model, case, config)
    assert_safe(res, config)
    assert_error_shrinks(res)
    slowest = res.metrics.max_settling_time()
    assert slowest is not None and slowest <= SETTLE_BOUND_S, f"settling times {res.metrics.settling_time_s}"


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["slsqp", "sqp"])
def test_the_other_solvers_control_the_arm_safely(model: Any, solver: str) -> None:
    config = untimed(solver=solver)
    res = run_case(model, WEIGHTS, config)
    assert_safe(res, config)
    assert_error_shrinks(res)


@pytest.mark.slow
def test_delay_compensation_improves_the_delayed_loop(model: Any) -> None:
    """Against the one-period delay of ``command_sync: cycle``, the same controller told there is none
    (delay_steps=0) tracks worse: its integrated absolute error is larger than the compensated controller's."""
    with_comp = run_case(model, WRENCH, untimed(delay_steps=1, delay_fraction=0.0), latency="period")
    without = run_case(model, WRENCH, untimed(delay_steps=0, delay_fraction=0.0), latency="period")
    assert without.limit_violation == 0.0
    assert iae(without) > iae(with_comp)


@pytest.mark.slow
def test_the_default_timing_is_the_same_cycle_one_it_compensates(model: Any) -> None:
    """By default the loop runs the driver's ``command_sync: immediate`` with the lag the configuration compensates
    (delay_fraction of a period, the dead time measured through ROS), and the paper's wrench case is safe and
    converges in it; the cycle mode's configuration gets the one-period delay."""
    config = untimed()
    assert (config.delay_steps, config.delay_fraction) == (0, SAME_CYCLE_DELAY_FRACTION)
    assert loop_latency(config) == pytest.approx(SAME_CYCLE_DELAY_FRACTION * config.dt)
    assert loop_latency(untimed(delay_steps=1, delay_fraction=0.0)) == "period"
    with pytest.raises(ValueError, match="0 or 1 period"):
        loop_latency(untimed(delay_steps=2, delay_fraction=0.0))
    res = run_case(model, WRENCH, config)
    assert_safe(res, config)
    assert_error_shrinks(res)


def iae(res: ClosedLoopResult) -> float:
    return float(np.abs(res.r[None, :] - res.q).sum() * 0.05)


@pytest.mark.slow
def test_immediate_command_at_another_lag_converges(model: Any) -> None:
    """The ``command_sync: immediate`` pairing at another lag (20 ms, delay_fraction 0.4) runs safely and converges."""
    config = untimed(delay_steps=0, delay_fraction=0.4)
    res = run_case(model, WRENCH, config, latency=0.02)
    assert_safe(res, config)
    assert res.fallback_count == 0
    assert_error_shrinks(res)


class InputTorque:
    """A plant wrapper that adds a constant torque the controller does not know to every joint's command (as a
    current, through the joint's torque per amp): a constant unknown input disturbance."""

    def __init__(self, plant: Any, torque: list[float]) -> None:
        self.plant = plant
        specs = [joint_by_name(name) for name in CONTROLLED_JOINTS]
        self.extra_ma = {s.device_id: t / s.torque_per_amp * 1000.0 for s, t in zip(specs, torque, strict=True)}

    @property
    def time(self) -> float:
        return float(self.plant.time)

    def set_mode(self, device_id: int, mode: Mode) -> None:
        self.plant.set_mode(device_id, mode)

    def set_setpoint(self, device_id: int, mode: Mode, value: float) -> None:
        extra = self.extra_ma.get(device_id, 0.0) if mode == Mode.CURRENT else 0.0
        self.plant.set_setpoint(device_id, mode, value + extra)

    def mode(self, device_id: int) -> Mode:
        return Mode(self.plant.mode(device_id))

    def advance(self, dt: float) -> None:
        self.plant.advance(dt)

    def read(self, device_id: int) -> DeviceReading:
        reading: DeviceReading = self.plant.read(device_id)
        return reading


def assert_zero_steady_state_error(res: ClosedLoopResult) -> None:
    tail = np.abs((res.r[None, :] - res.q)[res.t >= res.t[-1] - 1.0].mean(axis=0))
    assert np.all(tail <= ENCODER_COUNT), f"steady-state error {tail} rad (one count: {ENCODER_COUNT:.5f} rad)"


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="known: the estimator's integral push leaves a stick-slip of 1-3 encoder counts "
                   "on some joints (measured with horizon 7 and 16, docs/tuning.md); strict: passes again = fixed")
def test_a_constant_unknown_input_torque_leaves_no_steady_state_error(model: Any) -> None:
    """The unloaded arm with a constant torque added to every command (E, D, C, B); the controller is not told. The
    estimate moves by the added torque (against the same run without it) and the error vanishes."""
    injected = np.array([-0.8, 1.5, 0.6, -0.1])
    payload, start, target = UNLOADED
    estimates = []
    for torque in (np.zeros(4), injected):
        config = untimed()
        ctl = NNMPC(model, config)
        plant = InputTorque(mujoco_plant(payload, start), list(torque))
        res = run_closed_loop(plant, MPCPolicy(ctl), target, 8.0)
        assert_safe(res, config)
        assert_zero_steady_state_error(res)
        estimates.append(ctl.disturbance.copy())
    shift = estimates[1] - estimates[0]
    np.testing.assert_allclose(shift, injected, atol=0.3 * np.abs(injected).max(), rtol=0.3)


FRICTION_TAIL_COUNTS = 2.0
"""Steady error allowed under heavy friction [encoder counts]: the largest measured over the test's four sensor-noise
seeds is 1.27 counts with the defaults of docs/tuning.md §Round 14; within one count on one seed of the four."""


@pytest.mark.slow
def test_coulomb_friction_and_dead_band_leave_at_most_two_counts_of_steady_error(model: Any) -> None:
    """Three times the nominal Coulomb friction (docs/physics.md §5.1's upper end) and the largest current dead-band
    of the randomised plant: the joints stick wherever they stop, and the estimate's integral push breaks them
    loose until they rest within a stick-slip of a count or two, on each of four sensor-noise seeds."""
    from reach_nnmpc.sim.mujoco_arm import MujocoArm
    from reach_nnmpc.sim.params import ArmParams

    nominal = ArmParams.nominal()
    params = dataclasses.replace(nominal, coulomb_friction=tuple(3.0 * f for f in nominal.coulomb_friction),
                                 current_deadband_ma=(43.0, 43.0, 43.0, 20.0))
    _, start, target = UNLOADED
    config = untimed()
    for seed in range(4):
        plant = MujocoArm(params, None, seed=seed)
        plant.set_joint_positions(np.asarray(start, dtype=float))
        res = run_closed_loop(plant, MPCPolicy(NNMPC(model, config)), target, 8.0)
        assert_safe(res, config)
        tail = np.abs((res.r[None, :] - res.q)[res.t >= res.t[-1] - 1.0].mean(axis=0)) / ENCODER_COUNT
        assert np.all(tail <= FRICTION_TAIL_COUNTS), f"seed {seed}: steady error {tail} encoder counts"


@pytest.mark.slow
def test_adaptation_reacts_to_the_payload_and_stays_bounded(model: Any) -> None:
    """The weight law raises the gains of joints the payload loads, within its bound. It is a test of the law, so
    the paper's formulation runs without the disturbance estimate that would remove the error it reacts to."""
    law = WeightAdaptation()
    # the law was tuned with COBYLA in v = u/u_max (rhobeg 0.1) and the paper's horizon
    config = untimed(disturbance_estimate=False, solver="cobyla", cobyla_scaling="box", rhobeg=0.1, horizon=7,
                     blocks=(1, 2, 4))
    res = run_case(model, WEIGHTS, config, adaptation=law)
    assert res.gain is not None and res.gain.shape == (res.t.size, 4)
    assert np.all(res.gain >= 1.0) and np.all(res.gain <= law.config.max_gain + 1e-9)
    assert res.gain.max() > 1.0  # it reacted
    moving = res.t < 0.5  # the big move: no steady error yet, so no reason to stiffen the loop
    assert np.all(res.gain[moving] < 1.05)
    assert_safe(res, config)


@pytest.mark.slow
def test_pid_baseline_runs_within_limits_and_converges(model: Any) -> None:
    payload, start, target = WRENCH
    config = MPCConfig()
    pid = load_pid_config()  # the baseline as shipped (reach_nnmpc/data/pid.yaml), as nnmpc_node runs it
    gravity = unloaded_gravity("upright") if pid.gravity_feedforward else None
    res = run_closed_loop(mujoco_plant(payload, start), PIDPolicy(JointPID(pid.gains(config), gravity), 0.05),
                          target, DURATION)
    assert_safe(res, config)
    assert_error_shrinks(res)
    summary = res.summary()
    assert len(summary["settling_time_s"]) == 4 and summary["fallbacks"] == 0


def test_closed_loop_summary_has_the_demo_keys(model: Any) -> None:
    payload, start, target = UNLOADED
    res = run_closed_loop(mujoco_plant(payload, start), MPCPolicy(NNMPC(model, MPCConfig())), target, 0.5)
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
