"""A step of the position reference turned into a motion the arm can follow (docs/design.md "Reference shaping").

The NNMPC sees 0.35 s ahead. Given a step, it drives each joint at its torque bound towards the target and starts
braking only when the target enters its horizon; the joint then arrives at up to ~1 rad/s, and one period of
command delay plus the model's error on an arm it does not know (payload, friction, inertia) carry it 10–25 %
past the target. Shaping replaces the step by a reference that reaches the target slowly: per joint,
independently, starting at rest from the measured position when the target changes,

1. **accelerate** at ``accel`` [rad/s²],
2. **cruise** at ``speed`` [rad/s] (about the arm's no-load speed, docs/physics.md §1.5, so a long move is not slowed),
3. **approach** exponentially: the remaining distance e decays as e' = −rate·e (velocity rate·e), entered where
   the cruise speed equals rate·e (a short move switches from 1 to 3 where a·τ = rate·e, with no cruise).

Position and velocity are continuous; the tail's speed shrinks with the distance left, so the joint arrives at a
speed the command delay cannot turn into a large overshoot. The controller tracks the profile over its horizon
(rows of the reference, ``NNMPC.solve``) and the offset-free estimate and the integral push work on the error to
the profile's current point. A reference that comes with velocities, or a trajectory, is tracked as given: only a
constant position reference is shaped.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ShapingSettings:
    """The profile's limits per joint (controller joint order)."""

    speed: tuple[float, ...]
    """cruise speed [rad/s]"""
    accel: tuple[float, ...]
    """acceleration from rest [rad/s²]"""
    rate: tuple[float, ...]
    """the approach's exponential rate [1/s]"""

    def __post_init__(self) -> None:
        n = len(self.speed)
        for name in ("speed", "accel", "rate"):
            values = getattr(self, name)
            if len(values) != n:
                raise ValueError(f"shaping {name} has {len(values)} values, expected {n}")
            if any(not (math.isfinite(v) and v > 0) for v in values):
                raise ValueError(f"shaping {name} must be finite and > 0, got {values!r}")


def profile(delta: npt.ArrayLike, elapsed: npt.ArrayLike, settings: ShapingSettings) -> tuple[FloatArray, FloatArray]:
    """The shaped move of ``delta`` (n,) [rad] after ``elapsed`` [s] (scalar, or (m,) → (m, n) results): the
    offset from the start position and the velocity. Closed form (module docstring); ``elapsed`` < 0 is the start."""
    d_signed = np.asarray(delta, dtype=np.float64)
    tau = np.maximum(np.asarray(elapsed, dtype=np.float64), 0.0)[..., None]
    v = np.asarray(settings.speed, dtype=np.float64)
    a = np.asarray(settings.accel, dtype=np.float64)
    k = np.asarray(settings.rate, dtype=np.float64)
    d = np.abs(d_signed)
    # where acceleration alone meets the approach's speed: a·τ = k·(d − a·τ²/2)
    tau_meet = (np.sqrt(a * a + 2.0 * a * k * k * d) - a) / (a * k)
    cruising = a * tau_meet > v
    tau_acc = np.where(cruising, v / a, tau_meet)
    top = a * tau_acc  # speed at the end of the acceleration
    e_tail = np.where(cruising, v / k, d - 0.5 * a * tau_acc * tau_acc)  # distance left when the approach starts
    tau_tail = tau_acc + np.where(cruising, (d - 0.5 * a * tau_acc * tau_acc - e_tail) / v, 0.0)
    in_acc = tau < tau_acc
    in_cruise = ~in_acc & (tau < tau_tail)
    left = e_tail * np.exp(-k * np.maximum(tau - tau_tail, 0.0))
    pos = np.where(in_acc, 0.5 * a * tau * tau, np.where(in_cruise, d - e_tail - top * (tau_tail - tau), d - left))
    vel = np.where(in_acc, a * tau, np.where(in_cruise, top, k * left))
    sign = np.sign(d_signed)
    return sign * pos, sign * vel


class StepShaper:
    """Turns a constant position reference into the rows the controller tracks: a new target (any joint changed by
    more than 1e-9 rad) starts a profile from the measured position at that instant."""

    def __init__(self, settings: ShapingSettings, dt: float, rows: int) -> None:
        self.settings = settings
        self.dt = dt
        self.rows = rows
        self.reset()

    def reset(self) -> None:
        """Forget the move: the next call starts one from the position it is given."""
        self._target: FloatArray | None = None
        self._start = np.zeros(0)
        self._t0 = 0.0

    def reference_rows(self, now: float, q: npt.ArrayLike, target: Sequence[float] | FloatArray,
                       ) -> tuple[FloatArray, FloatArray, bool]:
        """(r_q rows, r_dq rows, whether a new move started) for a solve at ``now`` [s] from the measured ``q``:
        row i is the profile at now + i·dt."""
        goal = np.asarray(target, dtype=np.float64)
        started = self._target is None or bool(np.any(np.abs(goal - self._target) > 1e-9))
        if started:
            self._target = goal.copy()
            self._start = np.asarray(q, dtype=np.float64).copy()
            self._t0 = now
        offset, velocity = profile(goal - self._start, now - self._t0 + self.dt * np.arange(self.rows),
                                   self.settings)
        return self._start + offset, velocity, started
