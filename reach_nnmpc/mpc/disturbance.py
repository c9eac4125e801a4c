"""Offset-free estimation: the unknown load as an input-disturbance torque per joint, estimated by a Kalman filter
on the model's one-step residual (docs/design.md "Offset-free MPC"; Pannocchia & Rawlings 2003).

Augmented model, one control period (t_k → t_(k+1)), x = [q, q̇] (2n), d (n) [N·m]::

    x_(k+1) = f(x_k, ũ_k + d_k) + v_k          f: the MLP, ũ_k: the command that acted over [t_k, t_(k+1)]
    d_(k+1) = d_k + w_k                         w_k ~ N(0, W), v_k ~ N(0, V)

The disturbance enters where the command does, so ∂x_(k+1)/∂d = ∂f/∂u = B_k, the MLP's exact Jacobian
(``FastMLP.step_jacobian``). Everything the model does not know and that acts like a torque — the payload's weight
and buoyancy, a wrong torque-per-amp, the current dead-band, static and viscous friction beyond the model's — is
lumped into d; the MPC predicts with ũ + d̂ over its whole horizon, so it plans the torque that really holds the arm.

The state x is measured (q and q̇ from the arm), so the filter estimates d alone (the augmented Kalman filter with
x measured reduces to this): each period, with the previous measured state x_k, the command ũ_k and the new
measurement x_(k+1),

    prior       d⁻ = d̂,  P⁻ = P + W
    residual    e = x_(k+1) − f(x_k, ũ_k + d⁻),        H = B_k at (x_k, ũ_k + d⁻)
    gain        S = H P⁻ Hᵀ + V,  K = P⁻ Hᵀ S⁻¹
    update      d̂ = d⁻ + K e,  P = (I − K H) P⁻ (I − K H)ᵀ + K V Kᵀ   (Joseph form: stays symmetric PSD)

V lumps the measurement noise of x_k and x_(k+1) and the model's own one-step error, which grows with the joint's
speed and with a step of the command (``noise``: per joint σ² + (c_v·q̇)² + (c_u·Δu)², so the filter listens less
during a fast transient, where the model's error is largest and least like a constant load); W sets how fast the
estimate may move (the filter's bandwidth). A known ``drift`` can be added to the prior (the controller's integral
push for static friction, docs/design.md). There is no window that switches the update off: any constant load is
estimated whatever the size of the tracking error. The estimate is clamped to ±``limit`` (anti-windup against a
hard stop), and P's diagonal to its initial value (a direction the data do not excite — B ≈ 0 where the ReLUs are
dead — cannot grow P without bound).

Optional third block: a damping β (n,) [N·m·s/rad] the model lacks, model input g⊙u + d − β⊙q̇_k, regressor
∂x⁺/∂β = −B·diag(q̇_k) (``damping_*`` settings; off with a zero limit). The randomised plants' viscous friction spans
a factor of 4–8 per joint and the MLP knows only its average; β is observable only while the joint moves, and
differs from g's regressor B·diag(u) whenever speed and command are not proportional. With it, the state is
[d, g, β] and P is 3n × 3n.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

GAIN_MIN = 0.3
"""ĝ ≥ this: the arm answers a torque with at least 30 % of the model's response (the floor of ``gain_range``)."""


class JacobianModel(Protocol):
    """What the estimator needs from the model (``reach_nnmpc.model.fast.FastMLP`` provides it)."""

    def step_jacobian(self, x: npt.ArrayLike, u: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]: ...


@dataclass(frozen=True)
class DisturbanceSettings:
    """The filter's noise model, per joint (E, D, C, B order of the controller)."""

    process_std: tuple[float, ...]
    """σ_w [N·m/√s]: W = diag(σ_w²·dt), how fast d may drift (the bandwidth knob)."""
    noise_q: tuple[float, ...]
    """σ of the one-step residual in position [rad] (V's position diagonal)."""
    noise_dq: tuple[float, ...]
    """σ of the one-step residual in velocity [rad/s] (V's velocity diagonal)."""
    initial_std: tuple[float, ...]
    """σ of d before the first update [N·m]; also the cap on P's diagonal."""
    limit: tuple[float, ...]
    """|d̂_j| ≤ limit_j [N·m]."""
    dt: float
    noise_per_speed: tuple[float, ...] = ()
    """c_v [(rad/s)/(rad/s)]: the residual's σ grows with the joint's speed (() = 0; see ``noise``)."""
    noise_per_torque: tuple[float, ...] = ()
    """c_u [(rad/s)/(N·m)]: ... and with the change of the acting command between periods (() = 0)."""
    gain_process_std: tuple[float, ...] = ()
    """σ [1/√s] of the random walk of the input gain g (() or 0: g is not estimated and stays 1)."""
    gain_initial_std: tuple[float, ...] = ()
    """σ of g before the first update (() or 0: not estimated)."""
    gain_range: tuple[float, float] = (GAIN_MIN, 3.0)
    """g is clamped to this range."""
    damping_process_std: tuple[float, ...] = ()
    """σ [N·m·s/rad/√s] of the random walk of the damping β the model lacks (() or 0 with a 0 prior: not
    estimated, β stays 0)."""
    damping_initial_std: tuple[float, ...] = ()
    """σ of β before the first update [N·m·s/rad] (() or 0: not estimated)."""
    damping_limit: tuple[float, ...] = ()
    """|β̂_j| ≤ damping_limit_j [N·m·s/rad] (() = 0: β stays 0)."""

    def __post_init__(self) -> None:
        n = len(self.process_std)
        for name in ("process_std", "noise_q", "noise_dq", "initial_std", "limit", "noise_per_speed",
                     "noise_per_torque", "gain_process_std", "gain_initial_std", "damping_process_std",
                     "damping_initial_std", "damping_limit"):
            values = getattr(self, name)
            if name.startswith(("noise_per", "gain_", "damping_")) and not values:
                continue
            if len(values) != n:
                raise ValueError(f"disturbance {name} has {len(values)} values, expected {n}")
            if any(not (math.isfinite(v) and v >= 0) for v in values):
                raise ValueError(f"disturbance {name} must be finite and >= 0, got {values!r}")
        for name in ("noise_q", "noise_dq", "initial_std"):
            if any(v <= 0 for v in getattr(self, name)):
                raise ValueError(f"disturbance {name} must be > 0, got {getattr(self, name)!r}")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"disturbance dt must be > 0, got {self.dt!r}")
        lo, hi = self.gain_range
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= 1.0 <= hi):
            raise ValueError(f"disturbance gain_range must hold 1 inside (0, inf), got {self.gain_range!r}")

    @property
    def n_joints(self) -> int:
        return len(self.process_std)


@dataclass(frozen=True)
class DisturbanceUpdate:
    """One filter step: the new estimate (d, input gain g, damping β) and covariance (over [d, g], or [d, g, β]
    when β is estimated), the residual before the update (2n) and the Kalman gain."""

    d: FloatArray
    g: FloatArray
    cov: FloatArray
    residual: FloatArray
    gain: FloatArray
    damping: FloatArray


class DisturbanceEstimator:
    """The filter of the module docstring, as a function of its state: ``update(d, g, cov, ..., damping=β)`` returns
    the next (d, g, cov, β); the state itself lives in the controller's memory (``memory.ControllerMemory``)."""

    def __init__(self, model: JacobianModel, settings: DisturbanceSettings) -> None:
        self.model = model
        self.settings = settings
        n = settings.n_joints
        gain_w = np.asarray(settings.gain_process_std or (0.0,) * n, dtype=np.float64)
        gain_p0 = np.asarray(settings.gain_initial_std or (0.0,) * n, dtype=np.float64)
        self.estimates_gain = bool(np.any(gain_p0 > 0) or np.any(gain_w > 0))
        self._damping_limit = np.asarray(settings.damping_limit or (0.0,) * n, dtype=np.float64)
        # a joint whose β is clamped to 0 gets no β state either (it would soak up part of d's and g's updates)
        free = self._damping_limit > 0
        damp_w = np.where(free, np.asarray(settings.damping_process_std or (0.0,) * n, dtype=np.float64), 0.0)
        damp_p0 = np.where(free, np.asarray(settings.damping_initial_std or (0.0,) * n, dtype=np.float64), 0.0)
        # β is a block of the state only when it is estimated: without it, the covariance stays 2n × 2n
        self.estimates_damping = bool(np.any(damp_p0 > 0) or np.any(damp_w > 0))
        walks = [np.asarray(settings.process_std, dtype=np.float64), gain_w]
        priors = [np.asarray(settings.initial_std, dtype=np.float64), gain_p0]
        if self.estimates_damping:
            walks.append(damp_w)
            priors.append(damp_p0)
        self._w = np.diag(np.square(np.concatenate(walks)) * settings.dt)
        self._sigma_q = np.asarray(settings.noise_q, dtype=np.float64)
        self._sigma_dq = np.asarray(settings.noise_dq, dtype=np.float64)
        self._per_speed = np.asarray(settings.noise_per_speed or (0.0,) * n, dtype=np.float64)
        self._per_torque = np.asarray(settings.noise_per_torque or (0.0,) * n, dtype=np.float64)
        self._v = np.diag(np.square(np.concatenate([self._sigma_q, self._sigma_dq])))
        self._p0 = np.square(np.concatenate(priors))
        self._limit = np.asarray(settings.limit, dtype=np.float64)
        self._gain_lo, self._gain_hi = settings.gain_range
        self._eye = np.eye(self._p0.size)

    def initial_cov(self) -> FloatArray:
        """P before the first update: diag(initial_std², gain_initial_std²[, damping_initial_std²]), 2n × 2n over
        [d, g] (3n × 3n over [d, g, β] when β is estimated)."""
        return np.diag(self._p0)

    def noise(self, x_prev: FloatArray, x_meas: FloatArray, command_change: FloatArray | None) -> FloatArray:
        """V (2n × 2n, diagonal): per joint σ_dq² + (c_v·q̇)² + (c_u·Δu)² on the velocity row, q̇ the larger speed
        at the period's two ends, and the position row's σ_q² scaled by the same factor (the model's one-step error
        grows with speed and with a torque step, ``bench/disturbance_noise.py``)."""
        n = self._sigma_q.size
        dq = np.maximum(np.abs(x_prev[n:2 * n]), np.abs(x_meas[n:2 * n]))
        du = np.zeros(n) if command_change is None else np.abs(command_change)
        var_dq = np.square(self._sigma_dq) + np.square(self._per_speed * dq) + np.square(self._per_torque * du)
        var_q = np.square(self._sigma_q) * var_dq / np.square(self._sigma_dq)
        v: FloatArray = np.diag(np.concatenate([var_q, var_dq]))
        return v

    def update(self, d: npt.ArrayLike, g: npt.ArrayLike, cov: npt.ArrayLike, x_prev: npt.ArrayLike,
               u_acting: npt.ArrayLike, x_meas: npt.ArrayLike, drift: npt.ArrayLike | None = None,
               command_change: npt.ArrayLike | None = None, damping: npt.ArrayLike | None = None,
               ) -> DisturbanceUpdate:
        """One period from (d, g, cov): ``x_prev`` the measured state at t_k, ``u_acting`` the command the arm had
        over [t_k, t_(k+1)] (the committed one), ``x_meas`` the measured state at t_(k+1); the model input was
        g⊙u + d − β⊙q̇_k (``damping`` β, zero when not given). ``drift`` (n,) a known change of d over the period
        added to the prior (the controller's integral push); ``command_change`` (n,) how much the acting command
        changed from the period before (for V)."""
        n = self.settings.n_joints
        d0 = np.asarray(d, dtype=np.float64)
        g0 = np.asarray(g, dtype=np.float64)
        beta0 = np.zeros(n) if damping is None else np.asarray(damping, dtype=np.float64)
        if drift is not None:
            d0 = np.clip(d0 + np.asarray(drift, dtype=np.float64), -self._limit, self._limit)
        x0 = np.asarray(x_prev, dtype=np.float64)
        u = np.asarray(u_acting, dtype=np.float64)
        x1 = np.asarray(x_meas, dtype=np.float64)
        dq0 = x0[n:2 * n]
        prior = np.asarray(cov, dtype=np.float64) + self._w
        x_pred, _, b = self.model.step_jacobian(x0, g0 * u + d0 - beta0 * dq0)
        residual = x1 - np.asarray(x_pred, dtype=np.float64)
        if not (np.all(np.isfinite(residual)) and np.all(np.isfinite(b))):
            # a broken prediction must not poison the estimate: keep it, let the prior widen (capped)
            return DisturbanceUpdate(d0.copy(), g0.copy(), self._capped(prior), np.full(x1.shape, np.nan),
                                     np.zeros((self._p0.size, x1.size)), beta0.copy())
        # ∂x⁺/∂d = B, ∂x⁺/∂g = B·diag(u), ∂x⁺/∂β = −B·diag(q̇_k)
        blocks = [b, b * u[None, :]] + ([-b * dq0[None, :]] if self.estimates_damping else [])
        h = np.hstack(blocks)
        v = self.noise(x0, x1, None if command_change is None else np.asarray(command_change, dtype=np.float64))
        s = h @ prior @ h.T + v
        gain: FloatArray = np.asarray(np.linalg.solve(s, h @ prior).T, dtype=np.float64)  # P⁻Hᵀ S⁻¹ (S, P⁻ symmetric)
        step = gain @ residual
        d1 = np.clip(d0 + step[:n], -self._limit, self._limit)
        g1 = np.clip(g0 + step[n:2 * n], self._gain_lo, self._gain_hi)
        beta1 = beta0.copy()
        if self.estimates_damping:
            beta1 = np.clip(beta0 + step[2 * n:3 * n], -self._damping_limit, self._damping_limit)
        i_kh = self._eye - gain @ h
        cov1 = i_kh @ prior @ i_kh.T + gain @ v @ gain.T
        return DisturbanceUpdate(d1, g1, self._capped(0.5 * (cov1 + cov1.T)), residual, gain, beta1)

    def _capped(self, cov: FloatArray) -> FloatArray:
        """Scale rows and columns so that no variance exceeds its initial value (keeps P symmetric PSD)."""
        diag = np.diag(cov)
        scale = np.sqrt(np.minimum(1.0, self._p0 / np.maximum(diag, 1e-300)))
        capped: FloatArray = cov * scale[:, None] * scale[None, :]
        return capped


