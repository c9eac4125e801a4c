"""Baseline: an independent PID per joint, output clamped to the MPC's torque bounds.

u = Kp·(r − q) + Ki·∫(r − q) dt − Kd·q̇  [+ gravity feed-forward g(q) when a callable is given]

- The derivative acts on the measured velocity (−Kd·q̇, reference velocity 0), so a step in r gives no kick.
- Anti-windup by conditional integration: the integral is not advanced while the output is saturated in the
  direction the error would push it or while |r − q| ≥ ``i_window`` (a large move), and it is clamped to
  ±``i_limit`` [rad·s].
- ``gravity`` (optional) turns it into a gravity-compensated PD(+I): any callable q → torque, e.g. the unloaded
  simulator's static holding torque. The payload stays unknown to it, as to the MPC.

Default gains (``PIDGains.default()``), tuned on the unloaded MuJoCo arm in the tier-2 closed loop (step
[1.2, 1.3, 1.1, 1.1] → [1.7, 1.8, 1.6, 1.6] rad): starting from the LSU simulators' Kp = [10, 10, 10, 2],
Kd = [1, 1, 1, 1] (``LSU_KP``/``LSU_KD``; with Ki = [5, 5, 5, 1] E, D and B never settled: the current dead-band
and Coulomb friction leave a 0.04–0.1 rad sag), raised to Kp = [30, 30, 15, 4], Ki = [40, 40, 20, 4],
Kd = [2, 2, 1.5, 0.3] (N·m/rad, N·m/(rad·s), N·m·s/rad), i_window 0.1 rad, i_limit 0.5 rad·s: every joint within
2 % in < 2 s unloaded, overshoot ≤ 2 %.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from reach_nnmpc.mpc.config import MPCConfig

FloatArray = npt.NDArray[np.float64]

DEFAULT_KP: tuple[float, ...] = (30.0, 30.0, 15.0, 4.0)
DEFAULT_KI: tuple[float, ...] = (40.0, 40.0, 20.0, 4.0)
DEFAULT_KD: tuple[float, ...] = (2.0, 2.0, 1.5, 0.3)
LSU_KP: tuple[float, ...] = (10.0, 10.0, 10.0, 2.0)
LSU_KD: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)


@dataclass(frozen=True)
class PIDGains:
    kp: tuple[float, ...]
    ki: tuple[float, ...]
    kd: tuple[float, ...]
    u_min: tuple[float, ...]
    u_max: tuple[float, ...]
    i_limit: float = 0.5
    i_window: float = 0.1
    """The integral advances only while |r − q| < i_window [rad] (no wind-up during a large move)."""

    def __post_init__(self) -> None:
        n = len(self.kp)
        for name in ("ki", "kd", "u_min", "u_max"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"PID {name} has {len(getattr(self, name))} values for {n} joints")
        for name in ("kp", "ki", "kd"):
            if any(not np.isfinite(g) or g < 0 for g in getattr(self, name)):
                raise ValueError(f"PID gains must be finite and >= 0: {name} = {getattr(self, name)}")
        if any(not lo < hi for lo, hi in zip(self.u_min, self.u_max, strict=True)):
            raise ValueError("PID torque bounds need u_min < u_max")
        if not (np.isfinite(self.i_limit) and self.i_limit > 0):
            raise ValueError(f"PID i_limit must be positive, got {self.i_limit}")
        if not (np.isfinite(self.i_window) and self.i_window > 0):
            raise ValueError(f"PID i_window must be positive, got {self.i_window}")

    @classmethod
    def default(cls, config: MPCConfig | None = None, kp: Sequence[float] = DEFAULT_KP,
                ki: Sequence[float] = DEFAULT_KI, kd: Sequence[float] = DEFAULT_KD) -> PIDGains:
        """The tuned defaults, clamped to the MPC config's torque bounds."""
        cfg = config if config is not None else MPCConfig()
        return cls(tuple(kp), tuple(ki), tuple(kd), cfg.u_min, cfg.u_max)


class JointPID:
    """Independent PID per joint. ``step(q, dq, r_q, dt) -> u`` [N·m]."""

    def __init__(self, gains: PIDGains | None = None,
                 gravity: Callable[[FloatArray], npt.ArrayLike] | None = None) -> None:
        self.gains = gains if gains is not None else PIDGains.default()
        self.gravity = gravity
        g = self.gains
        self._kp = np.asarray(g.kp, dtype=np.float64)
        self._ki = np.asarray(g.ki, dtype=np.float64)
        self._kd = np.asarray(g.kd, dtype=np.float64)
        self._lo = np.asarray(g.u_min, dtype=np.float64)
        self._hi = np.asarray(g.u_max, dtype=np.float64)
        self.integral = np.zeros(len(g.kp))

    def reset(self) -> None:
        self.integral = np.zeros(len(self.gains.kp))

    def step(self, q: npt.ArrayLike, dq: npt.ArrayLike, r_q: npt.ArrayLike, dt: float) -> FloatArray:
        n = self._kp.size
        q_arr = np.asarray(q, dtype=np.float64).reshape(n)
        dq_arr = np.asarray(dq, dtype=np.float64).reshape(n)
        r_arr = np.asarray(r_q, dtype=np.float64).reshape(n)
        if not (np.all(np.isfinite(q_arr)) and np.all(np.isfinite(dq_arr)) and np.all(np.isfinite(r_arr))):
            raise ValueError("PID: non-finite state or reference")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"PID: dt must be positive, got {dt!r}")
        e = r_arr - q_arr
        feed = np.zeros(n) if self.gravity is None else np.asarray(self.gravity(q_arr), dtype=np.float64)
        u_free = self._kp * e + self._ki * self.integral - self._kd * dq_arr + feed
        # conditional integration: do not integrate into a saturated output
        pushing_out = ((u_free >= self._hi) & (e > 0)) | ((u_free <= self._lo) & (e < 0))
        pushing_out |= np.abs(e) >= self.gains.i_window
        lim = self.gains.i_limit
        self.integral = np.where(pushing_out, self.integral, np.clip(self.integral + e * dt, -lim, lim))
        u = self._kp * e + self._ki * self.integral - self._kd * dq_arr + feed
        out: FloatArray = np.clip(u, self._lo, self._hi)
        return out


def load_pid_config(config: MPCConfig | None = None) -> tuple[PIDGains, bool]:
    """The PID baseline as the benchmark and the node run it: (gains, gravity feed-forward on)."""
    return PIDGains.default(config), False
