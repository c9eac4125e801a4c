"""The solver benchmark (``reach-nnmpc bench mpc``): the NNMPC solvers on the problems of a simulated closed loop.

``record_states(model, steps)`` then ``bench_solver(model, name, recorded)`` per solver; ``plot(results, png)``.

1. Record states: the MuJoCo arm (the paper's two payload cases, wrench then weights, ``steps`` periods in
   total) is driven by the NNMPC with a tightly converged, untimed SLSQP through the ROS loop's one-period command
   delay, and every period's problem is kept as the controller posed it (the state after the delay step, the
   committed command, the continued integral, the model correction, the weights).
2. Per solver, the recorded problems are solved in order with that solver's own warm start (its previous solution
   shifted, as in the controller) and its default budget; the solve is timed (wall clock).
3. For each problem a reference cost J* comes from SLSQP polishes (ftol 1e-10, untimed) started from the solver's
   answer, from its warm start, from zero torque and from the recorded plan; J* is the best feasible cost found
   (including the solver's own). Cost gap = (J − J*)/J* (fractions). A solve without a feasible point is a
   fallback (counted; its gap is left out).

Output per solver (``bench_solver``): a dict with the keys ``solver, solve_ms_p50, solve_ms_p95, solve_ms_p99,
solve_ms_max, nfev_p50, cost_gap_p50, cost_gap_p95, fallbacks`` (plus a few more; ``_solve_ms``, every solve time,
feeds ``plot``, the PNG of the solve-time distribution).
Figures are from whatever machine runs it; on the shared 2-core development machines they are pessimistic.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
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


def record_states(model: Any, steps: int) -> list[Recorded]:
    """Closed-loop problems along the paper's two cases, driven by a converged untimed SLSQP NNMPC."""
    from reach_nnmpc.loop.closed_loop import MPCPolicy, mujoco_plant, run_closed_loop
    from reach_nnmpc.mpc.config import MPCConfig
    from reach_nnmpc.mpc.controller import NNMPC

    out: list[Recorded] = []
    per_case = max(1, steps // len(CASES))
    for payload, start, target in CASES:
        ctl = NNMPC(model, MPCConfig(solver="slsqp", max_solve_ms=5000.0, slsqp_maxiter=200))

        class _Recorder(MPCPolicy):
            def __call__(self, t: float, q: np.ndarray, dq: np.ndarray, r: np.ndarray) -> Any:
                result = super().__call__(t, q, dq, r)
                res = self.controller.last_result
                problem = self.controller.problem  # the problem as solved: after the delay steps
                assert res is not None and res.weights is not None
                out.append(Recorded(problem.x0.copy(), r.copy(), problem.u_prev.copy(), problem.integral.copy(),
                                    res.weights, res.plan.copy(), problem.bias.copy()))
                return result

        run_closed_loop(mujoco_plant(payload, start), _Recorder(ctl), target, (per_case - 1) * 0.05)
    return out


def bench_solver(model: Any, name: str, recorded: list[Recorded]) -> dict[str, Any]:
    from reach_nnmpc.mpc.config import MPCConfig
    from reach_nnmpc.mpc.controller import NNMPC
    from reach_nnmpc.mpc.solvers import make_solver, reference_solve

    cfg = MPCConfig(solver=name)
    ctl = NNMPC(model, cfg)  # for its problem and warm-start logic
    solver = make_solver(cfg)
    problem = ctl.problem
    ms: list[float] = []
    nfev: list[int] = []
    gaps: list[float] = []
    fallbacks = 0
    prev_plan: np.ndarray | None = None
    prev_case_ref: np.ndarray | None = None
    for rec in recorded:
        if prev_case_ref is not None and np.any(np.abs(rec.r_q - prev_case_ref) > 1e-9):
            prev_plan = None  # a new case: no warm start across it
        prev_case_ref = rec.r_q
        problem.set_state(rec.x0, rec.r_q, None, rec.u_prev, rec.integral, rec.weights, rec.bias)
        ctl.last_u = rec.u_prev
        start = time.perf_counter()
        shifted = (np.vstack([prev_plan[1:], prev_plan[-1:]]) if prev_plan is not None
                   else np.tile(rec.u_prev, (cfg.horizon, 1)))
        v0 = problem.to_v(shifted)
        if cfg.warm_start_candidates:
            v0 = ctl.best_start(problem, v0)
        result = solver.solve(problem, v0)
        ms.append((time.perf_counter() - start) * 1000.0)
        nfev.append(result.nfev)
        if result.v is None:
            fallbacks += 1
            prev_plan = shifted
            continue
        prev_plan = problem.to_u(result.v)
        starts = [result.v, v0, problem.to_v(np.zeros((cfg.horizon, cfg.n_joints))), problem.to_v(rec.plan)]
        ref = reference_solve(problem, starts)
        j_star = min(ref.cost, result.cost)
        gaps.append((result.cost - j_star) / max(j_star, 1e-12))
    gap = np.asarray(gaps) if gaps else np.asarray([np.nan])
    t = np.asarray(ms)
    return {
        "solver": name, "steps": len(recorded),
        "solve_ms_p50": float(np.percentile(t, 50)), "solve_ms_p95": float(np.percentile(t, 95)),
        "solve_ms_p99": float(np.percentile(t, 99)), "solve_ms_max": float(t.max()),
        "nfev_p50": float(np.median(nfev)), "cost_gap_p50": float(np.percentile(gap, 50)),
        "cost_gap_p95": float(np.percentile(gap, 95)), "cost_gap_max": float(np.max(gap)),
        "fallbacks": fallbacks, "max_evals": cfg.max_evals, "max_solve_ms": cfg.max_solve_ms,
        "blocks": list(cfg.block_lengths), "_solve_ms": ms,
    }


def plot(results: list[dict[str, Any]], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    top = max(max(r["_solve_ms"]) for r in results)
    bins = [float(b) for b in np.linspace(0, max(top, 1.0) * 1.05, 50)]
    for r in results:
        ax.hist(r["_solve_ms"], bins=bins, alpha=0.6,
                label=f"{r['solver']}: p50 {r['solve_ms_p50']:.1f}, p99 {r['solve_ms_p99']:.1f} ms")
    ax.axvline(25.0, color="k", ls="--", lw=1, label="25 ms (p99 target)")
    ax.axvline(50.0, color="r", ls=":", lw=1, label="50 ms period")
    ax.set_xlabel("solve time per period [ms]")
    ax.set_ylabel("periods")
    ax.set_title("NNMPC solve time along the closed loop")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
