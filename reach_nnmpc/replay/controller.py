"""Replay the NNMPC on a bag's recorded states and compare its commands with the recorded ones (no ROS).

``replay_controller(bag, model=...)`` feeds the recorded states and reference to ``NNMPC`` — see its docstring for
what is and is not recorded, and the tolerance (exact mode: ``report.COMMAND_ATOL``; reconstructed:
``RECONSTRUCTED_ATOL``).
"""

from __future__ import annotations

import bisect
import copy
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from reach_nnmpc.interfaces import (
    APPLIED_EFFORT_TOPIC,
    EFFORT_COMMANDS_TOPIC,
    JOINT_STATES_TOPIC,
    NNMPC_NODE_PARAMETERS,
    PREDICTED_TOPIC,
    REFERENCE_TOPIC,
    STATUS_TOPIC,
)
from reach_nnmpc.recording.reader import BagReader
from reach_nnmpc.replay.recorded import RecordedMessage, floats, key_values, read_messages
from reach_nnmpc.replay.report import COMMAND_ATOL, ControllerReplayReport, Difference

__all__ = ["MEMORY_KEYS", "RECONSTRUCTED_ATOL", "RECONSTRUCTED_OUTLIERS", "replay_controller"]


class _BudgetCobyla:
    """``make_solver`` of a config whose evaluation budget can be set per solve, with no wall-time budget."""

    def __init__(self, config: Any) -> None:
        self.config = replace(config, max_solve_ms=1e9)
        self.max_evals: int = config.max_evals
        self.name = config.solver

    def solve(self, problem: Any, v0: Any) -> Any:
        from reach_nnmpc.mpc.solvers import make_solver

        return make_solver(replace(self.config, max_evals=self.max_evals)).solve(problem, v0)


class _RecordedGain:
    """The adaptation of the replayed controller: the weights of each solve use the gain the node recorded for it
    (status ``adaptation_gain``, 3 decimals: the law's filter state is not recorded, and one period's update moves
    ln(gain) by up to dt·γ_up·z_cap = 0.15). The real law runs beside it on the same inputs (``law.gain`` is
    compared with the recorded gain in the report)."""

    def __init__(self, law: Any) -> None:
        self.law = law
        self.recorded: np.ndarray | None = None

    @property
    def gain(self) -> np.ndarray:
        return self.recorded if self.recorded is not None else np.ones(0)

    def reset(self) -> None:
        self.law.reset()

    def update(self, base: Any, obs: Any) -> Any:
        law_weights = self.law.update(base, obs)
        if self.recorded is None:
            return law_weights
        g = self.recorded
        return base.scaled(q1=g ** self.law.config.q1_exponent, p=g)


@dataclass
class _Solve:
    command: RecordedMessage
    status: dict[str, str]
    predicted: Any
    state: Any
    now: float


def _nearest_after(msgs: Sequence[RecordedMessage], t: int, within_ns: int) -> RecordedMessage | None:
    i = bisect.bisect_left([m.t for m in msgs], t)
    return msgs[i] if i < len(msgs) and msgs[i].t - t <= within_ns else None


def _stamp(msg: Any) -> tuple[int, int]:
    return int(msg.header.stamp.sec), int(msg.header.stamp.nanosec)


def _pick(msg: Any, values: Sequence[float], joints: Sequence[str]) -> np.ndarray:
    index = {name: i for i, name in enumerate(msg.name)}
    return np.asarray([float(values[index[j]]) for j in joints], dtype=float)


def _run_json(bag: Path) -> dict[str, Any]:
    for path in (bag / "run.json", bag.parent / "run.json"):
        if path.is_file():
            loaded = json.loads(path.read_text())
            return loaded if isinstance(loaded, dict) else {}
    return {}


def replay_controller(
    bag: str | Path,
    model: str | Path | None = None,
    *,
    reference: Sequence[float] | None = None,
    tolerance: float | None = None,
    config_overrides: Mapping[str, Any] | None = None,
    state_timeout: float = NNMPC_NODE_PARAMETERS["state_timeout"],
) -> ControllerReplayReport:
    """Feed the recorded states and reference to ``NNMPC`` and compare its commands with the recorded ones.

    What a solve depends on, and where it comes from:

    - the state [q, q̇]: the /joint_states message whose stamp the solve's /nnmpc_node/predicted carries (exact);
    - the configuration: joints, horizon and dt from /nnmpc_node/predicted, the solver and whether adaptation is on
      from /nnmpc_node/status; everything else (weights, bounds, max_evals, rhobeg, xtol) is NOT recorded by
      nnmpc_node: MPCConfig defaults plus ``config_overrides``. The wall-time budget is disabled;
    - the reference: ``reference``, else /nnmpc_node/reference if recorded, else ``run.json`` beside the bag (the
      demo's step; nnmpc_node takes it as a parameter and does not record it);
    - the evaluation budget actually used: a solve the recording shows stopped by the wall-time budget
      (``max_time``) is re-run with the evaluation count that reproduces the recorded ``nfev`` (rollouts: the
      objective evaluations plus 0–2 re-evaluations of the chosen point), tried in the order nfev−1, nfev−2, nfev;
    - the solver's memory between periods (previous command, warm-start plan, last one-step prediction): restored
      before every solve from the recorded previous command and /nnmpc_node/predicted (exact, float64) — so one
      solve's difference does not propagate;
    - the clock ``now`` of each solve (it sets the integral step Δt and the adaptation filter): not recorded;
      estimated as the command's publish time minus the recorded ``solve_ms`` (the node reads the clock just before
      solving and publishes just after). The integral and the adaptation state are carried by the replayed
      controller from these estimates;
    - solves before the capture began (the logger subscribes to the controller's topics only after they appear):
      counted from the driver's /driver_node/applied_effort; their integral and adaptation state are rebuilt by
      solving the states just before the first recorded solve.

    Mode ``exact`` (tolerance ``COMMAND_ATOL`` = 1e-6 N·m) when the status carries ``now`` and ``evals`` and either
    no solve is missing or the status also carries the controller's memory after each solve (``MEMORY_KEYS``:
    the integral, the torque offset and the model correction, full precision; restored before every solve, so
    from the second recorded solve on nothing is guessed for delay_steps ≤ 1, except the age of a fallback plan;
    adaptation off) — same model, same configuration,
    same inputs, the same compiled COBYLA on the same machine give the same floating point. The previous command
    without the torque offset is taken from the recorded plan (``~/predicted``), not recomputed as command −
    offset, which differs in the last bit. Otherwise ``reconstructed`` with a measured tolerance (see the report).
    """
    from reach_nnmpc.model.modelfile import load_model, packaged_model_path
    from reach_nnmpc.mpc.adaptation import WeightAdaptation
    from reach_nnmpc.mpc.config import MPCConfig
    from reach_nnmpc.mpc.controller import NNMPC

    bag = Path(bag)
    run = _run_json(bag)
    if model is None:
        model = run.get("model") or packaged_model_path()
        if not Path(model).exists() and (bag.parent / Path(str(model)).name).exists():
            model = bag.parent / Path(str(model)).name
    report = ControllerReplayReport(str(bag), str(model))
    reader = BagReader(bag)
    msgs = read_messages(reader, (EFFORT_COMMANDS_TOPIC, STATUS_TOPIC, PREDICTED_TOPIC, JOINT_STATES_TOPIC,
                                  REFERENCE_TOPIC, APPLIED_EFFORT_TOPIC))
    commands, statuses, predicted = msgs[EFFORT_COMMANDS_TOPIC], msgs[STATUS_TOPIC], msgs[PREDICTED_TOPIC]
    if not commands:
        raise ValueError(f"{bag}: no {EFFORT_COMMANDS_TOPIC} recorded")
    if not predicted:
        raise ValueError(f"{bag}: no {PREDICTED_TOPIC} recorded: the solved states cannot be identified")
    states_by_stamp = {_stamp(m.value): m for m in msgs[JOINT_STATES_TOPIC]}

    # configuration from the bag
    first = predicted[0].value
    joints = tuple(first.joint_names)
    status_values = [key_values(m.value.values) for m in statuses]
    # /nnmpc_node/predicted holds the measured state, the delay steps through the committed commands, then the
    # plan's rollout: delay_steps + horizon + 1 points (older bags: no delay, horizon + 1).
    delay_steps = int(status_values[0].get("delay_steps", "0")) if status_values else 0
    horizon = int(status_values[0]["horizon"]) if status_values and "horizon" in status_values[0] else \
        len(first.points) - 1 - delay_steps
    dt = first.points[1].time_from_start.sec + first.points[1].time_from_start.nanosec * 1e-9
    solver = status_values[0].get("solver", "cobyla") if status_values else "cobyla"
    adaptive = any("adaptation_gain" in v for v in status_values)
    overrides = dict(config_overrides or {})
    delay_fraction = float(status_values[0].get("delay_fraction", "0")) if status_values else 0.0
    cfg = MPCConfig(**{"joints": joints, "horizon": horizon, "dt": round(dt, 9), "solver": solver,
                       "delay_steps": delay_steps, "delay_fraction": delay_fraction, **overrides})
    report.config = {"joints": list(joints), "horizon": horizon, "dt": cfg.dt, "solver": solver,
                     "adaptation": adaptive, "max_evals": cfg.max_evals, **{k: str(v) for k, v in overrides.items()}}
    report.notes.append("nnmpc_node does not record its weights, bounds or budgets: MPCConfig defaults assumed "
                        f"(+ overrides {sorted(overrides)})" if overrides else
                        "nnmpc_node does not record its weights, bounds or budgets: MPCConfig defaults assumed")
    ref_msgs = msgs[REFERENCE_TOPIC]
    if reference is None and not ref_msgs:
        if "reference" not in run:
            raise ValueError(f"{bag}: the reference is not recorded (no {REFERENCE_TOPIC}, no run.json): pass it")
        reference = [float(v) for v in run["reference"]]
        report.notes.append(f"reference {reference} from run.json (not in the bag)")
    fast = load_model(model, expect_joints=joints, expect_dt=cfg.dt).fast

    # the recorded solves
    solves: list[_Solve] = []
    for cmd in commands:
        status_msg = _nearest_after(statuses, cmd.t, 40_000_000)
        pred_msg = _nearest_after(predicted, cmd.t, 40_000_000)
        if status_msg is None or pred_msg is None:
            report.notes.append(f"command at {cmd.t} has no status / predicted beside it: skipped")
            continue
        state = states_by_stamp.get(_stamp(pred_msg.value))
        if state is None:
            report.notes.append(f"the state of the solve at {cmd.t} is not in the bag: skipped")
            continue
        values = key_values(status_msg.value.values)
        now = float(values["now"]) if "now" in values else cmd.t / 1e9 - float(values.get("solve_ms", "0")) / 1e3
        solves.append(_Solve(cmd, values, pred_msg.value, state.value, now))
    report.solves_recorded = len(solves)
    if not solves:
        report.notes.append("no solve could be identified in the bag")
        return report
    applied_t = [m.t for m in msgs[APPLIED_EFFORT_TOPIC]]
    before = bisect.bisect_left(applied_t, solves[0].command.t) if applied_t else 0
    report.solves_unrecorded_before = before
    # exact: every input of every compared solve is recorded — the clock and evaluation count of each solve, and
    # either the whole run or (from the second recorded solve on) the controller memory the status carries
    timed = all("now" in s.status and "evals" in s.status for s in solves)
    memory = all(all(k in s.status for k in MEMORY_KEYS) for s in solves) and not adaptive
    exact = timed and (before == 0 or memory)
    report.mode = "exact" if exact else "reconstructed"
    report.tolerance = tolerance if tolerance is not None else (COMMAND_ATOL if exact else RECONSTRUCTED_ATOL)
    report.allowed_outliers = 0.0 if exact else RECONSTRUCTED_OUTLIERS
    if not exact:
        report.notes.append("the clock of each solve and its evaluation count are not recorded (status keys 'now' "
                            "and 'evals'): estimated; tolerance " + f"{report.tolerance:g} N·m (measured, see "
                            "RECONSTRUCTED_ATOL)")

    def reference_at(t: int) -> tuple[np.ndarray, np.ndarray | None]:
        if reference is not None:
            return np.asarray(reference, dtype=float), None
        i = bisect.bisect_right([m.t for m in ref_msgs], t) - 1
        if i < 0:
            raise ValueError(f"{bag}: no reference published before the solve at {t}")
        msg = ref_msgs[i].value
        vel = _pick(msg, msg.velocity, joints) if len(msg.velocity) else None
        return _pick(msg, msg.position, joints), vel

    controller = NNMPC(fast, cfg, _RecordedGain(WeightAdaptation()) if adaptive else None,  # type: ignore[arg-type]
                       solver=_BudgetCobyla(cfg))
    budget = cast_solver(controller)

    # solves before the capture: rebuild the integral and adaptation state from the states before the first one
    if before:
        first_state = solves[0].state
        stamps = sorted(states_by_stamp)
        k0 = stamps.index(_stamp(first_state))
        warm = [states_by_stamp[s] for s in stamps[max(0, k0 - before):k0]]
        latency = float(np.median([s.now - _state_time(s.state) for s in solves]))
        nfev = int(np.median([int(s.status.get("nfev", cfg.max_evals)) for s in solves]))
        for msg in warm:
            r_q, r_dq = reference_at(msg.t)
            budget.max_evals = max(1, nfev - 1)
            controller.solve(_pick(msg.value, msg.value.position, joints), _pick(msg.value, msg.value.velocity, joints),
                             r_q, r_dq, now=_state_time(msg.value) + latency)
        report.notes.append(f"{before} solve(s) before the capture: integral and adaptation rebuilt from the "
                            f"{len(warm)} states before the first recorded solve")

    diffs: list[np.ndarray] = []
    previous: _Solve | None = None
    t_first = solves[0].now
    for index, solve in enumerate(solves):
        q = _pick(solve.state, solve.state.position, joints)
        dq = _pick(solve.state, solve.state.velocity, joints)
        r_q, r_dq = reference_at(solve.command.t)
        if previous is not None and solve.now - previous.now > state_timeout:
            controller.reset()
        elif previous is not None or before:
            _restore_memory(controller, previous, msgs[APPLIED_EFFORT_TOPIC], solve)
        gain = _recorded_gain(solve.status)
        if isinstance(controller.adaptation, _RecordedGain):
            controller.adaptation.recorded = gain
        status = solve.status.get("status", "")
        nfev = int(solve.status.get("nfev", "0"))
        controller, result = _solve_as_recorded(controller, (q, dq, r_q, r_dq, solve.now), solve.status,
                                                cfg.max_evals, report)
        expected = np.asarray(floats(solve.command.value.data))
        diff = np.abs(result.u - expected)
        evals = cast_solver(controller).max_evals
        report.solves.append({"index": index, "status": status, "nfev": nfev, "replay_nfev": result.nfev,
                              "evals": evals, "max_diff": float(diff.max())})
        if index == 0 and before:
            report.notes.append("solve #0 follows unrecorded solves (its warm start is unknown): not compared, "
                                f"|u - recorded| max {float(diff.max()):.3g} N·m")
            previous = solve
            continue
        diffs.append(diff)
        report.solves_compared += 1
        for j, name in enumerate(joints):
            if not diff[j] <= report.tolerance:
                report.differences.append(Difference("command", index, solve.now - t_first, f"u[{name}]",
                                                     float(expected[j]), float(result.u[j])))
        if gain is not None and isinstance(controller.adaptation, _RecordedGain):
            law_gain = controller.adaptation.law.gain
            if law_gain.shape == gain.shape:
                report.max_gain_diff = max(report.max_gain_diff, float(np.max(np.abs(gain - law_gain))))
        previous = solve
    stacked = np.vstack(diffs)
    report.max_abs_diff = float(stacked.max())
    report.max_abs_diff_per_joint = [float(v) for v in stacked.max(axis=0)]
    report.p95_abs_diff = float(np.percentile(stacked.max(axis=1), 95))
    return report


def _solve_as_recorded(controller: Any, inputs: tuple[Any, Any, Any, Any, float], status: Mapping[str, str],
                       max_evals: int, report: ControllerReplayReport) -> tuple[Any, Any]:
    """Solve once with the evaluation budget the recorded solve had; returns (controller after, result).

    A solve the node's wall-time budget stopped (``max_time``) is re-run with each evaluation budget that
    reproduces the recorded rollout count ``nfev`` (= a few warm-start rollouts + the solver's evaluations + 0–2
    re-evaluations of the chosen point; nondecreasing in the budget); of those, the one whose cost matches the
    recorded cost (6 significant digits) is kept, so the command stays an independent check.
    """
    q, dq, r_q, r_dq, now = inputs
    trials: dict[int, tuple[Any, Any]] = {}

    def trial(k: int) -> tuple[Any, Any]:
        if k not in trials:
            c = copy.deepcopy(controller)
            cast_solver(c).max_evals = k
            trials[k] = (c, c.solve(q, dq, r_q, r_dq, now=now))
        return trials[k]

    if int(status.get("evals", "0")) > 0:  # 0: the solver raised before evaluating (the node fell back)
        return trial(int(status["evals"]))
    nfev = int(status.get("nfev", "0"))
    if status.get("status") != "max_time" or nfev <= 0:
        return trial(max_evals)
    report.budget_inferred += 1
    k = max(1, nfev - 4)
    for _ in range(6):
        got = trial(k)[1].nfev
        if got == nfev:
            break
        k = max(1, k + (nfev - got))
        if k in trials:
            break
    matching = {kk for kk, (_, res) in trials.items() if res.nfev == nfev}
    if not matching:
        report.budget_unmatched += 1
        return min(trials.values(), key=lambda item: abs(item[1].nfev - nfev))
    for step in (-1, 1):
        kk = min(matching) if step < 0 else max(matching)
        for _ in range(4):
            kk += step
            if kk < 1 or trial(kk)[1].nfev != nfev:
                break
            matching.add(kk)
    report.budget_ambiguous += int(len(matching) > 1)
    recorded_cost = float(status.get("cost", "nan"))
    if not math.isfinite(recorded_cost):
        return trials[min(matching)]
    return min((trials[kk] for kk in sorted(matching)), key=lambda item: abs(float(item[1].cost) - recorded_cost))


RECONSTRUCTED_ATOL = 0.02
"""N·m: per-command tolerance of a reconstructed replay. Measured on test/data (38–52 compared solves per bag):
median max|Δu| 1e-4, 5e-4 and 5e-5 N·m (unloaded, wrench, faults); 95, 87 and 100 % of the solves within
0.02 N·m. The residual comes from what is not recorded — the clock of each solve (Δt of the integral), the
adaptation gain beyond 3 decimals, the state of the solves before the logger subscribed — and is amplified, in
isolated solves, by COBYLA runs cut by the wall-time budget whose path flips on a 1e-5 change (0.03–1.5 N·m; the
next solve agrees again because the memory is restored from the recording). A 1 % change of the model's output
layer puts 71 % of the solves beyond it (test_mutation_changed_model_is_reported)."""
RECONSTRUCTED_OUTLIERS = 0.2
"""Fraction of solves allowed beyond RECONSTRUCTED_ATOL in a reconstructed replay (exact mode allows none)."""


def cast_solver(controller: Any) -> _BudgetCobyla:
    solver = controller.solver
    if not isinstance(solver, _BudgetCobyla):
        raise TypeError("the replayed controller must use the replay's solver")
    return solver


def _recorded_gain(status: Mapping[str, str]) -> np.ndarray | None:
    text = status.get("adaptation_gain")
    return None if not text else np.asarray([float(v) for v in text.split(",")], dtype=float)


def _state_time(state: Any) -> float:
    return float(state.header.stamp.sec) + float(state.header.stamp.nanosec) * 1e-9


MEMORY_KEYS = ("integral", "torque_offset", "bias")
"""nnmpc_node status keys with the controller's state after each solve (full precision)."""


def _restore_memory(controller: Any, previous: _Solve | None, applied: Sequence[RecordedMessage],
                    solve: _Solve) -> None:
    """Set the controller's memory of the previous period to what the recording shows the node had (through the
    public ``snapshot`` / ``restore``)."""
    if previous is None:  # the first recorded solve after unrecorded ones: the driver's last applied command
        i = bisect.bisect_left([m.t for m in applied], solve.command.t) - 1
        if i >= 0:
            controller.set_last_command(floats(applied[i].value.data))
        return
    memory = controller.snapshot()
    if all(k in previous.status for k in MEMORY_KEYS):
        memory.integral, memory.torque_offset, memory.bias = (
            np.asarray([float(v) for v in previous.status[k].split(",")], dtype=float) for k in MEMORY_KEYS)
    d = controller.config.delay_steps
    points = previous.predicted.points
    efforts = [floats(p.effort) for p in points if len(p.effort)]
    plan = np.asarray(efforts[d:d + controller.config.horizon], dtype=float)
    command = np.asarray(floats(previous.command.value.data), dtype=float)
    if plan.shape == (controller.config.horizon, controller.config.n_joints):
        memory.plan = plan
        # The command without the torque offset, as the node's controller held it: the plan's first step (the
        # recorded command minus the offset would differ in the last bit, and COBYLA amplifies that).
        memory.last_u = plan[0].copy()
    else:
        memory.last_u = command - memory.torque_offset
    if d:
        # committed before this solve: the previous solves' commands as sent (delay 1: the previous one)
        # (the replayed controller's own last command is replaced by the recorded one)
        memory.sent = np.vstack([memory.sent[:-1], command[None, :]])
    if len(points) > 1:
        memory.last_prediction = np.asarray(floats(points[1].positions) + floats(points[1].velocities))
    controller.restore(memory)
