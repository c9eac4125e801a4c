"""``SqpSolver``: a Gauss-Newton SQP for ``MPCProblem``, warm-started from the shifted plan.

Why Gauss-Newton: the cost is a sum of squares, J = ‖ρ(v)‖² with the residuals ρ = (√P·I_k, √Q1·e_k, √Q2·e_q̇,k,
√R·Δu_k), and the compiled kernel returns the residuals' forward sensitivities with the rollout, so the
Gauss-Newton Hessian H = 2·Σ ∂ρᵀ∂ρ comes at the price of the gradient. A ReLU network is piecewise linear: the
only curvature of the rollout is the output tanh, which is why H is close to the exact Hessian and a handful of
iterations converge — where SLSQP, which starts its BFGS estimate from the identity on a Hessian with a condition
number of ~150 (21–230 along the closed loop), needs 30–60 (``docs/benchmarks.md`` §Solvers).

One iteration at the point v:

1. kernel: J, ∂J/∂v, margins g(v), ∂g/∂v and H (one call);
2. the QP min ½ pᵀ(H + εI)p + ∂Jᵀp subject to the box −1 ≤ v + p ≤ 1 and the linearised joint limits
   g + ∂g·p ≥ 0, solved by ``qp.solve_qp``. Rows that cannot become active inside the box (g_i > 2‖∂g_i‖₁) are
   left out; rows are normalised. When v violates a limit, the limit rows get one elastic slack ζ ≥ 0 with an
   exact-penalty cost (the QP is then always feasible and its step reduces the violation);
3. a backtracking line search on the ℓ1 merit φ = J + ν·Σ max(0, −g_i), ν above the largest joint-limit
   multiplier (Armijo condition on φ's directional derivative);
4. stop when the step is below ``sqp_xtol`` (in v), or (at a feasible point) the QP model's decrease, or that of
   the full step taken, is below ``sqp_ftol``·J.

A ReLU network makes the cost piecewise smooth with many local minima, some on kinks, and the warm start decides
which one a local method reaches; with ``sqp_restart_iters`` > 0 a second, short run from zero torque follows and
the better of the two answers is kept (``docs/benchmarks.md`` §Solvers).

An iteration is three kinds of compiled call (the kernel's derivatives, the QP built and solved by
``qp.sqp_step``, the line search's rollouts); between iterations it checks the wall-time budget. Each compiled
function calls only functions of its own module: numba's disk cache does not notice a change in another module.
As every solver here, it returns the best feasible point it evaluated, so the answer is never worse than a feasible
warm start.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.kernel import derivatives_scaled, evaluate_scaled
from reach_nnmpc.mpc.problem import MPCProblem
from reach_nnmpc.mpc.qp import sqp_step
from reach_nnmpc.mpc.tracker import SolverResult

FloatArray = npt.NDArray[np.float64]

_REGULARISATION = 1e-9  # relative to the largest diagonal entry of H
_ELASTIC_WEIGHT = 1e3  # ζ's cost relative to the largest scaled gradient entry: far above any multiplier
_ARMIJO = 1e-4
_BACKTRACKS = 8
_QP_MAX_ITER = 50
# Levenberg-Marquardt damping of H (relative to its largest diagonal entry), driven by the ratio of the actual to
# the predicted decrease of the full step
_RATIO_LOW, _RATIO_HIGH = 0.25, 0.75
_DAMPING_UP = 4.0
_DAMPING_MIN = 1e-4
_DAMPING_RESCUE, _DAMPING_RETRY, _DAMPING_MAX = 1e-2, 30.0, 1e3  # after a failed line search


class SqpSolver:
    """Gauss-Newton SQP with ``sqp_maxiter`` iterations, ``sqp_xtol``, ``sqp_ftol`` and ``max_solve_ms``."""

    name = "sqp"

    def __init__(self, config: MPCConfig, *, maxiter: int | None = None, timed: bool = True) -> None:
        self.config = config
        self.maxiter = config.sqp_maxiter if maxiter is None else maxiter
        self.timed = timed
        self.last_iterations = 0
        # load the QP's machine code (numba's disk cache) now, not inside the first control period
        sqp_step(np.zeros(1), np.eye(1), np.ones(1), np.ones(1), np.ones((1, 1)), 0.0, 1e-9, 1.0, 5, np.empty(1))

    def solve(self, problem: MPCProblem, v0: FloatArray) -> SolverResult:
        """From v0; then, with ``sqp_restart_iters``, a short second run from zero torque, the better kept."""
        cfg = self.config
        deadline = time.perf_counter() + (cfg.max_solve_ms / 1000.0 if self.timed else 1e9)
        result = self._run(problem, v0, self.maxiter, deadline)
        if cfg.sqp_restart_iters == 0:
            return result
        zero = problem.to_v(np.zeros((problem.horizon, problem.n_joints)))
        if np.allclose(zero, np.clip(v0, -1.0, 1.0)):
            return result
        iterations = self.last_iterations
        other = self._run(problem, zero, cfg.sqp_restart_iters, deadline)
        self.last_iterations += iterations
        evaluations = result.evaluations + other.evaluations
        if other.v is not None and (result.v is None or other.cost < result.cost):
            result = other
        return replace(result, nfev=problem.nfev, evaluations=evaluations)

    def _run(self, problem: MPCProblem, v0: FloatArray, maxiter: int, deadline: float) -> SolverResult:
        cfg = self.config
        k = problem.kernel
        model = (k.net, k.sizes, k.activation, problem.packed, k.block, problem.u_center, problem.u_half)
        tol = cfg.constraint_tol
        n = problem.n_vars
        n_margins = 2 * problem.horizon * problem.n_joints
        states = np.empty((problem.horizon + 1, 2 * problem.n_joints))
        margins = np.empty(n_margins)
        grad, jac, hess = np.empty(n), np.empty((n_margins, n)), np.empty((n, n))
        step = np.empty(n)
        v = np.clip(problem.check_variables(v0), -1.0, 1.0)
        best_v: FloatArray | None = None
        best_cost = np.inf
        nu = damping = 0.0
        evals = 0
        status = "max_evals"
        self.last_iterations = 0

        def keep(point: FloatArray, cost: float) -> None:
            nonlocal best_v, best_cost
            if np.isfinite(cost) and cost < best_cost and np.all(np.isfinite(margins)) and -margins.min() <= tol:
                best_v, best_cost = point.copy(), cost

        try:
            for _ in range(maxiter):
                if self.timed and time.perf_counter() > deadline:
                    status = "max_time"
                    break
                self.last_iterations += 1
                cost = derivatives_scaled(*model, v, states, margins, grad, jac, hess)
                evals += 1
                violation = float(np.sum(np.maximum(0.0, -margins)))
                if not (np.isfinite(cost) and np.isfinite(violation)):
                    status = "failed"
                    break
                keep(v, cost)
                lam_max = sqp_step(v, hess, grad, margins, jac, tol, _REGULARISATION + damping, _ELASTIC_WEIGHT,
                                   _QP_MAX_ITER, step)
                if lam_max < 0.0:
                    status = "failed"
                    break
                if float(np.max(np.abs(step))) <= cfg.sqp_xtol:
                    status = "converged"
                    break
                slope = float(grad @ step)
                predicted = -(slope + 0.5 * float(step @ hess @ step))
                if violation == 0.0 and predicted <= cfg.sqp_ftol * max(abs(cost), 1e-12):
                    status = "converged"  # feasible, and the model promises nothing worth a line search
                    break
                nu = max(nu, 1.5 * lam_max)
                phi0 = cost + nu * violation
                dphi = min(slope - nu * violation, 0.0)
                t = 1.0
                for b in range(_BACKTRACKS):
                    trial = np.clip(v + t * step, -1.0, 1.0)
                    trial_cost = evaluate_scaled(*model, trial, states, margins)
                    evals += 1
                    keep(trial, trial_cost)
                    phi = trial_cost + nu * float(np.sum(np.maximum(0.0, -margins)))
                    if b == 0:  # Levenberg-Marquardt: damp when the model over-promised, relax when it held
                        ratio = (phi0 - phi) / max(predicted + nu * violation, 1e-300)
                        if ratio < _RATIO_LOW:
                            damping = max(_DAMPING_UP * damping, _DAMPING_MIN)
                        elif ratio > _RATIO_HIGH:
                            damping = damping / _DAMPING_UP if damping > _DAMPING_MIN else 0.0
                    if phi <= phi0 + _ARMIJO * t * dphi:  # also false for NaN
                        break
                    t *= 0.5
                else:
                    # no descent along the step: the Gauss-Newton model is wrong here (a ReLU kink, or curvature it
                    # leaves out). Damp it towards a short gradient step and try again from the same point; when
                    # even that fails, v is a (local) minimum up to the kinks
                    if damping >= _DAMPING_MAX:
                        status = "converged"
                        break
                    damping = max(_DAMPING_RETRY * damping, _DAMPING_RESCUE)
                    continue
                v = trial
                if t == 1.0 and predicted <= cfg.sqp_ftol * max(abs(trial_cost), 1e-12):
                    status = "converged"
                    break
        except Exception as exc:  # a model may raise anything: the best point seen is still returned
            status = "error"
            message = f"{type(exc).__name__}: {exc}"
        else:
            message = ""
        problem.nfev += evals
        if best_v is None:
            return SolverResult(None, float("inf"), problem.evaluate(v).max_violation, problem.nfev, status,
                                message or "no feasible point evaluated", evals)
        evaluation = problem.evaluate(best_v)
        return SolverResult(best_v, evaluation.cost, evaluation.max_violation, problem.nfev, status, message, evals)
