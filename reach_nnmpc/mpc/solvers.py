"""Solvers for ``MPCProblem`` behind one interface: ``solve(problem, v0) -> SolverResult``.

- ``CobylaSolver``: NLopt's compiled LN_COBYLA (the paper's algorithm; scipy ≥ 1.16's COBYLA is pure Python and
  ~8× slower per evaluation, docs/benchmarks.md §Solvers). Scaled variables v ∈ [−1, 1] as native bounds, the joint
  limits as one vectorised inequality function, ``rhobeg`` via ``set_initial_step``, ``xtol_rel``/``xtol_abs``, an
  evaluation budget (``set_maxeval``) and a wall-time budget (``set_maxtime``).
- ``SlsqpSolver``: scipy SLSQP with the exact cost gradient and constraint Jacobian (forward sensitivities); the
  wall-time budget is enforced inside the objective.

Every solver tracks the best *feasible* point it evaluated (margins ≥ −constraint_tol), so the answer is never
worse than the warm start when the warm start is feasible, and an out-of-budget solve still returns a usable point.
When no feasible point was seen, ``SolverResult.v`` is None and the controller falls back (controller.py).
``reference_solve`` is the tightly converged, untimed SLSQP polish from several starts that the bench uses for
the cost gap.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.kernel import evaluate_folded
from reach_nnmpc.mpc.problem import MPCProblem
from reach_nnmpc.mpc.sqp import SqpSolver
from reach_nnmpc.mpc.tracker import Solver, SolverResult, Tracker

__all__ = ["CobylaSolver", "SlsqpSolver", "Solver", "SolverResult", "SqpSolver", "make_solver", "reference_solve"]

FloatArray = npt.NDArray[np.float64]


class _OutOfTimeError(Exception):
    pass


_NLOPT_STATUS = {
    1: "converged",  # SUCCESS
    2: "converged",  # STOPVAL_REACHED
    3: "converged",  # FTOL_REACHED
    4: "converged",  # XTOL_REACHED
    5: "max_evals",  # MAXEVAL_REACHED
    6: "max_time",  # MAXTIME_REACHED
}


class CobylaSolver:
    """NLopt LN_COBYLA with the budget of ``MPCConfig`` (max_evals, max_solve_ms, rhobeg, xtol, cobyla_scaling).

    Scaling (``cobyla_scaling``): ``"hessian"`` (default) searches in z = diag(√H_ii)·(v − v0), H the Gauss-Newton
    Hessian of the cost at the warm start v0 (one derivative call of the compiled kernel): the cost's curvature is
    1 along every axis, so one trust radius fits all variables — in v the diagonal of H spans a factor of ~30 (the
    elbow's commands stiffest, the wrist's last block softest) and COBYLA's spherical trust region crawls: gap p95
    ~15 % instead of 1.4–1.8 % at the same 110 evaluations (``docs/benchmarks.md`` §Solvers). The search itself stays
    derivative-free. ``"box"`` searches in v directly (v = u/u_max). ``rhobeg`` and ``xtol`` are in the searched
    variables' units.
    """

    name = "cobyla"

    def __init__(self, config: MPCConfig) -> None:
        import nlopt  # compiled; imported here so that the module loads without it

        self._nlopt = nlopt
        self.config = config

    def solve(self, problem: MPCProblem, v0: FloatArray) -> SolverResult:
        nlopt = self._nlopt
        cfg = self.config
        n = problem.n_vars
        tracker = Tracker(cfg.constraint_tol, cfg.max_solve_ms / 1000.0)
        start = np.clip(problem.check_variables(v0), -1.0, 1.0)
        if cfg.cobyla_scaling == "hessian":
            hessian = problem.derivatives(start, hessian=True).hessian
            assert hessian is not None
            diag = np.diag(hessian)
            scale = 1.0 / np.sqrt(np.maximum(diag, 1e-12 * max(float(np.max(diag)), 1e-300)))
        else:
            scale = np.ones(n)
        kernel = problem.kernel
        # COBYLA's cost per iteration grows with the number of constraints, so it sees the 2·N·n joint-limit
        # margins folded into 2·n: per joint and side, the smallest margin over the horizon (the same feasible set;
        # the fold is piecewise linear, which COBYLA's linear models follow well enough near an active limit).
        folded = np.zeros(2 * problem.n_joints)
        v = np.empty(n)
        tol = cfg.constraint_tol

        def objective(z: FloatArray, grad: FloatArray) -> float:
            # NLopt's COBYLA asks for the constraints right after the objective, at the same point
            tracker.calls += 1
            problem.nfev += 1
            cost = evaluate_folded(kernel.net, kernel.sizes, kernel.activation, problem.packed, kernel.block,
                                   problem.u_center, problem.u_half, start, scale, z, v, folded)
            if not np.isfinite(cost):
                folded[:] = 1e30
                return 1e30
            if cost < tracker.best_cost and float(np.max(folded)) <= tol:
                tracker.best_cost = cost
                tracker.best_v = v.copy()
            return cost

        def constraints(result: FloatArray, z: FloatArray, grad: FloatArray) -> None:
            result[:] = np.minimum(folded, 1e30)

        opt = nlopt.opt(nlopt.LN_COBYLA, n)
        opt.set_lower_bounds((-1.0 - start) / scale)
        opt.set_upper_bounds((1.0 - start) / scale)
        opt.set_min_objective(objective)
        opt.add_inequality_mconstraint(constraints, np.full(2 * problem.n_joints, tol))
        opt.set_initial_step(np.full(n, cfg.rhobeg))
        opt.set_xtol_abs(np.full(n, cfg.xtol))
        opt.set_maxeval(cfg.max_evals)
        opt.set_maxtime(cfg.max_solve_ms / 1000.0)
        try:
            opt.optimize(np.zeros(n))
            code = int(opt.last_optimize_result())
        except nlopt.RoundoffLimited:
            return tracker.result(problem, "roundoff", "nlopt: roundoff limited")
        except Exception as exc:  # nlopt raises RuntimeError/ValueError/ForcedStop; a model may raise anything
            return tracker.result(problem, "error", f"{type(exc).__name__}: {exc}")
        status = _NLOPT_STATUS.get(code, "failed")
        return tracker.result(problem, status, "" if status != "failed" else f"nlopt result {code}")


class SlsqpSolver:
    """scipy SLSQP with exact gradients; ``slsqp_maxiter`` iterations, ``slsqp_ftol``, ``max_solve_ms``."""

    name = "slsqp"

    def __init__(self, config: MPCConfig, *, ftol: float | None = None, maxiter: int | None = None,
                 timed: bool = True) -> None:
        self.config = config
        self.ftol = config.slsqp_ftol if ftol is None else ftol
        self.maxiter = config.slsqp_maxiter if maxiter is None else maxiter
        self.timed = timed

    def solve(self, problem: MPCProblem, v0: FloatArray) -> SolverResult:
        from scipy.optimize import Bounds, minimize

        cfg = self.config
        n = problem.n_vars
        tracker = Tracker(cfg.constraint_tol, cfg.max_solve_ms / 1000.0 if self.timed else 1e9)

        def fun(v: FloatArray) -> tuple[float, FloatArray]:
            if self.timed and time.perf_counter() > tracker.deadline:
                raise _OutOfTimeError
            tracker.calls += 1
            evaluation, grad, _ = problem.evaluate_with_derivatives(v)
            tracker.see(v, evaluation)
            if not np.isfinite(evaluation.cost):
                return 1e30, np.zeros(n)
            return evaluation.cost, grad

        def cons(v: FloatArray) -> FloatArray:
            margins = problem.evaluate(v).margins
            return np.where(np.isfinite(margins), margins, -1e30)

        def cons_jac(v: FloatArray) -> FloatArray:
            return np.nan_to_num(problem.margins_jacobian(v))

        x0 = np.clip(problem.check_variables(v0), -1.0, 1.0)
        try:
            res = minimize(fun, x0, jac=True, method="SLSQP", bounds=Bounds(-np.ones(n), np.ones(n)),
                           constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                           options={"maxiter": self.maxiter, "ftol": self.ftol})
        except _OutOfTimeError:
            return tracker.result(problem, "max_time")
        except Exception as exc:
            return tracker.result(problem, "error", f"{type(exc).__name__}: {exc}")
        x = np.clip(np.asarray(res.x, dtype=np.float64), -1.0, 1.0)
        tracker.see(x, problem.evaluate(x))
        if res.success:
            return tracker.result(problem, "converged")
        status = "max_evals" if res.status == 9 else "failed"  # 9: iteration limit
        return tracker.result(problem, status, str(res.message))


def make_solver(config: MPCConfig) -> Solver:
    """The solver named by ``config.solver``."""
    if config.solver == "cobyla":
        return CobylaSolver(config)
    if config.solver == "slsqp":
        return SlsqpSolver(config)
    if config.solver == "sqp":
        return SqpSolver(config)
    raise ValueError(f"unknown solver {config.solver!r}")


def reference_solve(problem: MPCProblem, starts: Sequence[npt.ArrayLike], *, ftol: float = 1e-10,
                    maxiter: int = 500) -> SolverResult:
    """Tightly converged SLSQP polishes (untimed) from several starts; the best feasible one.

    The problem's state must already be set; its evaluation counter is reset by nothing here (the caller decides).
    """
    polisher = SlsqpSolver(problem.config, ftol=ftol, maxiter=maxiter, timed=False)
    best: SolverResult | None = None
    for start in starts:
        result = polisher.solve(problem, np.asarray(start, dtype=np.float64))
        if result.v is not None and (best is None or result.cost < best.cost):
            best = result
    if best is None:
        return SolverResult(None, float("inf"), float("inf"), problem.nfev, "failed", "no feasible polish")
    return best
