"""On-line weight adaptation for a changing payload (the paper's "adaptation mechanism that allows the weights of
the MPC to be modified on-line"; the paper gives no law, so this one is ours).

The law, per joint j, once per control period of length dt:

1. Evidence of unmodelled dynamics, filtered with a first-order low-pass of time constant ``tau`` (α = dt/tau):

   - one-step prediction error of the model, in velocity, filtered *signed*: ē_j ← ē_j + α((q̇_j − q̂̇_j) − ē_j),
     used as |ē_j|, where q̂̇ is what the controller predicted one period ago for now (the payload's gravity shows
     up first as a velocity error, always of the same sign; the model's errors during a fast transient change sign
     from period to period and average out — filtering |error| instead made every joint's gain saturate during
     every large move, payload or not, and the stiffer loop rang against the one-period command delay);
   - steady tracking error: s̄_j ← s̄_j + α(σ_j − s̄_j), with σ_j = |r_j − q_j| while the joint is nearly still
     (|q̇_j| < ``still_velocity``) and near its reference (|r_j − q_j| < ``steady_window``), else 0 (an error that
     persists at rest is what integral action is for; a transient error while moving is not, nor is the start of a
     step: the arm is at rest then, a whole step away, and with the one-period command delay it stays at rest for
     the first period — counted, that saturated every joint's gain at every step).

2. Normalised indicator z_j = max(|ē_j| / ``pred_error_threshold``_j, s̄_j / ``steady_error_threshold``_j).

3. A log-gain ℓ_j (a_j = exp ℓ_j ≥ 1) integrates the excess and leaks back when the evidence vanishes:

   ℓ_j ← clip(ℓ_j + dt·γ_up·min(z_j − 1, ``z_cap``), 0, ln ``max_gain``)   if z_j > 1
   ℓ_j ← max(ℓ_j − dt·γ_down, 0)                                           otherwise

4. Weights used by the MPC: P_j = a_j·P0_j (integral weight) and Q1_j = a_j^β·Q1_0_j (position weight,
   β = ``q1_exponent``); Q2 and R keep their base values. So the gain is bounded (1 ≤ a_j ≤ max_gain), grows at
   most at rate γ_up·z_cap per second in log terms, and returns to the base weights within ln(max_gain)/γ_down
   seconds once the payload is gone.

A heavier payload that the model does not know gives a persistent sag (steady error) and a one-step velocity
misprediction; raising P speeds up the integral action that removes the sag, raising Q1 stiffens the tracking.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from reach_nnmpc.mpc.memory import AdaptationState
from reach_nnmpc.mpc.problem import Weights

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class AdaptationConfig:
    tau: float = 0.5
    """Filter time constant of the evidence [s]."""
    pred_error_threshold: tuple[float, ...] = (0.15, 0.15, 0.2, 0.15)
    """One-step velocity prediction error that counts as normal [rad/s]: about 2× the shipped model's held-out
    one-step RMSE (0.06–0.09 rad/s; the measured velocity is quantised to 0.035 rad/s)."""
    steady_error_threshold: tuple[float, ...] = (0.01, 0.01, 0.01, 0.01)
    """Steady tracking error that counts as normal [rad]."""
    still_velocity: float = 0.05
    """|q̇| below which a joint counts as at rest [rad/s]."""
    steady_window: float = 0.1
    """|r − q| below which an error at rest counts as a steady error [rad] (gates the weight law's evidence only)."""
    gamma_up: float = 1.0
    """Growth rate of ln(gain) per unit of excess indicator [1/s]."""
    gamma_down: float = 0.2
    """Decay rate of ln(gain) when the evidence is below threshold [1/s]."""
    z_cap: float = 3.0
    max_gain: float = 4.0
    q1_exponent: float = 0.5

    def __post_init__(self) -> None:
        for name in ("tau", "still_velocity", "steady_window", "gamma_up", "gamma_down", "z_cap"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"adaptation {name} must be a positive number, got {value!r}")
        if not (math.isfinite(self.max_gain) and self.max_gain >= 1.0):
            raise ValueError(f"adaptation max_gain must be >= 1, got {self.max_gain!r}")
        if not (math.isfinite(self.q1_exponent) and self.q1_exponent >= 0):
            raise ValueError(f"adaptation q1_exponent must be >= 0, got {self.q1_exponent!r}")
        for name in ("pred_error_threshold", "steady_error_threshold"):
            values = getattr(self, name)
            if not values or any(not (math.isfinite(v) and v > 0) for v in values):
                raise ValueError(f"adaptation {name} must be positive numbers, got {values!r}")


@dataclass(frozen=True)
class AdaptationInput:
    """What the law sees each period (arrays per joint)."""

    dt: float
    q: FloatArray
    dq: FloatArray
    r_q: FloatArray
    predicted: FloatArray | None
    """The state [q, q̇] the controller predicted one period ago for now (None on the first period)."""


@dataclass
class WeightAdaptation:
    """The law above; ``update(base, obs)`` returns the weights for this period. ``gain`` is a_j."""

    config: AdaptationConfig = field(default_factory=AdaptationConfig)

    def __post_init__(self) -> None:
        self._log_gain: FloatArray | None = None
        self._pred_err: FloatArray | None = None
        self._steady_err: FloatArray | None = None

    def reset(self) -> None:
        self._log_gain = self._pred_err = self._steady_err = None

    def state(self) -> AdaptationState:
        """A copy of the law's filters and log-gains (the controller's memory holds it)."""
        def copy(a: FloatArray | None) -> FloatArray | None:
            return None if a is None else a.copy()

        return AdaptationState(copy(self._log_gain), copy(self._pred_err), copy(self._steady_err))

    def set_state(self, state: AdaptationState) -> None:
        """Load a ``state()`` (copies)."""
        def copy(a: FloatArray | None) -> FloatArray | None:
            return None if a is None else np.array(a, dtype=np.float64).reshape(-1)

        self._log_gain, self._pred_err, self._steady_err = (copy(state.log_gain), copy(state.pred_error),
                                                            copy(state.steady_error))

    @property
    def gain(self) -> FloatArray:
        return np.ones(0) if self._log_gain is None else np.exp(self._log_gain)

    @property
    def evidence(self) -> dict[str, list[float]]:
        return {"pred_error": [] if self._pred_err is None else self._pred_err.tolist(),
                "steady_error": [] if self._steady_err is None else self._steady_err.tolist()}

    def _thresholds(self, values: tuple[float, ...], n: int) -> FloatArray:
        arr = np.asarray(values, dtype=np.float64)
        if arr.size == n:
            return arr
        return np.full(n, float(arr[0]) if arr.size == 1 else float(np.mean(arr)))

    def update(self, base: Weights, obs: AdaptationInput) -> Weights:
        cfg = self.config
        n = obs.q.size
        if self._log_gain is None or self._log_gain.size != n:
            self._log_gain = np.zeros(n)
            self._pred_err = np.zeros(n)
            self._steady_err = np.zeros(n)
        assert self._pred_err is not None and self._steady_err is not None
        dt = float(obs.dt)
        alpha = min(1.0, dt / cfg.tau)
        if obs.predicted is not None:
            pred_dq = np.asarray(obs.predicted, dtype=np.float64)[n:2 * n]
            self._pred_err += alpha * ((obs.dq - pred_dq) - self._pred_err)
        err = np.abs(obs.r_q - obs.q)
        still = (np.abs(obs.dq) < cfg.still_velocity) & (err < cfg.steady_window)
        sigma = np.where(still, err, 0.0)
        self._steady_err += alpha * (sigma - self._steady_err)
        z = np.maximum(np.abs(self._pred_err) / self._thresholds(cfg.pred_error_threshold, n),
                       self._steady_err / self._thresholds(cfg.steady_error_threshold, n))
        grow = dt * cfg.gamma_up * np.minimum(z - 1.0, cfg.z_cap)
        self._log_gain = np.where(z > 1.0, self._log_gain + grow, self._log_gain - dt * cfg.gamma_down)
        self._log_gain = np.clip(self._log_gain, 0.0, math.log(cfg.max_gain))
        gain = np.exp(self._log_gain)
        return base.scaled(q1=gain ** cfg.q1_exponent, p=gain)
