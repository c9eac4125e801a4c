"""``PlanKernel``: the one definition of the NNMPC cost, compiled (numba): rollout, cost, joint-limit margins and,
on request, the exact gradient, the position sensitivities (the constraint Jacobian) and the Gauss-Newton Hessian
of a plan, in a single call.

Why compiled: a solve evaluates a plan 10–120 times, and in numpy one evaluation (7 MLP steps + the cost) is ~100
small array operations for ~5,000 floating-point operations — nearly all interpreter overhead (~99 µs per rollout,
~0.5 ms with the sensitivities). Compiled, a rollout takes a few µs and the derivatives a few tens of µs
(``docs/benchmarks.md`` §Solvers).

What it computes (``problem.py`` documents the cost; ``test/cost_oracle.py`` is the numpy oracle the tests hold
this to):

- the command the model sees over step k: ũ_k = u_k + d − β⊙q̇_k (d the input disturbance, constant over the
  horizon; β the estimated damping the model lacks, per joint, N·m·s/rad);
- x_(k+1) = x_k + offset + scale·tanh(W_L a_(L−1) + b_L) + bias, a_l = act(W_l a_(l−1) + b_l), a_0 = [x_k, ũ_k]
  (``FastMLP.folded``: normalisation folded into W_1; act = ReLU, tanh or softplus);
- J = Σ_k ‖I_k‖²_P + ‖r_q,k − q_k‖²_Q1 + ‖r_q̇,k − q̇_k‖²_Q2 + ‖u_k − u_(k−1)‖²_R,
  I_k = I_past + dt·Σ_(i≤k)(r_q,i − q_i) (the reference per step: a constant one is N equal rows);
- margins [q_k − q_lo (k-major), q_hi − q_k].

Derivatives (with ``want_derivatives``), by forward sensitivities with respect to the block torques w (B × n; with
move blocking, u_k = w_(block(k))): S_0 = 0, S_(k+1) = (I + G_x) S_k + G_u·∂ũ_k/∂w, G = ∂Δ/∂[x, ũ] by the chain
rule back to front (diag(scale·(1−t²)) W_L diag(act′) … W_1); the integral's sensitivity SI_k = SI_(k−1) − dt·S_q;
∂J/∂w accumulates 2·(P I·SI − Q1 e·S_q − Q2 e_q̇·S_q̇ + R Δu·∂Δu/∂w); the Gauss-Newton Hessian 2·Σ ∂ρᵀ∂ρ of the
residuals ρ = (√P I, √Q1 e, √Q2 e_q̇, √R Δu) is accumulated from the same rows. At a ReLU kink the derivative taken is
0 (like torch's), so with ReLU networks this is the derivative almost everywhere.

Entry points: ``plan`` (the kernel itself, in the block torques), ``evaluate_scaled`` / ``derivatives_scaled``
(the same in the solvers' scaled variables v, derivatives chained to v), ``evaluate_folded`` (COBYLA's evaluation:
v from its search variables, the cost and the margins folded per joint and side); ``PlanKernel`` packs a model.

Layout: the network is packed once into one float64 vector (per layer W row-major then b; then the output scale
and offset), its layer sizes into an int64 vector; the per-period data (dt, x_0, bias, d, the reference per step
``STEP_FIELDS``, then ``PROBLEM_FIELDS``) into one vector by ``pack_problem`` (numba's call overhead grows with the
number of array arguments). numba caches the machine code on disk (``cache=True``): only the first run on a machine
pays the compilation (a few s); ``PlanKernel`` triggers it at construction, not in the first control period.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

from reach_nnmpc.model.fast import FAST_ACTIVATIONS, SOFTPLUS_THRESHOLD, FastMLP

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# order of the blocks in the packed problem vector after dt, x0 and bias (2n each) and d (n): the reference per
# step first (STEP_FIELDS, N·n each, step-major: row k is the reference of the predicted state x_(k+1)), then the
# per-joint blocks (PROBLEM_FIELDS, n each)
STEP_FIELDS: tuple[str, ...] = ("r_q", "r_dq")
PROBLEM_FIELDS: tuple[str, ...] = ("u_prev", "integral", "p", "q1", "q2", "r", "q_lo", "q_hi", "damping")
_HEADER = 1  # dt


@njit(cache=True, nogil=True, inline="always")
def _activate(code: int, h: float) -> tuple[float, float]:  # pragma: no cover - compiled
    """(act(h), act′(h)) for the activation ``FAST_ACTIVATIONS[code]``."""
    if code == 0:
        return (h, 1.0) if h > 0.0 else (0.0, 0.0)
    if code == 1:
        t = np.tanh(h)
        return t, 1.0 - t * t
    if h > SOFTPLUS_THRESHOLD:
        return h, 1.0
    return np.log1p(np.exp(h)), 1.0 / (1.0 + np.exp(-h))


@njit(cache=True, nogil=True, fastmath={"contract", "reassoc", "nsz", "arcp"}, error_model="numpy")
def plan(net: FloatArray, sizes: IntArray, activation: int, problem: FloatArray, u: FloatArray,
          block: IntArray, want_derivatives: bool, states: FloatArray, margins: FloatArray, grad: FloatArray,
          sens_q: FloatArray, hess: FloatArray) -> float:  # pragma: no cover - compiled; tested via PlanKernel
    horizon, n = u.shape
    ns = 2 * n
    n_layers = sizes.shape[0] - 1
    width = 0
    for size in sizes:
        width = max(width, size)
    m = (block[horizon - 1] + 1) * n  # derivative columns: the block torques w
    # the packed problem
    dt = problem[0]
    o = _HEADER
    x0 = problem[o:o + ns]
    bias = problem[o + ns:o + 2 * ns]
    dist = problem[o + 2 * ns:o + 2 * ns + n]
    o += 2 * ns + n
    r_q = problem[o:o + horizon * n]  # step-major: r_q[k·n + j] for x_(k+1)
    r_dq = problem[o + horizon * n:o + 2 * horizon * n]
    o += 2 * horizon * n
    u_prev = problem[o:o + n]
    integ = problem[o + n:o + 2 * n].copy()
    wp = problem[o + 2 * n:o + 3 * n]
    wq1 = problem[o + 3 * n:o + 4 * n]
    wq2 = problem[o + 4 * n:o + 5 * n]
    wr = problem[o + 5 * n:o + 6 * n]
    q_lo = problem[o + 6 * n:o + 7 * n]
    q_hi = problem[o + 7 * n:o + 8 * n]
    damping = problem[o + 8 * n:o + 9 * n]
    # network layout: layer l's W at w_at[l] (row-major, sizes[l+1] × sizes[l]), then its b
    w_at = np.empty(n_layers, dtype=np.int64)
    p = 0
    for layer in range(n_layers):
        w_at[layer] = p
        p += sizes[layer + 1] * (sizes[layer] + 1)
    scale = net[p:p + ns]
    offset = net[p + ns:p + 2 * ns]
    # work arrays
    act = np.zeros((n_layers, width))  # a_0 … a_(L−1): the inputs of each layer
    dact = np.zeros((n_layers, width))  # act′ of the hidden layers (row l: of layer l−1's output)
    out = np.empty(ns)
    if want_derivatives:
        sens = np.zeros((ns, m))  # S_k = ∂x_k/∂w
        sens_i = np.zeros((n, m))  # ∂I_k/∂w
        new_sens = np.empty((ns, m))
        chain = np.empty((width, ns))
        chain_next = np.empty((width, ns))
        g_in = np.empty((ns, sizes[0]))
        for c in range(m):
            grad[c] = 0.0
        if hess.shape[0]:
            hess[:, :] = 0.0
    else:
        sens = sens_i = new_sens = chain = chain_next = g_in = np.empty((0, 0))
    for i in range(ns):
        states[0, i] = x0[i]
    cost = 0.0
    for k in range(horizon):
        # the model's input: the state and the command in force over this step
        for i in range(ns):
            act[0, i] = states[k, i]
        for j in range(n):
            act[0, ns + j] = u[k, j] + dist[j] - damping[j] * states[k, n + j]
        for layer in range(n_layers):
            fan_in = sizes[layer]
            fan_out = sizes[layer + 1]
            wl = w_at[layer]
            bl = wl + fan_out * fan_in
            for r in range(fan_out):
                s = net[bl + r]
                row = wl + r * fan_in
                for c in range(fan_in):
                    s += net[row + c] * act[layer, c]
                if layer == n_layers - 1:
                    out[r] = s
                else:
                    value, slope = _activate(activation, s)
                    act[layer + 1, r] = value
                    dact[layer + 1, r] = slope
        for i in range(ns):
            t = np.tanh(out[i])
            states[k + 1, i] = states[k, i] + offset[i] + scale[i] * t + bias[i]
            out[i] = scale[i] * (1.0 - t * t)  # ∂Δ_i/∂(pre-tanh), for the chain below
        if want_derivatives:
            # G = ∂Δ/∂a_0 (ns × sizes[0]), back to front, kept transposed (chain[c, i] = ∂Δ_i/∂a_c): the inner loops
            # then run over the ns outputs, contiguous, for every weight
            last = n_layers - 1
            fan_in = sizes[last]
            wl = w_at[last]
            for c in range(fan_in):
                for i in range(ns):
                    chain[c, i] = out[i] * net[wl + i * fan_in + c] * dact[last, c]
            for layer in range(last - 1, -1, -1):
                fan_in = sizes[layer]
                fan_out = sizes[layer + 1]
                wl = w_at[layer]
                for c in range(fan_in):
                    for i in range(ns):
                        chain_next[c, i] = 0.0
                for r in range(fan_out):
                    row = wl + r * fan_in
                    for c in range(fan_in):
                        w = net[row + c]
                        for i in range(ns):
                            chain_next[c, i] += w * chain[r, i]
                for c in range(fan_in):
                    d = dact[layer, c] if layer > 0 else 1.0
                    for i in range(ns):
                        chain[c, i] = chain_next[c, i] * d
            for i in range(ns):
                for c in range(sizes[0]):
                    g_in[i, c] = chain[c, i]
                # the input's −β⊙q̇_k: G_x's velocity columns take −β_j times G_u's column j
                for j in range(n):
                    g_in[i, n + j] -= damping[j] * g_in[i, ns + j]
            # S_(k+1) = (I + G_x) S_k + G_u ∂ũ_k/∂w, ∂ũ_k/∂w selecting u_k's block
            for i in range(ns):
                for c in range(m):
                    new_sens[i, c] = sens[i, c]
                for a in range(ns):  # row by row: the inner loop runs along contiguous rows
                    gia = g_in[i, a]
                    for c in range(m):
                        new_sens[i, c] += gia * sens[a, c]
            bk = block[k] * n
            for i in range(ns):
                for j in range(n):
                    new_sens[i, bk + j] += g_in[i, ns + j]
            for i in range(ns):
                for c in range(m):
                    sens[i, c] = new_sens[i, c]
        # the cost of step k+1 and the margins
        for j in range(n):
            e = r_q[k * n + j] - states[k + 1, j]
            integ[j] += dt * e
            edq = r_dq[k * n + j] - states[k + 1, n + j]
            du = u[k, j] - (u_prev[j] if k == 0 else u[k - 1, j])
            cost += wp[j] * integ[j] * integ[j] + wq1[j] * e * e + wq2[j] * edq * edq + wr[j] * du * du
            margins[k * n + j] = states[k + 1, j] - q_lo[j]
            margins[horizon * n + k * n + j] = q_hi[j] - states[k + 1, j]
            if want_derivatives:
                for c in range(m):
                    sens_i[j, c] -= dt * sens[j, c]
                    sens_q[k * n + j, c] = sens[j, c]
                    grad[c] += 2.0 * (wp[j] * integ[j] * sens_i[j, c] - wq1[j] * e * sens[j, c]
                                      - wq2[j] * edq * sens[n + j, c])
                # Δu_k = u_k − u_(k−1): +1 on u_k's block, −1 on u_(k−1)'s (they cancel inside a block)
                c_now = block[k] * n + j
                c_before = block[k - 1] * n + j if k > 0 else -1
                if c_now != c_before:
                    grad[c_now] += 2.0 * wr[j] * du
                    if c_before >= 0:
                        grad[c_before] -= 2.0 * wr[j] * du
                if hess.shape[0]:  # the upper triangle; mirrored at the end
                    for a in range(m):
                        pa = 2.0 * wp[j] * sens_i[j, a]
                        qa = 2.0 * wq1[j] * sens[j, a]
                        da = 2.0 * wq2[j] * sens[n + j, a]
                        for c in range(a, m):
                            hess[a, c] += pa * sens_i[j, c] + qa * sens[j, c] + da * sens[n + j, c]
                    if c_now != c_before:
                        hess[c_now, c_now] += 2.0 * wr[j]
                        if c_before >= 0:
                            hess[c_before, c_before] += 2.0 * wr[j]
                            hess[min(c_now, c_before), max(c_now, c_before)] -= 2.0 * wr[j]
    if want_derivatives and hess.shape[0]:
        for a in range(m):
            for c in range(a):
                hess[a, c] = hess[c, a]
    return cost


@njit(cache=True, nogil=True)
def scaled_to_u(v: FloatArray, block: IntArray, center: FloatArray, half: FloatArray,
                u: FloatArray) -> None:  # pragma: no cover - compiled
    """u_k = c + s·v_(block(k)): the scaled block variables v (B·n,) → the plan u (N × n), in place."""
    n = center.shape[0]
    for k in range(block.shape[0]):
        for j in range(n):
            u[k, j] = center[j] + half[j] * v[block[k] * n + j]


@njit(cache=True, nogil=True)
def evaluate_folded(net: FloatArray, sizes: IntArray, activation: int, problem: FloatArray, block: IntArray,
                    center: FloatArray, half: FloatArray, start: FloatArray, scale: FloatArray, z: FloatArray,
                    v: FloatArray, folded: FloatArray) -> float:  # pragma: no cover - compiled
    """The derivative-free solvers' evaluation in one call: v = clip(start + scale·z, −1, 1) (written to ``v``),
    ``plan``'s cost at v, and the margins folded per joint and side to their smallest over the horizon, negated
    (``folded`` (2n,): > 0 violated; +inf for a non-finite rollout)."""
    horizon = block.shape[0]
    n = center.shape[0]
    for i in range(v.shape[0]):
        v[i] = min(max(start[i] + scale[i] * z[i], -1.0), 1.0)
    u = np.empty((horizon, n))
    scaled_to_u(v, block, center, half, u)
    states = np.empty((horizon + 1, 2 * n))
    margins = np.empty(2 * horizon * n)
    empty = np.empty((0, 0))
    cost = plan(net, sizes, activation, problem, u, block, False, states, margins, np.empty(0), empty, empty)
    for side in range(2):
        for j in range(n):
            worst = np.inf
            for k in range(horizon):
                worst = min(worst, margins[side * horizon * n + k * n + j])
            folded[side * n + j] = -worst if np.isfinite(worst) else np.inf
    return cost


@njit(cache=True, nogil=True)
def evaluate_scaled(net: FloatArray, sizes: IntArray, activation: int, problem: FloatArray, block: IntArray,
                    center: FloatArray, half: FloatArray, v: FloatArray, states: FloatArray,
                    margins: FloatArray) -> float:  # pragma: no cover - compiled
    """``plan``'s cost, states and margins at the scaled variables v."""
    u = np.empty((block.shape[0], center.shape[0]))
    scaled_to_u(v, block, center, half, u)
    empty = np.empty((0, 0))
    return plan(net, sizes, activation, problem, u, block, False, states, margins, np.empty(0), empty, empty)


@njit(cache=True, nogil=True)
def derivatives_scaled(net: FloatArray, sizes: IntArray, activation: int, problem: FloatArray, block: IntArray,
                       center: FloatArray, half: FloatArray, v: FloatArray, states: FloatArray, margins: FloatArray,
                       grad: FloatArray, jac: FloatArray, hess: FloatArray) -> float:  # pragma: no cover
    """``plan`` with derivatives at the scaled variables v, chained to v (u-block = c + s·v-block): ∂J/∂v (B·n,),
    the margins' Jacobian ∂g/∂v (2·N·n × B·n) and, when ``hess`` is not empty, the Gauss-Newton Hessian."""
    horizon = block.shape[0]
    n = center.shape[0]
    m = v.shape[0]
    u = np.empty((horizon, n))
    scaled_to_u(v, block, center, half, u)
    sens_q = np.empty((horizon * n, m))
    cost = plan(net, sizes, activation, problem, u, block, True, states, margins, grad, sens_q, hess)
    for c in range(m):
        s = half[c % n]
        grad[c] *= s
        for r in range(horizon * n):
            jac[r, c] = sens_q[r, c] * s
            jac[horizon * n + r, c] = -sens_q[r, c] * s
        for a in range(hess.shape[0]):
            hess[a, c] *= s * half[a % n]
    return cost


def compilable(model: object) -> bool:
    """True for the models ``PlanKernel`` compiles: a ``FastMLP`` (any of ``FAST_ACTIVATIONS``)."""
    return isinstance(model, FastMLP) and model.folded.activation in FAST_ACTIVATIONS


class PlanKernel:
    """The compiled evaluation of plans for one ``FastMLP``, horizon and move blocking.

    ``block_of_step`` (N,): the block index of each step (0, 1, 1, 2, 2, 2, 2 for blocks (1, 2, 4); 0 … N−1
    without blocking); derivatives are taken with respect to the B × n block torques.
    """

    def __init__(self, model: FastMLP, horizon: int, block_of_step: npt.ArrayLike | None = None) -> None:
        if not compilable(model):
            raise ValueError(f"PlanKernel compiles FastMLP models only, got {model!r}")
        folded = model.folded
        parts: list[FloatArray] = []
        for w, b in zip(folded.weights, folded.biases, strict=True):
            parts += [np.ascontiguousarray(w, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64)]
        parts += [folded.output_scale, folded.output_offset]
        self.net: FloatArray = np.concatenate(parts)
        self.sizes: IntArray = np.array([folded.weights[0].shape[1], *(w.shape[0] for w in folded.weights)],
                                        dtype=np.int64)
        self.activation = FAST_ACTIVATIONS.index(folded.activation)
        self.n_joints = n = model.n_joints
        self.horizon = horizon
        blocks = np.arange(horizon) if block_of_step is None else np.asarray(block_of_step, dtype=np.int64)
        if blocks.shape != (horizon,) or blocks[0] != 0 or np.any(np.diff(blocks) < 0) or np.any(np.diff(blocks) > 1):
            raise ValueError(f"block_of_step must count up from 0 in steps of 0 or 1 over {horizon} steps")
        self.block: IntArray = np.ascontiguousarray(blocks, dtype=np.int64)
        self.n_cols = int(blocks[-1] + 1) * n
        # compile (or load from numba's disk cache) now, not inside the first control period
        m, size = self.n_cols, _HEADER + 5 * n + len(STEP_FIELDS) * horizon * n + len(PROBLEM_FIELDS) * n
        packed, v = np.zeros(size), np.zeros(m)
        center, half = np.zeros(n), np.ones(n)
        states, margins = np.empty((horizon + 1, 2 * n)), np.empty(2 * horizon * n)
        evaluate_scaled(self.net, self.sizes, self.activation, packed, self.block, center, half, v, states, margins)
        evaluate_folded(self.net, self.sizes, self.activation, packed, self.block, center, half, v, np.ones(m), v,
                        np.empty(m), np.empty(2 * n))
        derivatives_scaled(self.net, self.sizes, self.activation, packed, self.block, center, half, v, states,
                           margins, np.empty(m), np.empty((margins.size, m)), np.empty((m, m)))
        self.problem_size = size


def pack_problem(dt: float, x0: FloatArray, bias: FloatArray, disturbance: FloatArray,
                 per_step: dict[str, FloatArray],
                 per_joint: dict[str, FloatArray]) -> FloatArray:
    """The vector the kernel reads: the header, x0, bias, d, ``per_step[name]`` (N × n, flattened
    step-major) for name in STEP_FIELDS, then ``per_joint[name]`` for name in PROBLEM_FIELDS."""
    return np.concatenate([[dt], x0, bias, disturbance,
                           *(np.asarray(per_step[name], dtype=np.float64).ravel() for name in STEP_FIELDS),
                           *(np.asarray(per_joint[name], dtype=np.float64) for name in PROBLEM_FIELDS)])
