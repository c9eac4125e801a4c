"""Baseline: an independent PID per joint, output clamped to the MPC's torque bounds.

u = clip(Kp·(r − q) + Ki·∫(r − q) dt − Kd·q̇ [+ g₀(q)], u_min, u_max)

- The derivative acts on the measured velocity (−Kd·q̇, reference velocity 0), so a step in r gives no kick.
- The integral acts on every error, large or small: no window switches it off, so any constant load is integrated
  away. Wind-up is limited by the saturation only (``anti_windup``):
  ``"clamp"`` (conditional integration) does not advance the integral while the output is saturated in the
  direction the error pushes it; ``"back_calculation"`` feeds the saturation excess back into the integral,
  dI/dt = e + (u_sat − u)/(Ki·``tracking_time``). Either way Ki·I is kept within the torque range, the most a
  saturated actuator can use.
- ``gravity`` (optional) adds a feed-forward g₀(q): any callable q → torque, normally the *unloaded nominal* arm's
  static holding torque (``PIDConfig.gravity_feedforward``). The payload stays unknown to it, as to the MPC.

The tuned gains live in ``reach_nnmpc/data/pid.yaml`` (``load_pid_config``), which the node and the benchmark
load; they come from ``bench/tune_pid.py`` on the control benchmark's training seeds (docs/tuning.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from reach_nnmpc.mpc.config import MPCConfig

FloatArray = npt.NDArray[np.float64]

ANTI_WINDUP = ("clamp", "back_calculation")
PID_FILE = "pid.yaml"
"""The tuned PID in ``reach_nnmpc/data/``."""
# Fallback gains when no file is given (the pre-benchmark hand tuning on the unloaded arm).
DEFAULT_KP: tuple[float, ...] = (30.0, 30.0, 15.0, 4.0)
DEFAULT_KI: tuple[float, ...] = (40.0, 40.0, 20.0, 4.0)
DEFAULT_KD: tuple[float, ...] = (2.0, 2.0, 1.5, 0.3)


@dataclass(frozen=True)
class PIDGains:
    kp: tuple[float, ...]
    ki: tuple[float, ...]
    kd: tuple[float, ...]
    u_min: tuple[float, ...]
    u_max: tuple[float, ...]
    anti_windup: str = "clamp"
    tracking_time: float = 0.2
    """[s] back-calculation time constant (``anti_windup="back_calculation"`` only)."""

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
        if self.anti_windup not in ANTI_WINDUP:
            raise ValueError(f"PID anti_windup must be one of {ANTI_WINDUP}, got {self.anti_windup!r}")
        if not (np.isfinite(self.tracking_time) and self.tracking_time > 0):
            raise ValueError(f"PID tracking_time must be positive, got {self.tracking_time}")

    @classmethod
    def default(cls, config: MPCConfig | None = None, kp: Sequence[float] = DEFAULT_KP,
                ki: Sequence[float] = DEFAULT_KI, kd: Sequence[float] = DEFAULT_KD) -> PIDGains:
        """Gains clamped to the MPC config's torque bounds (the tuned ones: :func:`load_pid_config`)."""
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
        # Ki·I within the torque range: the most the saturated actuator can use (no separate, tuned limit)
        span = self._hi - self._lo
        self._i_max = np.where(self._ki > 0, span / np.maximum(self._ki, 1e-12), 0.0)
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
        base = self._kp * e - self._kd * dq_arr + feed
        if self.gains.anti_windup == "clamp":
            u_free = base + self._ki * self.integral
            pushing_out = ((u_free >= self._hi) & (e > 0)) | ((u_free <= self._lo) & (e < 0))
            self.integral = np.where(pushing_out, self.integral, self.integral + e * dt)
        else:
            u_free = base + self._ki * self.integral
            excess = np.clip(u_free, self._lo, self._hi) - u_free
            tracking = np.where(self._ki > 0, excess / (np.maximum(self._ki, 1e-12) * self.gains.tracking_time), 0.0)
            self.integral = self.integral + (e + tracking) * dt
        self.integral = np.clip(self.integral, -self._i_max, self._i_max)
        out: FloatArray = np.clip(base + self._ki * self.integral, self._lo, self._hi)
        return out


@dataclass(frozen=True)
class PIDConfig:
    """The PID baseline as run: gains per joint, anti-windup, and whether the unloaded-gravity feed-forward is on."""

    kp: tuple[float, ...] = DEFAULT_KP
    ki: tuple[float, ...] = DEFAULT_KI
    kd: tuple[float, ...] = DEFAULT_KD
    anti_windup: str = "clamp"
    tracking_time: float = 0.2
    gravity_feedforward: bool = False

    def gains(self, config: MPCConfig | None = None) -> PIDGains:
        cfg = config if config is not None else MPCConfig()
        return PIDGains(self.kp, self.ki, self.kd, cfg.u_min, cfg.u_max, self.anti_windup, self.tracking_time)

    def as_dict(self) -> dict[str, Any]:
        return {"kp": list(self.kp), "ki": list(self.ki), "kd": list(self.kd), "anti_windup": self.anti_windup,
                "tracking_time": self.tracking_time, "gravity_feedforward": self.gravity_feedforward}


_KEYS = {"kp", "ki", "kd", "anti_windup", "tracking_time", "gravity_feedforward"}


def pid_config_from_dict(data: dict[str, Any], source: str = "PID config") -> PIDConfig:
    unknown = set(data) - _KEYS - {"tuning"}
    if unknown:
        raise ValueError(f"{source}: unknown keys {sorted(unknown)}; known: {sorted(_KEYS)}")
    try:
        values = {k: tuple(float(v) for v in data[k]) for k in ("kp", "ki", "kd") if k in data}
        feedforward = data.get("gravity_feedforward", False)
        if not isinstance(feedforward, bool):
            raise ValueError(f"gravity_feedforward must be true or false, got {feedforward!r}")
        config = PIDConfig(**values, anti_windup=str(data.get("anti_windup", "clamp")),
                           tracking_time=float(data.get("tracking_time", 0.2)), gravity_feedforward=feedforward)
        if any(not math.isfinite(v) for v in (*config.kp, *config.ki, *config.kd)):
            raise ValueError("gains must be finite")
        config.gains()  # validates lengths, signs and the anti-windup name
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{source}: {exc}") from None
    return config


def load_pid_config(path: str | Path | None = None) -> PIDConfig:
    """The tuned PID (``reach_nnmpc/data/pid.yaml``) or the one in ``path``; a bad file raises a one-line error."""
    if path is None:
        text = resources.files("reach_nnmpc").joinpath("data", PID_FILE).read_text("utf-8")
        source = f"reach_nnmpc/data/{PID_FILE}"
    else:
        source = str(path)
        try:
            text = Path(path).read_text("utf-8")
        except OSError as exc:
            raise ValueError(f"{source}: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"{source}: not YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{source}: expected a mapping of PID settings")
    return pid_config_from_dict(data, source)
