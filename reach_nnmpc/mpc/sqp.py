"""``SqpSolver``: a Gauss-Newton SQP for ``MPCProblem``, warm-started from the shifted plan.

Why Gauss-Newton: the cost is a sum of squares, J = ‖ρ(v)‖² with the residuals ρ = (√P·I_k, √Q1·e_k, √Q2·e_q̇,k,
√R·Δu_k), and the compiled kernel returns the residuals' forward sensitivities with the rollout, so the
Gauss-Newton Hessian H = 2·Σ ∂ρᵀ∂ρ comes at the price of the gradient. A ReLU network is piecewise linear: the
only curvature of the rollout is the output tanh, which is why H is close to the exact Hessian and a handful of
iterations converge — where SLSQP, which starts its BFGS estimate from the identity on a Hessian whose entries span
four orders of magnitude (Q1 ≈ 900 against R ≈ 1), needs 30–60 (``docs/benchmarks.md`` §Solvers).

One iteration at the point v:

1. kernel: J, ∂J/∂v, margins g(v), ∂g/∂v and H (one call);
2. the QP min ½ pᵀ(H + εI)p + ∂Jᵀp subject to the box −1 ≤ v + p ≤ 1 and the linearised joint limits
   g + ∂g·p ≥ 0, solved by ``qp.solve_qp``. Rows that cannot become active inside the box (g_i > 2‖∂g_i‖₁) are
   left out; rows are normalised. When v violates a limit, the limit rows get one elastic slack ζ ≥ 0 with an
   exact-penalty cost (the QP is then always feasible and its step reduces the violation);
3. a backtracking line search on the ℓ1 merit φ = J + ν·Σ max(0, −g_i), ν above the largest joint-limit
   multiplier (Armijo condition on φ's directional derivative);
4. stop when the step is below ``sqp_xtol`` (in v), or the full step's decrease is below ``sqp_ftol``·J.

One iteration is one compiled call (``_iteration``: the kernel's derivatives, the QP, the line search's rollouts),
so Python runs once per iteration, where it checks the wall-time budget. As every solver here, it returns the best
feasible point it evaluated, so the answer is never worse than a feasible warm start.
"""

from __future__ import annotations

import time

import numpy as np
import numpy.typing as npt
from numba import njit

from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.kernel import plan
from reach_nnmpc.mpc.problem import MPCProblem
from reach_nnmpc.mpc.qp import sqp_step
from reach_nnmpc.mpc.tracker import SolverResult

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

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
CONTINUE, CONVERGED, FAILED = 0, 1, 2


@njit(cache=True, nogil=True)
def _violation_sum(margins: FloatArray) -> float:  # pragma: no cover - compiled
    total = 0.0
    for r in range(margins.shape[0]):
        if not np.isfinite(margins[r]):
            return np.inf
        total += max(0.0, -margins[r])
    return total


@njit(cache=True, nogil=True)
def _to_u(v: FloatArray, block: IntArray, center: FloatArray, half: FloatArray,
          u: FloatArray) -> None:  # pragma: no cover - compiled
    n = center.shape[0]
    for k in range(block.shape[0]):
        for j in range(n):
            u[k, j] = center[j] + half[j] * v[block[k] * n + j]


@njit(cache=True, nogil=True)
def _keep_if_best(v: FloatArray, cost: float, margins: FloatArray, tol: float, best_v: FloatArray,
                  best: FloatArray) -> None:  # pragma: no cover - compiled
    """The best feasible point so far: ``best`` = [cost], ``best_v`` its v."""
    if np.isfinite(cost) and cost < best[0] and np.all(np.isfinite(margins)) and -np.min(margins) <= tol:
        best[0] = cost
        best_v[:] = v


@njit(cache=True, nogil=True)
def _iteration(net: FloatArray, sizes: IntArray, activation: int, problem: FloatArray, block: IntArray,
               center: FloatArray, half: FloatArray, v: FloatArray, state: FloatArray, tol: float, xtol: float,
               ftol: float, best_v: FloatArray, best: FloatArray) -> tuple[int, int]:  # pragma: no cover
    """One SQP iteration from v (updated in place to the accepted point): derivatives, QP, line search. Keeps the
    best feasible point seen; ``state`` = [merit penalty ν, damping μ] carries over between iterations. Returns
    (CONTINUE | CONVERGED | FAILED, rollouts evaluated)."""
    nu = state[0]
    damping = state[1]
    horizon = block.shape[0]
    n = center.shape[0]
    m = v.shape[0]
    u = np.empty((horizon, n))
    states = np.empty((horizon + 1, 2 * n))
    margins = np.empty(2 * horizon * n)
    grad = np.empty(m)
    sens_q = np.empty((horizon * n, m))
    hess = np.empty((m, m))
    _to_u(v, block, center, half, u)
    cost = plan(net, sizes, activation, problem, u, block, True, states, margins, grad, sens_q, hess)
    violation = _violation_sum(margins)
    if not (np.isfinite(cost) and np.isfinite(violation)):
        return FAILED, 1
    _keep_if_best(v, cost, margins, tol, best_v, best)
    # chain to the scaled variables (u-block = c + s·v-block)
    s_rep = np.empty(m)
    for i in range(m):
        s_rep[i] = half[i % n]
    jac = np.empty((2 * horizon * n, m))
    for r in range(horizon * n):
        for c in range(m):
            jac[r, c] = sens_q[r, c] * s_rep[c]
            jac[horizon * n + r, c] = -jac[r, c]
    for a in range(m):
        grad[a] *= s_rep[a]
        for c in range(m):
            hess[a, c] *= s_rep[a] * s_rep[c]
    step = np.empty(m)
    lam_max = sqp_step(v, hess, grad, margins, jac, tol, _REGULARISATION + damping, _ELASTIC_WEIGHT, _QP_MAX_ITER,
                       step)
    if lam_max < 0.0:
        return FAILED, 1
    largest = 0.0
    slope = 0.0
    curvature = 0.0
    for a in range(m):
        largest = max(largest, abs(step[a]))
        slope += grad[a] * step[a]
        for c in range(m):
            curvature += step[a] * hess[a, c] * step[c]
    if largest <= xtol:
        return CONVERGED, 1
    predicted = -(slope + 0.5 * curvature)
    nu = max(nu, 1.5 * lam_max)
    state[0] = nu
    phi0 = cost + nu * violation
    dphi = min(slope - nu * violation, 0.0)
    trial = np.empty(m)
    t = 1.0
    for b in range(_BACKTRACKS):
        for a in range(m):
            trial[a] = min(max(v[a] + t * step[a], -1.0), 1.0)
        _to_u(trial, block, center, half, u)
        trial_cost = plan(net, sizes, activation, problem, u, block, False, states, margins, grad[:0],
                          sens_q[:0], hess[:0])
        _keep_if_best(trial, trial_cost, margins, tol, best_v, best)
        phi = trial_cost + nu * _violation_sum(margins)
        if b == 0:
            # Levenberg-Marquardt: damp the next step when the model over-promised, relax it when it held
            ratio = (phi0 - phi) / max(predicted + nu * violation, 1e-300)
            if ratio < _RATIO_LOW:
                state[1] = max(_DAMPING_UP * damping, _DAMPING_MIN)
            elif ratio > _RATIO_HIGH:
                state[1] = damping / _DAMPING_UP if damping > _DAMPING_MIN else 0.0
        if phi <= phi0 + _ARMIJO * t * dphi:
            v[:] = trial
            if b == 0 and predicted <= ftol * max(abs(trial_cost), 1e-12):
                return CONVERGED, 2 + b
            return CONTINUE, 2 + b
        t *= 0.5
    return CONVERGED, 1 + _BACKTRACKS  # no descent along the step: a (local) minimum, up to the ReLU kinks


class SqpSolver:
    """Gauss-Newton SQP with ``sqp_maxiter`` iterations, ``sqp_xtol``, ``sqp_ftol`` and ``max_solve_ms``."""

    name = "sqp"

    def __init__(self, config: MPCConfig, *, maxiter: int | None = None, timed: bool = True) -> None:
        self.config = config
        self.maxiter = config.sqp_maxiter if maxiter is None else maxiter
        self.timed = timed
        self.last_iterations = 0

    def solve(self, problem: MPCProblem, v0: FloatArray) -> SolverResult:
        cfg = self.config
        deadline = time.perf_counter() + (cfg.max_solve_ms / 1000.0 if self.timed else 1e9)
        kernel = problem.kernel
        v = np.clip(np.asarray(v0, dtype=np.float64), -1.0, 1.0)
        best_v = v.copy()
        best = np.array([np.inf])
        state = np.zeros(2)  # merit penalty, damping
        evals = 0
        status = "max_evals"
        self.last_iterations = 0
        for _ in range(self.maxiter):
            if self.timed and time.perf_counter() > deadline:
                status = "max_time"
                break
            self.last_iterations += 1
            code, used = _iteration(kernel.net, kernel.sizes, kernel.activation, problem.packed, kernel.block,
                                    problem.u_center, problem.u_half, v, state, cfg.constraint_tol, cfg.sqp_xtol,
                                    cfg.sqp_ftol, best_v, best)
            evals += used
            if code != CONTINUE:
                status = "converged" if code == CONVERGED else "failed"
                break
        problem.nfev += evals
        if not np.isfinite(best[0]):
            violation = problem.evaluate(v).max_violation
            return SolverResult(None, float("inf"), violation, problem.nfev, status, "no feasible point evaluated",
                                evals)
        evaluation = problem.evaluate(best_v)
        return SolverResult(best_v, evaluation.cost, evaluation.max_violation, problem.nfev, status, "", evals)
