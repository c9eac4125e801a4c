"""The NNMPC optimisation problem of one control period: the seed paper's cost, bounds and joint limits.

Decision variables: the N torque vectors u_0 … u_{N−1} (u_k is applied over [t_k, t_{k+1}]), scaled to
v = (u − c)/s ∈ [−1, 1]^(N·n) with c = (u_max + u_min)/2 and s = (u_max − u_min)/2 (v = u/u_max for symmetric
bounds). The torque bounds are the box v ∈ [−1, 1]. With move blocking (``MPCConfig.blocks``) consecutive
commands inside a block are equal and v holds one vector per block: u = c + s·(M v), M the N × B 0/1
matrix. States are predicted by the model: x_{k+1} = model.step(x_k, u_k),
x_0 = [q, q̇] measured, x = [q, q̇].

Cost (the paper's eq. costf; all weights diagonal, one value per joint)::

    J = Σ_{k=1..N} ( ‖I_k‖²_P + ‖r_q,k − q_k‖²_Q1 + ‖r_q̇,k − q̇_k‖²_Q2 )  +  Σ_{k=0..N−1} ‖u_k − u_{k−1}‖²_R

    I_k = I_past + Δl · Σ_{i=1..k} (r_q,i − q_i),      u_{−1} = the command applied in the previous period

The reference may differ per step (r_q,k, r_q̇,k: a trajectory sampled at the predicted states' times, N × n);
a constant reference is the same row N times (the paper's case).

Our reading of the paper's integral term ``P(t) Σ_{t0}^{t} e_t Δl``: e is the position error r_q − q and Δl the
integration step (= dt). The sum runs from t0 — the moment the current reference was set — to the end of the
prediction: the measured part is the controller's running integral ``I_past`` (carried between periods, clamped for
anti-windup), and the horizon continues it with the predicted errors. The paper writes it linearly, but a linear term
in a signed error has no minimum, so it is taken as a quadratic in the weighted norm like the other terms, and
summed over the horizon like them. The effect is integral action: a persistent error (an unmodelled payload) grows
I_past, and the optimum then asks the model for an overshoot of the other sign, i.e. more torque, until the
measured error vanishes.

Constraints: q_min + margin ≤ q_k ≤ q_max − margin for k = 1..N, all 2·N·n of them returned by one vectorised
function as margins g(v) ≥ 0: ``[q_k − q_lo (N·n, k-major), q_hi − q_k (N·n)]``. One rollout per v is cached, so the
solver's separate calls for cost and constraints at the same point cost one rollout. For a ReLU ``FastMLP`` the
rollout, cost and margins are one call of the numba-compiled ``kernel.PlanKernel`` (``evaluate`` ~12 µs instead of
~99 µs in numpy); other models take the numpy path (``model.step`` per step, then ``_terms``), and the tests hold
the two equal to 1e-12.

Exact derivatives by forward sensitivities (nnmpc-solvers.md §B): with (x_{k+1}, A_k, B_k) = model.step_jacobian,
S_{k+1} = A_k S_k + B_k E_k, S_0 = 0, where S_k = ∂x_k/∂u (2n × N·n) and E_k selects u_k. The cost gradient
accumulates ∂J/∂x_k · S_k (the integral term through a reverse cumulative sum) plus the Δu terms, and the
constraint Jacobian is ±(position rows of S_k). Both are chained to v by the factor s. With ReLU networks this is
the derivative almost everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from reach_nnmpc.mpc.config import MPCConfig

try:  # numba is a pinned dependency; without it (a broken install) the numpy path still controls the arm
    from reach_nnmpc.mpc.kernel import PlanKernel, compilable, pack_problem
except ImportError:  # pragma: no cover - exercised only on a machine without numba
    PlanKernel = None  # type: ignore[assignment,misc]

FloatArray = npt.NDArray[np.float64]


class StepModel(Protocol):
    """What the problem needs from the model (``reach_nnmpc.model.fast.FastMLP`` provides it)."""

    joint_names: tuple[str, ...]
    dt: float

    def step(self, x: npt.ArrayLike, u: npt.ArrayLike) -> FloatArray: ...

    def step_jacobian(self, x: npt.ArrayLike, u: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]: ...


@dataclass(frozen=True)
class Weights:
    """Diagonal weights of the cost, one value per joint (the paper's Q1(t), Q2(t), R(t), P(t))."""

    q1: FloatArray
    q2: FloatArray
    r: FloatArray
    p: FloatArray

    @classmethod
    def from_config(cls, config: MPCConfig) -> Weights:
        return cls(config.array("q1"), config.array("q2"), config.array("r"), config.array("p"))

    def scaled(self, q1: npt.ArrayLike = 1.0, q2: npt.ArrayLike = 1.0, r: npt.ArrayLike = 1.0,
               p: npt.ArrayLike = 1.0) -> Weights:
        """Elementwise multiples of these weights."""
        return Weights(self.q1 * np.asarray(q1, dtype=np.float64), self.q2 * np.asarray(q2, dtype=np.float64),
                       self.r * np.asarray(r, dtype=np.float64), self.p * np.asarray(p, dtype=np.float64))


@dataclass(frozen=True)
class Evaluation:
    """One rollout at a point v: predicted states (N+1 × 2n), cost, constraint margins (≥ 0 is feasible)."""

    states: FloatArray
    cost: float
    margins: FloatArray

    @property
    def max_violation(self) -> float:
        """max(0, −min margin) [rad]; NaN/inf states count as infinitely violated."""
        if not np.all(np.isfinite(self.margins)):
            return float("inf")
        return float(max(0.0, -float(np.min(self.margins))))


class MPCProblem:
    """The problem of one period; ``set_state`` loads the measured state, reference and history."""

    def __init__(self, model: StepModel, config: MPCConfig) -> None:
        self.model = model
        self.config = config
        self.horizon = config.horizon
        self.n_joints = config.n_joints
        self.n_vars = config.n_vars
        u_min, u_max = config.array("u_min"), config.array("u_max")
        self.u_center: FloatArray = (u_max + u_min) / 2.0
        self.u_half: FloatArray = (u_max - u_min) / 2.0
        lengths = config.block_lengths
        self.n_blocks = len(lengths)
        # blocking matrix M (N × B): u_k = c + s·(M v)_k; without blocking M = I
        self._m: FloatArray = np.zeros((self.horizon, self.n_blocks))
        row = 0
        for b, length in enumerate(lengths):
            self._m[row:row + length, b] = 1.0
            row += length
        self._m_pinv: FloatArray = np.asarray(np.linalg.pinv(self._m), dtype=np.float64)
        self._identity_blocks = self.n_blocks == self.horizon
        self._s_blocks: FloatArray = np.tile(self.u_half, self.n_blocks)
        self.q_lo: FloatArray = config.array("q_min") + config.limit_margin
        self.q_hi: FloatArray = config.array("q_max") - config.limit_margin
        self.dt = config.dt
        n = self.n_joints
        self.x0: FloatArray = np.zeros(2 * n)
        self.r_q: FloatArray = np.zeros((self.horizon, n))
        """The reference per predicted step (N × n): row k for x_(k+1); a constant reference has equal rows."""
        self.r_dq: FloatArray = np.zeros((self.horizon, n))
        self.u_prev: FloatArray = np.zeros(n)
        self.integral: FloatArray = np.zeros(n)
        self.bias: FloatArray = np.zeros(2 * n)
        self.weights = Weights.from_config(config)
        # plans are evaluated by the compiled kernel for ReLU FastMLPs (kernel.py), else step by step in numpy
        self._kernel = PlanKernel(model, self.horizon) if PlanKernel is not None and compilable(model) else None
        self._packed: FloatArray = np.zeros(0)
        self.nfev = 0
        self.ngev = 0
        self._cache_key: bytes | None = None
        self._cache: Evaluation | None = None
        self._gcache_key: bytes | None = None
        self._gcache: tuple[Evaluation, FloatArray, FloatArray] | None = None

    # --- set-up --------------------------------------------------------------------------------------------------
    def set_state(self, x0: npt.ArrayLike, r_q: npt.ArrayLike, r_dq: npt.ArrayLike | None = None,
                  u_prev: npt.ArrayLike | None = None, integral: npt.ArrayLike | None = None,
                  weights: Weights | None = None, bias: npt.ArrayLike | None = None) -> None:
        """``bias`` (2n,): an additive correction of every predicted step, x_{k+1} = step(x_k, u_k) + bias
        (the controller's optional model-error correction; zero by default)."""
        n = self.n_joints
        self.x0 = finite_vector(x0, 2 * n, "x0")
        self.r_q = reference_rows(r_q, self.horizon, n, "r_q")
        self.r_dq = np.zeros((self.horizon, n)) if r_dq is None else reference_rows(r_dq, self.horizon, n, "r_dq")
        self.u_prev = np.zeros(n) if u_prev is None else finite_vector(u_prev, n, "u_prev")
        self.integral = np.zeros(n) if integral is None else finite_vector(integral, n, "integral")
        self.bias = np.zeros(2 * n) if bias is None else finite_vector(bias, 2 * n, "bias")
        if weights is not None:
            self.weights = weights
        if self._kernel is not None:
            w = self.weights
            self._packed = pack_problem(self.dt, self.x0, self.bias, {"r_q": self.r_q, "r_dq": self.r_dq}, {
                "u_prev": self.u_prev, "integral": self.integral, "p": w.p, "q1": w.q1, "q2": w.q2, "r": w.r,
                "q_lo": self.q_lo, "q_hi": self.q_hi})
        self.nfev = 0
        self.ngev = 0
        self._cache_key = self._gcache_key = None
        self._cache = self._gcache = None

    # --- variable scaling ----------------------------------------------------------------------------------------
    def to_u(self, v: npt.ArrayLike) -> FloatArray:
        """Scaled variables (B·n,) → torques (N × n) [N·m] (B = N without move blocking)."""
        v_arr = np.asarray(v, dtype=np.float64).reshape(self.n_blocks, self.n_joints)
        if not self._identity_blocks:
            v_arr = self._m @ v_arr
        u: FloatArray = self.u_center + self.u_half * v_arr
        return u

    def to_v(self, u: npt.ArrayLike) -> FloatArray:
        """Torques (N × n) → scaled variables (B·n,) (block means), clipped into the box [−1, 1]."""
        u_arr = np.asarray(u, dtype=np.float64).reshape(self.horizon, self.n_joints)
        scaled = (u_arr - self.u_center) / self.u_half
        if not self._identity_blocks:
            scaled = self._m_pinv @ scaled
        v: FloatArray = np.clip(scaled, -1.0, 1.0).ravel()
        return v

    # --- evaluation ----------------------------------------------------------------------------------------------
    def _terms(self, states: FloatArray, u: FloatArray) -> tuple[float, FloatArray, FloatArray, FloatArray,
                                                                 FloatArray, FloatArray]:
        n = self.n_joints
        w = self.weights
        q = states[1:, :n]
        dq = states[1:, n:]
        e = self.r_q - q
        edq = self.r_dq - dq
        integ = self.integral + self.dt * np.cumsum(e, axis=0)
        du = np.diff(np.vstack([self.u_prev[None, :], u]), axis=0)
        cost = float(np.sum(w.p * integ * integ) + np.sum(w.q1 * e * e) + np.sum(w.q2 * edq * edq)
                     + np.sum(w.r * du * du))
        margins = np.concatenate([(q - self.q_lo).ravel(), (self.q_hi - q).ravel()])
        return cost, margins, e, edq, integ, du

    def evaluate(self, v: npt.ArrayLike) -> Evaluation:
        """Rollout, cost and margins at v (cached for the last point)."""
        v_arr = np.ascontiguousarray(v, dtype=np.float64)
        key = v_arr.tobytes()
        if key == self._cache_key and self._cache is not None:
            return self._cache
        if key == self._gcache_key and self._gcache is not None:
            return self._gcache[0]
        u = self.to_u(v_arr)
        self.nfev += 1
        if self._kernel is not None:
            states, cost, margins = self._kernel.evaluate(self._packed, u)
        else:
            states = np.empty((self.horizon + 1, 2 * self.n_joints))
            states[0] = x = self.x0
            for k in range(self.horizon):
                x = self.model.step(x, u[k]) + self.bias
                states[k + 1] = x
            with np.errstate(all="ignore"):
                cost, margins, *_ = self._terms(states, u)
        if not np.isfinite(cost):
            cost = float("inf")
        result = Evaluation(states, cost, margins)
        self._cache_key, self._cache = key, result
        return result

    def evaluate_with_derivatives(self, v: npt.ArrayLike) -> tuple[Evaluation, FloatArray, FloatArray]:
        """(evaluation, ∂J/∂v (N·n,), ∂g/∂v (2·N·n × N·n)) by forward sensitivities (cached for the last point)."""
        v_arr = np.ascontiguousarray(v, dtype=np.float64)
        key = v_arr.tobytes()
        if key == self._gcache_key and self._gcache is not None:
            return self._gcache
        n, big_n = self.n_joints, self.horizon
        m = big_n * n  # sensitivities with respect to every u_k; chained to the blocks at the end
        u = self.to_u(v_arr)
        states = np.empty((big_n + 1, 2 * n))
        sens = np.zeros((big_n + 1, 2 * n, m))  # S_k = ∂x_k/∂u
        states[0] = x = self.x0
        for k in range(big_n):
            x_next, a, b = self.model.step_jacobian(x, u[k])
            sens[k + 1] = a @ sens[k]
            sens[k + 1][:, k * n:(k + 1) * n] += b
            states[k + 1] = x = x_next + self.bias
        self.nfev += 1
        self.ngev += 1
        w = self.weights
        with np.errstate(all="ignore"):
            cost, margins, e, edq, integ, du = self._terms(states, u)
            # ∂J/∂q_k = −2 Q1 e_k − 2 dt Σ_{m ≥ k} P I_m ;  ∂J/∂q̇_k = −2 Q2 edq_k
            p_i = w.p * integ
            rev = np.cumsum(p_i[::-1], axis=0)[::-1]
            gq = -2.0 * w.q1 * e - 2.0 * self.dt * rev
            gdq = -2.0 * w.q2 * edq
            gx = np.hstack([gq, gdq])  # (N, 2n) for k = 1..N
            grad_u = np.einsum("ki,kim->m", gx, sens[1:])
            rdu = 2.0 * w.r * du  # ∂/∂u_k of ‖u_k − u_{k−1}‖²_R is +rdu_k, and of the next term −rdu_{k+1}
            g_du = rdu.copy()
            g_du[:-1] -= rdu[1:]
            grad_u += g_du.ravel()
        sq = sens[1:, :n, :].reshape(big_n * n, m)
        if self._identity_blocks:
            grad_v = grad_u * self._s_blocks
            sq = sq * self._s_blocks[None, :]
        else:
            grad_v = (self._m.T @ grad_u.reshape(big_n, n)).ravel() * self._s_blocks
            sq = np.einsum("ckj,kb->cbj", sq.reshape(-1, big_n, n), self._m).reshape(-1, self.n_vars)
            sq = sq * self._s_blocks[None, :]
        jac = np.vstack([sq, -sq])
        if not np.isfinite(cost):
            cost = float("inf")
        evaluation = Evaluation(states, cost, margins)
        self._gcache_key, self._gcache = key, (evaluation, grad_v, jac)
        return self._gcache

    # --- solver-facing wrappers ----------------------------------------------------------------------------------
    def cost(self, v: npt.ArrayLike) -> float:
        return self.evaluate(v).cost

    def margins(self, v: npt.ArrayLike) -> FloatArray:
        """The 2·N·n joint-limit margins (≥ 0 feasible)."""
        return self.evaluate(v).margins

    def cost_and_gradient(self, v: npt.ArrayLike) -> tuple[float, FloatArray]:
        evaluation, grad, _ = self.evaluate_with_derivatives(v)
        return evaluation.cost, grad

    def margins_jacobian(self, v: npt.ArrayLike) -> FloatArray:
        return self.evaluate_with_derivatives(v)[2]


def reference_rows(a: npt.ArrayLike, rows: int, size: int, name: str) -> FloatArray:
    """A reference as ``rows`` × ``size`` finite values: a constant (``size``,) vector repeated, or the rows given."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim <= 1:
        return np.tile(finite_vector(arr, size, name), (rows, 1))
    if arr.shape != (rows, size):
        raise ValueError(f"{name}: expected {size} values or {rows} × {size} (one row per step), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or inf")
    return arr.copy()


def finite_vector(a: npt.ArrayLike, size: int, name: str) -> FloatArray:
    """``a`` as a float64 vector of ``size`` finite values, or a ValueError naming it."""
    arr = np.asarray(a, dtype=np.float64).reshape(-1)
    if arr.shape != (size,):
        raise ValueError(f"{name}: expected {size} values, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or inf: {arr.tolist()}")
    return arr
