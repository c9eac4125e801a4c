"""Replay the NNMPC's recorded solves from a bag and check each one (no ROS).

nnmpc_node records its effective configuration and the model file's sha256 (``~/config``, latched) and, for every
solve, the ``ControllerMemory`` it started from, its inputs, clock, plan, cost and command (``~/status``;
``recorded_solves.py``). ``replay_controller`` rebuilds the controller from the recorded configuration (never
today's defaults: a bag recorded before a retune still replays) and, per solve, restores the recorded memory, so one
solve's difference never propagates to the next. Two modes:

``checked`` (the default; the same answer on every machine). An optimiser stopped by a budget follows a path that
ulp-level differences of CPU-dispatched floating point can flip, so re-solving is not a portable check. Instead:

1. ``NNMPC.prepare`` poses the problem from the recorded memory and inputs (the estimator's update, the
   integrals, the delay prediction through the model): continuous functions, so ulp-level differences stay
   ulp-sized;
2. the recorded plan's cost in that problem equals the recorded cost within ``COST_RTOL`` — this fails when a cost
   weight, a bound, the model or the problem's construction changed;
3. the solver's part: the plan is within the bounds, meets the joint-limit constraints, and (unless the solve fell
   back) is no worse than the warm start the solver was given, when that was feasible;
4. ``NNMPC.finish`` with the recorded plan gives the recorded command (``COMMAND_ATOL``), the same fallback, and
   the memory the next record starts from (``MEMORY_RTOL``), and the published command is the recorded one.

``exact``: the solver is run again on each recorded problem (the wall-clock budget off; COBYLA given the evaluation
count it used) and its command must match within ``COMMAND_ATOL`` — only meaningful on the machine and software
that recorded the bag (a test records a short closed loop and replays it this way). A solve the wall clock cut
with a solver whose budget is not an evaluation count (SQP) cannot be re-run exactly: it is skipped and counted.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from reach_nnmpc.replay.recorded_solves import (
    NotReplayableError,
    RecordedRun,
    RecordedSolve,
    config_fields,
    mpc_config_fields,
    read_run,
)
from reach_nnmpc.replay.report import COMMAND_ATOL, ControllerReplayReport, Difference

__all__ = ["COMMAND_ATOL", "COST_RTOL", "MEMORY_RTOL", "NotReplayableError", "replay_controller"]

COST_RTOL = 1e-6
"""Relative tolerance of a recorded plan's recomputed cost (and of the warm-start comparison). Cross-CPU
differences are ulp-level (relative 1e-13 or so, amplified a little by the horizon's rollout); a 1 % change of one
weight moves the cost by about 1e-3 (test_replay.py measures both)."""
MEMORY_RTOL = 1e-6
MEMORY_ATOL = 1e-9
"""The memory a replayed solve leaves vs the memory the next record starts from: |a − b| ≤ ATOL + RTOL·|b|."""


def replay_controller(bag: str | Path, model: str | Path | None = None, *, mode: str = "checked",
                      config_overrides: Mapping[str, Any] | None = None) -> ControllerReplayReport:
    """Check every recorded solve of ``bag`` (see the module docstring). ``model``: the model file (default: the
    recorded path, else one of that name beside the bag); its sha256 must be the recorded one.
    ``config_overrides`` change recorded config fields (what-if replays; a changed weight must fail)."""
    if mode not in ("checked", "exact"):
        raise ValueError(f"mode must be 'checked' or 'exact', got {mode!r}")
    bag = Path(bag)
    run = read_run(bag)
    if run.controller != "nnmpc":
        raise NotReplayableError(f"{bag}: recorded with controller {run.controller!r}: only the NNMPC is replayed")
    model_path = _model_path(bag, run, model)
    report = ControllerReplayReport(str(bag), str(model_path), mode=mode, solves_recorded=len(run.solves))
    sha = hashlib.sha256(model_path.read_bytes()).hexdigest()
    if run.model_sha256 is not None and sha != run.model_sha256:
        report.differences.append(Difference("model", 0, 0.0, "sha256", run.model_sha256, sha))
    controller = _controller(run, model_path, config_overrides, report)
    t0 = run.solves[0].now
    for i, solve in enumerate(run.solves):
        following = run.solves[i + 1] if i + 1 < len(run.solves) else None
        if tuple(solve.q.tolist()) not in run.joint_positions:
            report.differences.append(Difference("state", solve.index, solve.now - t0, "q", "a recorded "
                                                 "/joint_states position", solve.q.tolist()))
        if mode == "exact":
            _resolve(controller, solve, report, t0)
        else:
            _check(controller, solve, following, report, t0)
    return report


def _model_path(bag: Path, run: RecordedRun, model: str | Path | None) -> Path:
    if model is not None:
        path = Path(model)
    else:
        path = Path(run.model_path)
        if not path.is_file() and (bag / path.name).is_file():
            path = bag / path.name
        elif not path.is_file() and (bag.parent / path.name).is_file():
            path = bag.parent / path.name
    if not path.is_file():
        raise FileNotFoundError(f"{bag}: model file {path} not found (recorded {run.model_path!r}): pass --model")
    return path


def _controller(run: RecordedRun, model_path: Path, overrides: Mapping[str, Any] | None,
                report: ControllerReplayReport) -> Any:
    from reach_nnmpc.model.modelfile import load_model
    from reach_nnmpc.mpc.adaptation import AdaptationConfig, WeightAdaptation
    from reach_nnmpc.mpc.config import MPCConfig
    from reach_nnmpc.mpc.controller import NNMPC

    kwargs, notes = config_fields(run.config, mpc_config_fields())
    report.notes += notes
    kwargs.update(overrides or {})
    if overrides:
        report.notes.append(f"recorded config overridden: {sorted(overrides)}")
    config = MPCConfig(**kwargs)
    report.config = {k: str(v) for k, v in config.as_dict().items()}
    fast = load_model(model_path, expect_joints=config.joints, expect_dt=config.dt).fast
    adaptation = None
    if run.adaptation is not None:
        adaptation = WeightAdaptation(AdaptationConfig(**{k: _tuple(v) for k, v in run.adaptation.items()}))
    return NNMPC(fast, config, adaptation)


def _tuple(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def _check(controller: Any, solve: RecordedSolve, following: RecordedSolve | None,
           report: ControllerReplayReport, t0: float) -> None:
    from reach_nnmpc.mpc.tracker import SolverResult

    cfg = controller.config
    t = solve.now - t0

    def differ(kind: str, name: str, expected: Any, got: Any) -> None:
        report.differences.append(Difference(kind, solve.index, t, name, expected, got))

    controller.restore(solve.memory)
    prepared = controller.prepare(solve.q, solve.dq, solve.r_q, solve.r_dq, solve.now, solve.reference_changed)
    problem = controller.problem
    plan_w = solve.plan * prepared.gain  # the problem's variables are in the model's input units w = ĝ⊙u
    v = problem.to_v(plan_w)
    evaluation = problem.evaluate(v)
    # 2. the recorded cost
    rel = abs(evaluation.cost - solve.cost) / max(abs(solve.cost), 1e-12)
    report.max_cost_rel_diff = max(report.max_cost_rel_diff, rel)
    if not rel <= COST_RTOL:
        differ("cost", "J(recorded plan)", solve.cost, evaluation.cost)
    # 3. the solver's part
    lo, hi = problem.u_center - problem.u_half, problem.u_center + problem.u_half
    slack = 1e-9 * np.maximum(1.0, np.abs(hi))
    if np.any(plan_w < lo - slack) or np.any(plan_w > hi + slack):
        differ("bounds", "plan", f"within [{lo.min():g}, {hi.max():g}]", float(np.max(np.abs(plan_w))))
    if solve.fallback is None:
        if evaluation.max_violation > cfg.constraint_tol + 1e-9:
            differ("constraint", "max_violation", f"<= {cfg.constraint_tol:g}", evaluation.max_violation)
        start = problem.evaluate(prepared.v0)
        if start.max_violation <= cfg.constraint_tol:
            report.warm_starts_compared += 1
            if evaluation.cost > start.cost + COST_RTOL * max(abs(start.cost), 1e-12):
                differ("warm_start", "J(plan) <= J(warm start)", start.cost, evaluation.cost)
    # 4. the command, the fallback and the memory the solve leaves
    result = controller.finish(prepared, SolverResult(None if solve.fallback else v, evaluation.cost,
                                                      evaluation.max_violation, 0, solve.status or "replayed"))
    report.solves_compared += 1
    _compare_command(result.u, solve, report, t)
    if (result.fallback or None) != solve.fallback:
        differ("fallback", "fallback", solve.fallback, result.fallback)
    if following is not None and following.memory.last_now is not None:  # None: the node reset the controller
        for name, worst, mismatch in _memory_differences(following.memory, controller.snapshot()):
            report.max_memory_rel_diff = max(report.max_memory_rel_diff, worst)
            if mismatch is not None:
                differ("memory", name, *mismatch)


def _resolve(controller: Any, solve: RecordedSolve, report: ControllerReplayReport, t0: float) -> None:
    from reach_nnmpc.mpc.solvers import make_solver

    cfg = controller.config
    if solve.status == "max_time" and cfg.solver != "cobyla":
        report.solves_skipped += 1  # cut by the wall clock: its iteration count is not an input we can set
        return
    budget = replace(cfg, max_solve_ms=1e9, max_evals=solve.evals if solve.evals > 0 else cfg.max_evals)
    controller.solver = make_solver(budget)
    controller.restore(solve.memory)
    result = controller.solve(solve.q, solve.dq, solve.r_q, solve.r_dq, now=solve.now,
                              reference_changed=solve.reference_changed)
    report.solves_compared += 1
    _compare_command(result.u, solve, report, solve.now - t0)


def _compare_command(u: np.ndarray, solve: RecordedSolve, report: ControllerReplayReport, t: float) -> None:
    diff = np.abs(u - solve.command)
    report.max_command_diff = max(report.max_command_diff, float(diff.max()))
    for j in np.flatnonzero(~(diff <= COMMAND_ATOL)):
        report.differences.append(Difference("command", solve.index, t, f"u[{j}]", float(solve.command[j]),
                                             float(u[j])))
    if solve.published is None:
        report.differences.append(Difference("published", solve.index, t, "command message", "published",
                                             "not in the bag"))
    elif not np.array_equal(solve.published, solve.command):
        report.differences.append(Difference("published", solve.index, t, "command message",
                                             solve.command.tolist(), solve.published.tolist()))


def _memory_differences(expected: Any, got: Any) -> list[tuple[str, float, tuple[Any, Any] | None]]:
    """Per memory field: (name, worst relative error, (expected, got) where it is beyond tolerance, else None)."""
    want, have = expected.as_dict(), got.as_dict()
    pairs = [(f"adaptation.{key}", value, have[name].get(key)) for name in want if name == "adaptation"
             for key, value in want[name].items()]
    pairs += [(name, want[name], have[name]) for name in want if name != "adaptation"]
    return [(name, *_field_difference(a, b)) for name, a, b in pairs]


def _field_difference(a: Any, b: Any) -> tuple[float, tuple[Any, Any] | None]:
    if a is None or b is None:
        return (0.0, None) if a is None and b is None else (float("inf"), (a, b))
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if x.shape != y.shape:
        return float("inf"), (f"shape {x.shape}", f"shape {y.shape}")
    if x.size == 0:
        return 0.0, None
    err = np.abs(y - x)
    worst = float(np.max(err / np.maximum(np.abs(x), MEMORY_ATOL / MEMORY_RTOL)))
    if np.all(err <= MEMORY_ATOL + MEMORY_RTOL * np.abs(x)):
        return worst, None
    k = int(np.argmax(err - MEMORY_RTOL * np.abs(x)))
    return worst, (float(x.flat[k]), float(y.flat[k]))
