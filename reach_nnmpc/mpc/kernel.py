"""``PlanKernel``: one plan's rollout, cost and joint-limit margins in a single compiled call (numba).

Why: a COBYLA solve evaluates ~100 plans, and in numpy one evaluation (7 MLP steps + the cost) is ~100 small array
operations for ~5,000 floating-point operations: ``MPCProblem.evaluate`` took ~99 µs, nearly all interpreter
overhead. With this kernel it takes ~12 µs (the kernel itself ~4 µs), which is what keeps the solve well inside
the 50 ms period on a shared 2-core computer (bench/results/mpc.json).

It computes exactly what ``MPCProblem.evaluate``'s numpy path computes (``problem.py`` documents the cost):
x_{k+1} = x_k + offset + scale·tanh(W_L relu(… relu(W_1 [x_k, u_k] + b_1) …) + b_L) + bias, the integral, position,
velocity and Δu terms, and the margins [q_k − q_lo (k-major), q_hi − q_k]. Tests compare the two to 1e-12.
Only ReLU networks are compiled (the shipped model's activation); others use the numpy path.

Layout: the network is packed once into one float64 vector (per layer W row-major then b, with the input
normalisation already folded into W_1 by ``FastMLP``; then the output scale and offset), its layer sizes into an
int64 vector. The per-period problem data (x_0, bias, the reference r_q, r_q̇ per step, u_(−1), I_past, P, Q1, Q2,
R, q_lo, q_hi, dt) is packed into one vector by ``pack_problem``: numba's call overhead grows with the number of
array arguments.
The compiled code is cached on disk (numba ``cache=True``), so only the first run on a machine pays the ~1 s
compilation; ``PlanKernel`` triggers it at construction, not in the first control period.
"""

from __future__ import annotations

from typing import TypeGuard

import numpy as np
import numpy.typing as npt
from numba import njit

from reach_nnmpc.model.fast import FastMLP

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# order of the blocks in the packed problem vector after dt, x0 and bias (2n each): the per-step reference
# (N·n each, step-major: row k is the reference for the predicted state x_(k+1)), then the per-joint blocks
STEP_FIELDS: tuple[str, ...] = ("r_q", "r_dq")
PROBLEM_FIELDS: tuple[str, ...] = ("u_prev", "integral", "p", "q1", "q2", "r", "q_lo", "q_hi")


@njit(cache=True, nogil=True)
def _evaluate_plan(net: FloatArray, sizes: IntArray, problem: FloatArray, u: FloatArray, states: FloatArray,
                   margins: FloatArray) -> float:  # pragma: no cover - compiled; tested through PlanKernel
    horizon, n = u.shape
    ns = 2 * n
    width = 0
    for size in sizes:
        width = max(width, size)
    a = np.empty(width)
    b = np.empty(width)
    # the packed problem: dt, x0, bias, the per-step STEP_FIELDS, then the per-joint blocks of PROBLEM_FIELDS
    dt = problem[0]
    x0 = problem[1:1 + ns]
    bias = problem[1 + ns:1 + 2 * ns]
    o = 1 + 2 * ns
    steps = horizon * n
    r_q = problem[o:o + steps]
    r_dq = problem[o + steps:o + 2 * steps]
    o += 2 * steps
    u_prev = problem[o:o + n]
    integ = problem[o + n:o + 2 * n].copy()
    wp = problem[o + 2 * n:o + 3 * n]
    wq1 = problem[o + 3 * n:o + 4 * n]
    wq2 = problem[o + 4 * n:o + 5 * n]
    wr = problem[o + 5 * n:o + 6 * n]
    q_lo = problem[o + 6 * n:o + 7 * n]
    q_hi = problem[o + 7 * n:o + 8 * n]
    n_layers = sizes.shape[0] - 1
    out_scale_at = 0
    for layer in range(n_layers):
        out_scale_at += sizes[layer + 1] * (sizes[layer] + 1)
    scale = net[out_scale_at:out_scale_at + ns]
    offset = net[out_scale_at + ns:out_scale_at + 2 * ns]
    for i in range(ns):
        states[0, i] = x0[i]
    cost = 0.0
    for k in range(horizon):
        for i in range(ns):
            a[i] = states[k, i]
        for i in range(n):
            a[ns + i] = u[k, i]
        p = 0
        for layer in range(n_layers):
            fan_in = sizes[layer]
            fan_out = sizes[layer + 1]
            bias_at = p + fan_out * fan_in
            last = layer == n_layers - 1
            for j in range(fan_out):
                s = net[bias_at + j]
                row = p + j * fan_in
                for i in range(fan_in):
                    s += net[row + i] * a[i]
                if last:
                    b[j] = s
                else:
                    b[j] = s if s > 0.0 else 0.0
            p = bias_at + fan_out
            for j in range(fan_out):
                a[j] = b[j]
        for i in range(ns):
            states[k + 1, i] = states[k, i] + offset[i] + scale[i] * np.tanh(a[i]) + bias[i]
        for j in range(n):
            e = r_q[k * n + j] - states[k + 1, j]
            integ[j] += dt * e
            edq = r_dq[k * n + j] - states[k + 1, n + j]
            du = u[k, j] - (u_prev[j] if k == 0 else u[k - 1, j])
            cost += wp[j] * integ[j] * integ[j] + wq1[j] * e * e + wq2[j] * edq * edq + wr[j] * du * du
            margins[k * n + j] = states[k + 1, j] - q_lo[j]
            margins[horizon * n + k * n + j] = q_hi[j] - states[k + 1, j]
    return cost


def compilable(model: object) -> TypeGuard[FastMLP]:
    """True for the models ``PlanKernel`` compiles: a ``FastMLP`` with ReLU hidden layers."""
    return isinstance(model, FastMLP) and model.activation == "relu"


class PlanKernel:
    """The compiled evaluation of plans for one ``FastMLP`` (ReLU) and horizon."""

    def __init__(self, model: FastMLP, horizon: int) -> None:
        if not compilable(model):
            raise ValueError(f"PlanKernel compiles ReLU FastMLPs only, got {model!r}")
        weights = [np.hstack([model._w1x, model._w1u]), *model._hidden_w, model._w_out]
        biases = [model._b1, *model._hidden_b, model._b_out]
        parts: list[FloatArray] = []
        for w, b in zip(weights, biases, strict=True):
            parts += [np.ascontiguousarray(w, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64)]
        parts += [model.output_scale, model.output_offset]
        self.net: FloatArray = np.concatenate(parts)
        self.sizes: IntArray = np.array([weights[0].shape[1], *(w.shape[0] for w in weights)], dtype=np.int64)
        self.n_joints = model.n_joints
        self.horizon = horizon
        self._margins = 2 * horizon * model.n_joints
        # compile (or load from numba's disk cache) now, not inside the first control period
        n = self.n_joints
        size = 1 + 2 * 2 * n + len(STEP_FIELDS) * horizon * n + len(PROBLEM_FIELDS) * n
        self.evaluate(np.zeros(size), np.zeros((horizon, n)))

    def evaluate(self, problem: FloatArray, u: FloatArray) -> tuple[FloatArray, float, FloatArray]:
        """(states (N+1, 2n), cost, margins (2·N·n,)) of the plan u (N × n) for a ``pack_problem`` vector."""
        states = np.empty((self.horizon + 1, 2 * self.n_joints))
        margins = np.empty(self._margins)
        cost = _evaluate_plan(self.net, self.sizes, problem, np.ascontiguousarray(u), states, margins)
        return states, float(cost), margins


def pack_problem(dt: float, x0: FloatArray, bias: FloatArray, per_step: dict[str, FloatArray],
                 per_joint: dict[str, FloatArray]) -> FloatArray:
    """The problem vector the kernel reads: dt, x0, bias, ``per_step[name]`` (N × n, flattened step-major) for name
    in STEP_FIELDS, then ``per_joint[name]`` for name in PROBLEM_FIELDS."""
    return np.concatenate([[dt], x0, bias,
                           *(np.asarray(per_step[name], dtype=np.float64).ravel() for name in STEP_FIELDS),
                           *(np.asarray(per_joint[name], dtype=np.float64) for name in PROBLEM_FIELDS)])
