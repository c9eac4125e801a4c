"""The randomised control benchmark (docs/benchmarks.md): drawn cases × controllers in the tier-2 closed loop.

Each (case, controller) pair runs on a freshly built plant (``MujocoArm`` with the case's plant, payload, mount,
sensor-noise seed and base motion, at rest at the start pose) and a freshly built controller, in ``run_closed_loop``
with the ROS loop's timing for the controller's configuration (``closed_loop.loop_latency``: by default the driver's
``command_sync: immediate``, the command applied half a period after its state; the PID runs with the timing of its
spec's configuration, the same driver mode). Nothing is carried between runs, so results do not depend on the order
of the runs or on how many worker processes share them (``workers``; each worker loads the model once). The NNMPC's
wall-clock cut-off is lifted (``max_solve_ms`` = ``UNTIMED_SOLVE_MS``) so that its evaluation budget binds, as it
does in the ROS loop on an unloaded machine, and a busy machine cannot change a result; solve times are still
measured and reported.

Per run (:func:`case_metrics`), with e_j = r_j − q_j and the 2 % band of ``metrics.step_metrics``:

- ``success``: every joint inside its band by ``SUCCESS_TIME_S`` and staying there to the end;
- ``stall``: some joint's mean error over the last ``STALL_WINDOW_S`` exceeds ``STALL_ERROR_RAD`` in magnitude;
- ``settle_s``: the slowest joint's settling time (None: some joint never settles); ``overshoot_pct``: the largest
  joint overshoot; ``iae``: Σ_j ∫|e_j| dt [rad·s]; ``at_bound_fraction``: share of periods with some joint's command
  at its torque bound; ``limit_violation``: how far a measured position left the joint limits [rad];
  ``fallbacks``; solve-time percentiles.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from reach_nnmpc.loop.bench_cases import BenchCase
from reach_nnmpc.loop.closed_loop import ClosedLoopResult, MPCPolicy, PIDPolicy, Policy, loop_latency, run_closed_loop
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.pid import JointPID, PIDGains

if TYPE_CHECKING:
    from reach_nnmpc.sim.params import ArmParams

SUCCESS_TIME_S = 3.0
STALL_WINDOW_S = 1.0
STALL_ERROR_RAD = 0.02
DURATION_S = 5.0
UNTIMED_SOLVE_MS = 1000.0
AT_BOUND_TOLERANCE = 1e-3  # N·m


@dataclass(frozen=True)
class ControllerSpec:
    """A controller the benchmark builds afresh for every run (picklable: it crosses to the workers).

    ``kind`` ``"nnmpc"`` uses ``config`` (its ``max_solve_ms`` is lifted, see the module docstring) and the model at
    ``model_path`` ("" = the packaged default model of the case's mount, as an installed arm would use the model
    trained on its own mount); ``"pid"`` uses ``pid_gains`` (default: ``PIDGains.default(config)``)
    and, with ``gravity_feedforward``, the unloaded nominal arm's static torque on the case's mount. ``factory``
    (a module-level function ``(spec, model) -> Policy``) replaces both for other controllers."""

    name: str
    kind: Literal["nnmpc", "pid", "custom"] = "nnmpc"
    config: MPCConfig = field(default_factory=MPCConfig)
    model_path: str = ""
    pid_gains: PIDGains | None = None
    gravity_feedforward: bool = False
    adaptation: bool = False
    factory: Callable[[ControllerSpec, Any, BenchCase], Policy] | None = None

    def build(self, model: Any, case: BenchCase) -> Policy:
        if self.factory is not None:
            return self.factory(self, model, case)
        if self.kind == "pid":
            gains = self.pid_gains if self.pid_gains is not None else PIDGains.default(self.config)
            gravity = None
            if self.gravity_feedforward:
                from reach_nnmpc.loop.closed_loop import unloaded_gravity

                gravity = unloaded_gravity(case.mount)
            return PIDPolicy(JointPID(gains, gravity), self.config.dt, name=self.name)
        from reach_nnmpc.mpc.adaptation import WeightAdaptation
        from reach_nnmpc.mpc.controller import NNMPC

        config = replace(self.config, max_solve_ms=max(self.config.max_solve_ms, UNTIMED_SOLVE_MS))
        return MPCPolicy(NNMPC(model, config, WeightAdaptation() if self.adaptation else None), name=self.name)


def case_metrics(res: ClosedLoopResult, u_min: Sequence[float], u_max: Sequence[float]) -> dict[str, Any]:
    """The per-run figures of the module docstring (JSON-ready)."""
    settle = res.metrics.settling_time_s
    slowest = res.metrics.max_settling_time()
    t = res.t - res.t[0]
    tail = t >= t[-1] - STALL_WINDOW_S
    err = res.r[None, :] - res.q
    tail_error = np.abs(err[tail].mean(axis=0))
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    lo, hi = np.asarray(u_min), np.asarray(u_max)
    at_bound = (res.u >= hi - AT_BOUND_TOLERANCE) | (res.u <= lo + AT_BOUND_TOLERANCE)
    solve = np.asarray(res.solve_ms)
    return {
        "success": bool(slowest is not None and slowest <= SUCCESS_TIME_S + 1e-9),
        "stall": bool(np.any(tail_error > STALL_ERROR_RAD)),
        "settle_s": slowest,
        "settle_per_joint_s": list(settle),
        "overshoot_pct": float(max(res.metrics.overshoot_pct)),
        "overshoot_per_joint_pct": list(res.metrics.overshoot_pct),
        "iae": float(np.abs(err).sum() * dt),
        "tail_error_rad": tail_error.tolist(),
        "final_error_rad": err[-1].tolist(),
        "at_bound_fraction": float(np.mean(np.any(at_bound, axis=1))) if res.u.size else 0.0,
        "at_bound_per_joint": np.mean(at_bound, axis=0).tolist() if res.u.size else [],
        "limit_violation": float(res.limit_violation),
        "fallbacks": int(res.fallback_count),
        "solve_ms_p50": float(np.percentile(solve, 50)), "solve_ms_p99": float(np.percentile(solve, 99)),
        "solve_ms_max": float(solve.max()),
    }


def case_plant(case: BenchCase, params: ArmParams | None = None) -> Any:
    """The case's simulated arm (its plant, or ``params``; payload, sensor noise, base motion) at rest at the start."""
    from reach_nnmpc.sim.mujoco_arm import MujocoArm

    arm = MujocoArm(case.params() if params is None else params, case.payload, seed=case.noise_seed,
                    base_motion=case.base_motion)
    arm.set_joint_positions(case.start)
    return arm


_MODELS: dict[str, Any] = {}


def _model(path: str, mount: str) -> Any:
    """The model at ``path``, or ("") the packaged default of ``mount``; loaded once per process."""
    from reach_nnmpc.model.modelfile import load_model, packaged_model_path

    resolved = str(path or packaged_model_path(mount))
    if resolved not in _MODELS:
        _MODELS[resolved] = load_model(resolved).fast
    return _MODELS[resolved]


def build_policy(case: BenchCase, spec: ControllerSpec) -> Policy:
    """The controller ``spec`` describes, built for ``case`` (with the model it needs)."""
    model = _model(spec.model_path, case.mount) if spec.kind == "nnmpc" or spec.factory is not None else None
    return spec.build(model, case)


def run_case(case: BenchCase, policy: Policy, config: MPCConfig, duration: float = DURATION_S,
             params: ArmParams | None = None) -> ClosedLoopResult:
    """``policy`` on ``case``'s plant (or on ``params`` instead of the case's, e.g. one parameter changed), from its
    start towards its target, with the ROS loop's timing for the driver mode ``config`` compensates (every
    controller of a benchmark runs in the mode of its spec's configuration)."""
    return run_closed_loop(case_plant(case, params), policy, case.target, duration, dt=config.dt,
                           latency=loop_latency(config))


def run_one(case: BenchCase, spec: ControllerSpec, duration: float = DURATION_S) -> tuple[dict[str, Any], list[float]]:
    """One run: (the per-run figures, every period's solve time [ms])."""
    res = run_case(case, build_policy(case, spec), spec.config, duration)
    return case_metrics(res, spec.config.u_min, spec.config.u_max), [float(v) for v in res.solve_ms]


Task = tuple[BenchCase, ControllerSpec, float]


def run_task(task: Task) -> tuple[int, str, dict[str, Any], list[float]]:
    case, spec, duration = task
    metrics, solve = run_one(case, spec, duration)
    return case.index, spec.name, metrics, solve


def worker_init() -> None:
    # one thread per worker: the cores are shared with the other workers
    for key in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ[key] = "1"


def run_tasks(cases: Sequence[BenchCase], specs: Sequence[ControllerSpec], duration: float = DURATION_S,
              workers: int = 1) -> Iterator[tuple[int, str, dict[str, Any], list[float]]]:
    """Every (case, controller) run, yielded as it finishes (in any order with workers > 1)."""
    tasks: list[Task] = [(case, spec, duration) for case in cases for spec in specs]
    if workers <= 1:
        for task in tasks:
            yield run_task(task)
        return
    context = multiprocessing.get_context("spawn")  # no state inherited from the parent process
    with context.Pool(workers, initializer=worker_init) as pool:
        yield from pool.imap_unordered(run_task, tasks, chunksize=1)
