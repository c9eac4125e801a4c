"""The solver benchmark (``reach-nnmpc bench mpc``): the NNMPC solvers on the problems of a simulated closed loop.

``record_states(model, steps)``, then ``bench_solvers(model, names, recorded)`` (every solver on the same problems,
one reference cost per problem), ``plot(results, png)``.

1. Record states: the MuJoCo arm (the paper's two payload cases, wrench then weights, ``steps`` periods in
   total) is driven by the NNMPC with a tightly converged, untimed SLSQP through the ROS loop's one-period command
   delay, and every period's problem is kept as the controller posed it (the state after the delay step, the
   committed command, the continued integral, the model correction, the weights) — towards the step of each case,
   or (``--shaped``) along the shaped move the controller tracks by default (mpc/reference_shaping.py).
2. Per solver, the recorded problems are solved in order with that solver's own warm start (its previous solution
   shifted, as in the controller, through the controller's warm-start candidates) and its default budget; the
   solve (warm-start choice included) is timed (wall clock).
3. The converged reference solve, ``reference``: tightly converged SLSQP polishes (ftol 1e-10, no budget) from zero
   torque and from the recorded plan, timed like a solver. Its row shows what converging costs.
4. Per solver and problem a reference cost J*: the best feasible cost of SLSQP polishes (ftol 1e-10, untimed)
   started from the solver's answer, from its warm start, from zero torque and from the recorded plan, and of the
   answer itself. Cost gap = (J − J*)/J* (fractions): how far the solve is from converged, in the basin it is in.
   ``best_gap_*``: the same against the best cost any row found for the problem (every solver's J* and the
   reference) — the share of a different local minimum (the network makes the problem non-convex). A solve
   without a feasible point is a fallback (counted; its gap is left out).

Output per row: a dict with the keys ``solver, solve_ms_p50, solve_ms_p95, solve_ms_p99, solve_ms_max, nfev_p50,
cost_gap_p50, cost_gap_p95, cost_gap_max, best_gap_p95, fallbacks`` (plus the budget; ``_solve_ms`` and ``_gaps``,
every solve time and gap, feed ``plot``: the solve-time and cost-gap distributions side by side).
Figures are from whatever machine runs it; on the shared 2-core development machines they are pessimistic.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from reach_nnmpc.mpc.cases import PAPER_CASES

SOLVER_NAMES = ("cobyla", "slsqp", "sqp")
CASES: tuple[tuple[str, tuple[float, ...], tuple[float, ...]], ...] = tuple(
    (payload, *PAPER_CASES[payload]) for payload in ("wrench", "weights"))


@dataclass
class Recorded:
    x0: np.ndarray
    r_q: np.ndarray
    u_prev: np.ndarray
    integral: np.ndarray
    weights: Any
    plan: np.ndarray
    bias: np.ndarray
    disturbance: np.ndarray
    u_center: np.ndarray
    u_half: np.ndarray
    r_dq: np.ndarray
    target: np.ndarray
    """the case's constant reference (a new one = a new case: no warm start across it)"""
    damping: np.ndarray
    """β̂, the estimated damping the problem was posed with"""

    def pose(self, problem: Any) -> None:
        """Set ``problem`` (an ``MPCProblem``) to this recorded problem."""
        problem.u_center, problem.u_half = self.u_center, self.u_half
        problem.set_state(self.x0, self.r_q, self.r_dq, self.u_prev, self.integral, self.weights, self.bias,
                          disturbance=self.disturbance, damping=self.damping)


def record_states(model: Any, steps: int, shaped: bool = False) -> list[Recorded]:
    """Closed-loop problems along the paper's two cases, driven by a converged untimed SLSQP NNMPC, towards the
    step reference (the problems this benchmark has always posed) or, ``shaped``, the shaped move the controller
    tracks by default (mpc/reference_shaping.py; a close tracking makes J* small, so relative gaps grow)."""
    from reach_nnmpc.loop.closed_loop import MPCPolicy, mujoco_plant, run_closed_loop
    from reach_nnmpc.mpc.config import MPCConfig
    from reach_nnmpc.mpc.controller import NNMPC

    out: list[Recorded] = []
    per_case = max(1, steps // len(CASES))
    for payload, start, target in CASES:
        ctl = NNMPC(model, MPCConfig(solver="slsqp", max_solve_ms=5000.0, slsqp_maxiter=200,
                                     reference_shaping=shaped))

        class _Recorder(MPCPolicy):
            def __call__(self, t: float, q: np.ndarray, dq: np.ndarray, r: np.ndarray) -> Any:
                result = super().__call__(t, q, dq, r)
                res = self.controller.last_result
                problem = self.controller.problem  # the problem as solved: after the delay steps
                assert res is not None and res.weights is not None
                gain = 1.0 if res.disturbance_gain is None else res.disturbance_gain
                # the plan in the problem's units (w = ĝ⊙u, controller.py)
                # the reference as posed over the horizon (the shaped move's rows, or the step)
                out.append(Recorded(problem.x0.copy(), problem.r_q.copy(), problem.u_prev.copy(),
                                    problem.integral.copy(), problem.weights, res.plan * gain, problem.bias.copy(),
                                    problem.disturbance.copy(), problem.u_center.copy(), problem.u_half.copy(),
                                    problem.r_dq.copy(), r.copy(), problem.damping.copy()))
                return result

        run_closed_loop(mujoco_plant(payload, start), _Recorder(ctl), target, (per_case - 1) * 0.05)
    return out


@dataclass
class SolverRun:
    """One solver along the recorded problems: per problem the answer (None: fallback), its cost, time, rollouts."""

    name: str
    v: list[np.ndarray | None]
    cost: list[float]
    ms: list[float]
    nfev: list[int]
    config: Any
    starts: list[np.ndarray] = field(default_factory=list)
    j_star: list[float] = field(default_factory=list)


def solve_along(model: Any, name: str, recorded: list[Recorded]) -> SolverRun:
    """The recorded problems in order with solver ``name``'s defaults and the controller's warm start."""
    from reach_nnmpc.mpc.config import MPCConfig
    from reach_nnmpc.mpc.controller import NNMPC
    from reach_nnmpc.mpc.solvers import make_solver
    from reach_nnmpc.mpc.warm_start import best_start

    cfg = MPCConfig(solver=name)
    ctl = NNMPC(model, cfg)  # for its problem and warm-start logic
    solver = make_solver(cfg)
    problem = ctl.problem
    if recorded:
        # one untimed solve first: the first call pays one-time costs (compiled kernels' dispatch, the solver
        # library's set-up) that would otherwise cut it at the wall-time budget, and every later warm start
        # follows from where that cut left it (COBYLA's gaps then moved between runs, 1.3–6.4 % p95)
        recorded[0].pose(problem)
        solver.solve(problem, problem.to_v(np.tile(recorded[0].u_prev, (cfg.horizon, 1))))
    run = SolverRun(name, [], [], [], [], cfg)
    prev_plan: np.ndarray | None = None
    prev_case_ref: np.ndarray | None = None
    for rec in recorded:
        if prev_case_ref is not None and np.any(np.abs(rec.target - prev_case_ref) > 1e-9):
            prev_plan = None  # a new case: no warm start across it
        prev_case_ref = rec.target
        rec.pose(problem)
        start = time.perf_counter()
        shifted = (np.vstack([prev_plan[1:], prev_plan[-1:]]) if prev_plan is not None
                   else np.tile(rec.u_prev, (cfg.horizon, 1)))
        v0 = problem.to_v(shifted)
        if cfg.warm_start_candidates:
            v0 = best_start(problem, v0, rec.u_prev, cfg.constraint_tol)
        result = solver.solve(problem, v0)
        run.ms.append((time.perf_counter() - start) * 1000.0)
        run.starts.append(v0)
        run.nfev.append(result.nfev)
        run.v.append(result.v)
        run.cost.append(result.cost if result.v is not None else float("inf"))
        prev_plan = shifted if result.v is None else problem.to_u(result.v)
    return run


def reference_along(model: Any, recorded: list[Recorded], runs: list[SolverRun]) -> tuple[SolverRun, list[float]]:
    """The converged reference solve timed like a solver; every run's J* (``run.j_star``); the best cost any row
    found per problem (see the module docstring)."""
    from reach_nnmpc.mpc.config import MPCConfig
    from reach_nnmpc.mpc.problem import MPCProblem
    from reach_nnmpc.mpc.solvers import reference_solve

    cfg = MPCConfig()
    problem = MPCProblem(model, cfg)
    reference = SolverRun("reference", [], [], [], [], cfg)
    best: list[float] = []
    for i, rec in enumerate(recorded):
        rec.pose(problem)
        zero, plan = problem.to_v(np.zeros((cfg.horizon, cfg.n_joints))), problem.to_v(rec.plan)
        problem.nfev = 0
        start = time.perf_counter()
        ref = reference_solve(problem, [zero, plan])
        reference.ms.append((time.perf_counter() - start) * 1000.0)
        reference.nfev.append(problem.nfev)
        reference.v.append(ref.v)
        reference.cost.append(ref.cost)
        reference.j_star.append(ref.cost)
        for run in runs:
            v = run.v[i]
            polish = reference_solve(problem, [*([] if v is None else [v]), run.starts[i], zero, plan])
            run.j_star.append(min(polish.cost, run.cost[i]))
        best.append(min([ref.cost, *(run.j_star[i] for run in runs)]))
    return reference, best


def summarise(run: SolverRun, best: list[float]) -> dict[str, Any]:
    def gaps_to(reference: list[float]) -> list[float]:
        return [(c - j) / max(j, 1e-12) for c, j in zip(run.cost, reference, strict=True) if np.isfinite(c)]

    gaps = gaps_to(run.j_star)
    gap = np.asarray(gaps) if gaps else np.asarray([np.nan])
    best_gap = np.asarray(gaps_to(best) or [np.nan])
    t = np.asarray(run.ms)
    cfg = run.config
    return {
        "solver": run.name, "steps": len(run.ms),
        "solve_ms_p50": float(np.percentile(t, 50)), "solve_ms_p95": float(np.percentile(t, 95)),
        "solve_ms_p99": float(np.percentile(t, 99)), "solve_ms_max": float(t.max()),
        "nfev_p50": float(np.median(run.nfev)), "cost_gap_p50": float(np.percentile(gap, 50)),
        "cost_gap_p95": float(np.percentile(gap, 95)), "cost_gap_max": float(np.max(gap)),
        "best_gap_p50": float(np.percentile(best_gap, 50)), "best_gap_p95": float(np.percentile(best_gap, 95)),
        "fallbacks": sum(1 for v in run.v if v is None), "max_solve_ms": cfg.max_solve_ms,
        "blocks": list(cfg.block_lengths), "_solve_ms": run.ms, "_gaps": gaps,
        **_budget(run.name, cfg),
    }


def _budget(name: str, cfg: Any) -> dict[str, Any]:
    if name == "cobyla":
        return {"max_evals": cfg.max_evals, "rhobeg": cfg.rhobeg, "xtol": cfg.xtol, "scaling": cfg.cobyla_scaling}
    if name == "slsqp":
        return {"maxiter": cfg.slsqp_maxiter, "ftol": cfg.slsqp_ftol}
    if name == "sqp":
        return {"maxiter": cfg.sqp_maxiter, "xtol": cfg.sqp_xtol, "ftol": cfg.sqp_ftol}
    return {"ftol": 1e-10, "starts": 2}


def bench_solvers(model: Any, names: list[str], recorded: list[Recorded],
                  progress: Any = None) -> list[dict[str, Any]]:
    """Every solver in ``names`` on the same recorded problems, then the reference row (the last)."""
    runs = []
    for name in names:
        if progress is not None:
            progress(f"solving with {name} ...")
        runs.append(solve_along(model, name, recorded))
    if progress is not None:
        progress("converged reference solves, J* ...")
    reference, best = reference_along(model, recorded, runs)
    return [summarise(run, best) for run in [*runs, reference]]


def plot(results: list[dict[str, Any]], path: str) -> None:
    """Solve-time histogram and cost-gap distribution (empirical CDF, log scale) per solver, side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_g) = plt.subplots(1, 2, figsize=(12, 4.5))
    timed = [r for r in results if r["solver"] != "reference"]
    top = max(max(r["_solve_ms"]) for r in timed)
    bins = [float(b) for b in np.linspace(0, max(top, 1.0) * 1.05, 60)]
    for r in timed:
        ax_t.hist(r["_solve_ms"], bins=bins, alpha=0.55,
                  label=f"{r['solver']}: p50 {r['solve_ms_p50']:.1f}, p99 {r['solve_ms_p99']:.1f} ms")
    ax_t.axvline(50.0, color="r", ls=":", lw=1, label="50 ms period")
    ax_t.set_xlabel("solve time per period [ms] (wall clock, warm-start choice included)")
    ax_t.set_ylabel("periods")
    ax_t.set_title("solve time along the closed loop")
    ax_t.legend(fontsize=8)
    floor = 1e-8
    for r in timed:
        g = np.sort(np.maximum(np.asarray(r["_gaps"], dtype=float), floor))
        if g.size:
            ax_g.step(g, np.arange(1, g.size + 1) / g.size, where="post",
                      label=f"{r['solver']}: p50 {r['cost_gap_p50']:.1e}, p95 {r['cost_gap_p95']:.1e}")
    for level, style in ((0.01, "--"), (0.02, ":")):
        ax_g.axvline(level, color="k", ls=style, lw=1, label=f"{level:.0%} gap")
    ax_g.set_xscale("log")
    ax_g.set_xlabel(f"cost gap (J − J*)/J*, J* the converged polish (values below {floor:g} drawn at it)")
    ax_g.set_ylabel("fraction of periods ≤ gap")
    ax_g.set_title("cost gap")
    ax_g.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
