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

The reference may differ per step (r_q,k, r_q̇,k: a trajectory sampled at the predicted states' times,
N × n); a constant reference is the same row N times (the paper's case).

Our reading of the paper's integral term ``P(t) Σ_{t0}^{t} e_t Δl``: e is the position error r_q − q and Δl the
integration step (= dt). The sum runs from t0 — the moment the current reference was set — to the end of the
prediction: the measured part is the controller's running integral ``I_past`` (carried between periods, clamped for
anti-windup), and the horizon continues it with the predicted errors. The paper writes it linearly, but a linear term
in a signed error has no minimum, so it is taken as a quadratic in the weighted norm like the other terms, and
summed over the horizon like them. The effect is integral action: a persistent error (an unmodelled payload) grows
I_past, and the optimum then asks the model for an overshoot of the other sign, i.e. more torque, until the
measured error vanishes.

The model is evaluated at the command plus the input disturbance d (n,) [N·m] (``set_state(..., disturbance=d)``,
constant over the horizon, zero by default) minus a damping β (n,) [N·m·s/rad] times the step's velocity
(``damping=β``, zero by default): x_{k+1} = model.step(x_k, u_k + d − β⊙q̇_k) + bias. The bounds stay on u (the
command), not on the model's input. (A command that lags the measured state — ``delay_steps``,
``delay_fraction`` — is the controller's business: it moves x_0 to where the arm is when u_0 takes effect,
controller.py.)

Constraints: q_min + margin ≤ q_k ≤ q_max − margin for k = 1..N, all 2·N·n of them returned by one vectorised
function as margins g(v) ≥ 0: ``[q_k − q_lo (N·n, k-major), q_hi − q_k (N·n)]``. One rollout per v is cached, so the
solver's separate calls for cost and constraints at the same point cost one rollout.

One definition: the rollout, this cost, the margins and their exact derivatives (forward sensitivities through the
MLP: the cost gradient, the constraint Jacobian ±∂q_k/∂v and the Gauss-Newton Hessian) are computed by the
compiled ``kernel.PlanKernel`` only — this module packs the problem for it and chains its derivatives (taken with
respect to the block torques) to the scaled variables v by the factor s. The tests hold the kernel to a numpy
oracle of the formula above (``test/cost_oracle.py``) and to finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from reach_nnmpc.model.fast import FastMLP
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.kernel import PlanKernel, compilable, derivatives_scaled, evaluate_scaled, pack_problem

FloatArray = npt.NDArray[np.float64]

StepModel = FastMLP
"""The model the problem compiles (its ``folded`` weights view) and the controller steps through the delay."""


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


@dataclass(frozen=True)
class Derivatives:
    """An evaluation with its exact first derivatives in the scaled variables v (and optionally the
    Gauss-Newton Hessian 2·Σ RᵀR of the cost's residuals, positive semi-definite)."""

    evaluation: Evaluation
    gradient: FloatArray
    """∂J/∂v (B·n,)."""
    jacobian: FloatArray
    """∂g/∂v (2·N·n × B·n) of the margins g."""
    hessian: FloatArray | None = None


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
        block_of_step = np.repeat(np.arange(self.n_blocks), lengths)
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
        self.disturbance: FloatArray = np.zeros(n)
        self.damping: FloatArray = np.zeros(n)
        self.weights = Weights.from_config(config)
        if not compilable(model):
            raise ValueError(f"the MPC problem needs a FastMLP model (compiled by mpc/kernel.py), got {model!r}")
        self.kernel = PlanKernel(model, self.horizon, block_of_step)
        self._packed: FloatArray = np.zeros(self.kernel.problem_size)
        self.nfev = 0
        self.ngev = 0
        self._cache_key: bytes | None = None
        self._cache: Evaluation | None = None
        self._gcache_key: bytes | None = None
        self._gcache: Derivatives | None = None
        self.set_state(self.x0, self.r_q)

    # --- set-up --------------------------------------------------------------------------------------------------
    def set_state(self, x0: npt.ArrayLike, r_q: npt.ArrayLike, r_dq: npt.ArrayLike | None = None,
                  u_prev: npt.ArrayLike | None = None, integral: npt.ArrayLike | None = None,
                  weights: Weights | None = None, bias: npt.ArrayLike | None = None,
                  disturbance: npt.ArrayLike | None = None, damping: npt.ArrayLike | None = None) -> None:
        """``bias`` (2n,): an additive correction of every predicted step, x_{k+1} = step(x_k, u_k + d) + bias
        (the controller's optional model-error correction; zero by default). ``disturbance`` d (n,) [N·m]: an
        input-disturbance torque, constant over the horizon, that the model sees added to the command (u_k + d);
        zero by default. ``damping`` β (n,) [N·m·s/rad]: damping the model lacks, −β⊙q̇_k added to the model's input
        at every step (the estimator's, mpc/disturbance.py); zero by default. The torque bounds stay on the
        command."""
        n = self.n_joints
        self.x0 = finite_vector(x0, 2 * n, "x0")
        self.r_q = reference_rows(r_q, self.horizon, n, "r_q")
        self.r_dq = np.zeros((self.horizon, n)) if r_dq is None else reference_rows(r_dq, self.horizon, n, "r_dq")
        self.u_prev = np.zeros(n) if u_prev is None else finite_vector(u_prev, n, "u_prev")
        self.integral = np.zeros(n) if integral is None else finite_vector(integral, n, "integral")
        self.bias = np.zeros(2 * n) if bias is None else finite_vector(bias, 2 * n, "bias")
        self.disturbance = np.zeros(n) if disturbance is None else finite_vector(disturbance, n, "disturbance")
        self.damping = np.zeros(n) if damping is None else finite_vector(damping, n, "damping")
        if weights is not None:
            self.weights = weights
        w = self.weights
        self._packed = pack_problem(self.dt, self.x0, self.bias, self.disturbance, {"r_q": self.r_q, "r_dq": self.r_dq},
                                    {"u_prev": self.u_prev, "integral": self.integral, "p": w.p, "q1": w.q1,
                                     "q2": w.q2, "r": w.r, "q_lo": self.q_lo, "q_hi": self.q_hi,
                                     "damping": self.damping})
        self.nfev = 0
        self.ngev = 0
        self._cache_key = self._gcache_key = None
        self._cache = self._gcache = None

    @property
    def blocking_matrix(self) -> FloatArray:
        """M (N × B): u_k = c + s·(M v)_k (the identity without move blocking)."""
        return self._m

    @property
    def packed(self) -> FloatArray:
        """The per-period problem vector the compiled kernel reads (``kernel.pack_problem``)."""
        return self._packed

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
    def check_variables(self, v: npt.ArrayLike) -> FloatArray:
        """v as a contiguous float64 vector of the problem's ``n_vars`` values, or a ValueError: the compiled kernel
        indexes it without bounds checks, so a wrong size must never reach it."""
        v_arr = np.ascontiguousarray(v, dtype=np.float64)
        if v_arr.shape != (self.n_vars,):
            raise ValueError(f"MPC variables: expected {self.n_vars} values ({self.n_blocks} blocks × "
                             f"{self.n_joints} joints, horizon {self.horizon}), got shape {v_arr.shape}")
        return v_arr

    def evaluate(self, v: npt.ArrayLike) -> Evaluation:
        """Rollout, cost and margins at v (cached for the last point)."""
        v_arr = self.check_variables(v)
        key = v_arr.tobytes()
        if key == self._cache_key and self._cache is not None:
            return self._cache
        if key == self._gcache_key and self._gcache is not None:
            return self._gcache.evaluation
        self.nfev += 1
        k = self.kernel
        states = np.empty((self.horizon + 1, 2 * self.n_joints))
        margins = np.empty(2 * self.horizon * self.n_joints)
        cost = evaluate_scaled(k.net, k.sizes, k.activation, self._packed, k.block, self.u_center, self.u_half, v_arr,
                               states, margins)
        result = Evaluation(states, cost if np.isfinite(cost) else float("inf"), margins)
        self._cache_key, self._cache = key, result
        return result

    def derivatives(self, v: npt.ArrayLike, hessian: bool = False) -> Derivatives:
        """Evaluation, ∂J/∂v, ∂g/∂v and (if ``hessian``) the Gauss-Newton Hessian at v, by forward sensitivities
        (cached for the last point; a cached point without the Hessian is recomputed when one is asked for)."""
        v_arr = self.check_variables(v)
        key = v_arr.tobytes()
        cached = self._gcache
        if key == self._gcache_key and cached is not None and (cached.hessian is not None or not hessian):
            return cached
        k, n = self.kernel, self.n_vars
        states = np.empty((self.horizon + 1, 2 * self.n_joints))
        margins = np.empty(2 * self.horizon * self.n_joints)
        grad = np.empty(n)
        jac = np.empty((margins.size, n))
        hess = np.empty((n, n) if hessian else (0, 0))
        cost = derivatives_scaled(k.net, k.sizes, k.activation, self._packed, k.block, self.u_center, self.u_half,
                                  v_arr, states, margins, grad, jac, hess)
        self.nfev += 1
        self.ngev += 1
        result = Derivatives(Evaluation(states, cost if np.isfinite(cost) else float("inf"), margins),
                             grad, jac, hess if hessian else None)
        self._gcache_key, self._gcache = key, result
        return result

    def evaluate_with_derivatives(self, v: npt.ArrayLike) -> tuple[Evaluation, FloatArray, FloatArray]:
        """(evaluation, ∂J/∂v (B·n,), ∂g/∂v (2·N·n × B·n)) at v."""
        d = self.derivatives(v)
        return d.evaluation, d.gradient, d.jacobian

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
