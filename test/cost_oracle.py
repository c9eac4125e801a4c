"""Test oracle: the NNMPC cost written out in plain numpy, step by step (not used in production).

Production computes the rollout, cost, margins and derivatives in one compiled kernel (``reach_nnmpc/mpc/
kernel.py``). This module restates the formula of ``reach_nnmpc/mpc/problem.py`` independently — through
``FastMLP.step`` / ``FastMLP.step_jacobian`` (numpy, the unfolded weights' code path), explicit residuals and
explicit chain rules — so the tests can hold the kernel to it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from reach_nnmpc.model.fast import FastMLP
from reach_nnmpc.mpc.problem import MPCProblem

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class OracleResult:
    states: FloatArray
    cost: float
    margins: FloatArray
    residuals: FloatArray
    """ρ with J = ‖ρ‖²: per step k = 1..N the blocks √P·I_k, √Q1·e_k, √Q2·e_q̇,k, √R·Δu_(k−1)."""


def model_input(problem: MPCProblem, u_k: FloatArray, x_k: FloatArray) -> FloatArray:
    """What the model is evaluated at over step k: u_k + d − β⊙q̇_k."""
    return u_k + problem.disturbance - problem.damping * x_k[problem.n_joints:]


def rollout(problem: MPCProblem, model: FastMLP, v: npt.ArrayLike) -> OracleResult:
    u = problem.to_u(v)
    w = problem.weights
    states = [problem.x0]
    for k in range(problem.horizon):
        states.append(model.step(states[-1], model_input(problem, u[k], states[-1])) + problem.bias)
    x = np.asarray(states)
    n = problem.n_joints
    integral = problem.integral.copy()
    residuals = []
    u_before = problem.u_prev
    for k in range(problem.horizon):
        e = problem.r_q[k] - x[k + 1, :n]
        e_dq = problem.r_dq[k] - x[k + 1, n:]
        integral = integral + problem.dt * e
        du = u[k] - u_before
        u_before = u[k]
        residuals += [np.sqrt(w.p) * integral, np.sqrt(w.q1) * e, np.sqrt(w.q2) * e_dq, np.sqrt(w.r) * du]
    rho = np.concatenate(residuals)
    q = x[1:, :n]
    margins = np.concatenate([(q - problem.q_lo).ravel(), (problem.q_hi - q).ravel()])
    return OracleResult(x, float(rho @ rho), margins, rho)


def derivatives(problem: MPCProblem, model: FastMLP, v: npt.ArrayLike
                ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(∂J/∂v, ∂g/∂v, the Gauss-Newton Hessian 2·∂ρᵀ∂ρ) by forward sensitivities with respect to every u_k,
    then chained through the blocking matrix and the scaling (explicit matrices, no shortcuts)."""
    n, big_n = problem.n_joints, problem.horizon
    u = problem.to_u(v)
    m = big_n * n
    # ∂(u_k + d)/∂u selects u_k (the −β⊙q̇_k part enters through the state: ∂ũ_k/∂x_k = [0, −diag(β)])
    d_input = np.zeros((big_n, n, m))
    for k in range(big_n):
        d_input[k][:, k * n:(k + 1) * n] = np.eye(n)
    sens = np.zeros((big_n + 1, 2 * n, m))
    x = problem.x0
    for k in range(big_n):
        x_next, a, b = model.step_jacobian(x, model_input(problem, u[k], x))
        du_dx = np.hstack([np.zeros((n, n)), -np.diag(problem.damping)])
        sens[k + 1] = (a + b @ du_dx) @ sens[k] + b @ d_input[k]
        x = x_next + problem.bias
    # residual Jacobian, in the order of ``rollout``'s residuals
    w = problem.weights
    rows = []
    sens_i = np.zeros((n, m))
    d_du = np.zeros((big_n, n, m))
    for k in range(big_n):
        d_du[k][:, k * n:(k + 1) * n] = np.eye(n)
        if k > 0:
            d_du[k][:, (k - 1) * n:k * n] = -np.eye(n)
    for k in range(big_n):
        sq, sdq = sens[k + 1, :n], sens[k + 1, n:]
        sens_i = sens_i - problem.dt * sq
        rows += [np.sqrt(w.p)[:, None] * sens_i, -np.sqrt(w.q1)[:, None] * sq, -np.sqrt(w.q2)[:, None] * sdq,
                 np.sqrt(w.r)[:, None] * d_du[k]]
    jr = np.vstack(rows)  # ∂ρ/∂u
    rho = rollout(problem, model, v).residuals
    # chain to v: u = c + s·(M v) ⇒ ∂u/∂v = kron(M, diag(s))
    du_dv = np.kron(problem.blocking_matrix, np.diag(problem.u_half))
    jr_v = jr @ du_dv
    grad = 2.0 * jr_v.T @ rho
    hess = 2.0 * jr_v.T @ jr_v
    sq_all = sens[1:, :n, :].reshape(big_n * n, m) @ du_dv
    return grad, np.vstack([sq_all, -sq_all]), hess
