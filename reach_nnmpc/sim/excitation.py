"""Random, safe torque excitation for data collection (the seed paper trained on "random motions").

Per joint, the command is a sequence of random **segments** (each 0.3–4 s, drawn independently per joint):

* ``step``: a constant random torque level in ±amplitude (magnitude amplitude·U², favouring small torques, so
  slow motions are as common as ones at the back-EMF speed ceiling), smoothed by a first-order filter;
* ``chirp``: a sine sweeping 0.2 → 2 Hz, random amplitude, about a random offset;
* ``seek``: a random PD pull towards a random target drawn uniformly over the range (up to half-way into the guard
  zones), lasting the travel time plus 1–4 s, so that every joint keeps visiting its whole range even though
  gravity and friction would bias a pure random walk;
* ``burst``: fast random torque steps, each held 1–10 periods, drawn uniformly over ``burst_amplitude`` (the MPC's
  torque range: ±6 N·m E/D/C, ±0.55 N·m B), not smoothed, plus a weak pull back to where the segment started
  (``burst_centering``) so the joint wanders instead of running into its guard. Without these the data hold
  velocities mostly near zero or at the back-EMF speed ceiling and commands that change slowly with the state, so
  a model learns too small an effect of torque on the next velocity (∂Δq̇/∂u ≈ 0.02 for E/D against ≈ 0.14 true)
  and a controller using it over-drives and rings.

Optionally (``gravity``), the random part rides on a static feed-forward g(q) − b(q): the collect command passes
the *nominal, unloaded* model's (what a controller knows), so the shoulder and elbow explore up and down instead of
resting on their lower guard; a payload still biases them, as it would on the arm.

On top, a **soft joint-limit guard** (per joint, within ``guard_margin`` of a limit): the part of the random command
that pushes further into the limit is faded out with depth, a restoring torque grows with depth (the full torque
limit from half depth on, enough to hold any payload the joint can hold), and motion towards the limit is braked
with a damping that can stop full speed (the torque limit at the back-EMF no-load speed ≈ 0.74 rad/s,
docs/physics.md §1.5).
At that speed the arm moves 0.037 rad per 50 ms period, against a margin of 0.25–0.30 rad, so it stays off the
stops, unless the joint cannot hold its load at all (e.g. a randomised wrist with a weak current→torque map and the
wrench: then it rests on the stop, and the collect summary counts it).

The output is clipped to the driver's torque limits (the current limits of arm.py times Kt·Gr·η), so
every command is a current the driver would send unclamped. Inputs are the *measured* q and q̇, as a driver-side
excitation would see them. Deterministic for a seed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from reach_nnmpc.arm import CONTROLLED_JOINTS, joint_by_name

Vec4 = tuple[float, float, float, float]


def _spec_values(attr: str) -> Vec4:
    values = [float(getattr(joint_by_name(name), attr)) for name in CONTROLLED_JOINTS]
    return (values[0], values[1], values[2], values[3])


@dataclass(frozen=True, slots=True)
class ExcitationConfig:
    """Shape of the excitation (per joint E, D, C, B where a tuple)."""

    torque_limit: Vec4 = field(default_factory=lambda: _spec_values("torque_limit"))  # N·m, the driver's bound
    position_min: Vec4 = field(default_factory=lambda: _spec_values("position_min"))  # rad
    position_max: Vec4 = field(default_factory=lambda: _spec_values("position_max"))  # rad
    # random step/chirp amplitude as a fraction of the torque limit: B's 0.6 N·m is close to what its friction and
    # dead-band can take (up to ~0.4 N·m randomised), so B uses more of its range
    amplitude_fraction: Vec4 = (0.6, 0.6, 0.6, 0.9)
    guard_margin: Vec4 = (0.30, 0.25, 0.25, 0.25)  # rad: the guard acts this close to a limit
    guard_push: float = 2.0  # restoring torque = torque limit × guard_push × depth (full torque at half depth)
    brake_speed: float = 0.74  # rad/s where the guard's damping reaches the torque limit (docs/physics.md §1.5 ω_max)
    segment_weights: tuple[float, float, float, float] = (0.15, 0.10, 0.30, 0.45)  # step, chirp, seek, burst
    step_duration: tuple[float, float] = (0.3, 1.5)  # s
    chirp_duration: tuple[float, float] = (2.0, 5.0)  # s
    chirp_frequency: tuple[float, float] = (0.2, 2.0)  # Hz, start and end of each sweep
    seek_duration: tuple[float, float] = (1.0, 4.0)  # s of settling, after the travel time at brake_speed
    seek_stiffness: tuple[float, float] = (0.3, 1.0)  # kp [N·m/rad] as a fraction of the torque limit (per rad)
    seek_stiffness_scale: Vec4 = (1.0, 1.0, 1.0, 2.0)  # B: its friction is a larger share of its 0.6 N·m
    # kd = kp · seek_damping. Kept small: the joints are friction-dominated (J/Fv ≈ 5–70 ms ≲ dt), so a sampled
    # derivative gain must stay below Fv (kd/Fv < 1) or the 20 Hz loop rings; Fv itself does the damping.
    seek_damping: float = 0.1  # s
    smoothing: float = 0.1  # s, first-order filter on the random part (not on the guard, not on bursts)
    burst_duration: tuple[float, float] = (1.5, 5.0)  # s
    burst_hold: tuple[int, int] = (1, 10)  # periods each burst level is held (inclusive)
    burst_amplitude: Vec4 = (6.0, 6.0, 6.0, 0.55)  # N·m: the MPC's torque bounds (config.py)
    burst_centering: float = 0.3  # kp [N·m/rad] towards the segment's start, as a fraction of the torque limit


_STEP, _CHIRP, _SEEK, _BURST = 0, 1, 2, 3


class RandomExcitation:
    """``command(t, q, dq) -> torques`` (N·m, E, D, C, B) at a fixed control period ``dt``."""

    def __init__(self, seed: int, dt: float = 0.05, config: ExcitationConfig | None = None,
                 gravity: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        if dt <= 0:
            raise ValueError("dt must be positive")
        self.config = config if config is not None else ExcitationConfig()
        self.dt = dt
        self.gravity = gravity
        self._rng = np.random.default_rng(seed)
        c = self.config
        self._tmax = np.asarray(c.torque_limit, dtype=float)
        self._qmin = np.asarray(c.position_min, dtype=float)
        self._qmax = np.asarray(c.position_max, dtype=float)
        self._margin = np.asarray(c.guard_margin, dtype=float)
        self._kind = np.full(4, -1)
        self._end = np.zeros(4)
        self._start = np.zeros(4)
        self._level = np.zeros(4)
        self._offset = np.zeros(4)
        self._f0 = np.zeros(4)
        self._f1 = np.zeros(4)
        self._target = np.zeros(4)
        self._kp = np.zeros(4)
        self._filtered = np.zeros(4)
        self._next_switch = np.zeros(4)
        self.guard_active = np.zeros(4, dtype=bool)  # last command: was the guard acting, per joint

    def _new_segment(self, j: int, t: float, q: float) -> None:
        c, rng = self.config, self._rng
        amp = c.amplitude_fraction[j] * self._tmax[j]
        weights = np.asarray(c.segment_weights, dtype=float)
        kind = int(rng.choice(len(weights), p=weights / weights.sum()))
        self._kind[j] = kind
        self._start[j] = t
        if kind == _STEP:
            self._end[j] = t + rng.uniform(*c.step_duration)
            # |level| = amp·U²: median a quarter of the amplitude, so slow motions (below the back-EMF speed
            # ceiling) are as common as saturated ones
            self._level[j] = amp * float(rng.uniform(0.0, 1.0)) ** 2 * (1.0 if rng.random() < 0.5 else -1.0)
        elif kind == _CHIRP:
            self._end[j] = t + rng.uniform(*c.chirp_duration)
            self._level[j] = amp * float(rng.uniform(0.3, 1.0)) ** 2
            self._offset[j] = rng.uniform(-0.3, 0.3) * amp
            f_lo, f_hi = c.chirp_frequency
            self._f0[j], self._f1[j] = (f_lo, f_hi) if rng.random() < 0.5 else (f_hi, f_lo)
        elif kind == _BURST:
            self._end[j] = t + rng.uniform(*c.burst_duration)
            self._next_switch[j] = t  # draw the first level now
            # pull back to where the burst started, kept out of the guard zones
            self._target[j] = float(np.clip(q, self._qmin[j] + self._margin[j], self._qmax[j] - self._margin[j]))
            self._kp[j] = c.burst_centering * self._tmax[j]
        else:
            # targets reach halfway into the guard zones: friction stalls a PD short of its target, and the
            # guard stops it before the stop, so the ends of the range get visited too
            lo, hi = self._qmin[j] + 0.5 * self._margin[j], self._qmax[j] - 0.5 * self._margin[j]
            self._target[j] = rng.uniform(lo, hi)
            # time to get there at the speed ceiling, then a while to settle (E spans 6.1 rad: ~8 s)
            self._end[j] = t + abs(self._target[j] - q) / c.brake_speed + rng.uniform(*c.seek_duration)
            self._kp[j] = rng.uniform(*c.seek_stiffness) * c.seek_stiffness_scale[j] * self._tmax[j]

    def _random_part(self, t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        out = np.zeros(4)
        for j in range(4):
            if self._kind[j] < 0 or t >= self._end[j]:
                self._new_segment(j, t, float(q[j]))
            kind = self._kind[j]
            if kind == _STEP:
                out[j] = self._level[j]
            elif kind == _CHIRP:
                span = max(self._end[j] - self._start[j], 1e-9)
                tau = t - self._start[j]
                # linear sweep: phase = 2π (f0 τ + (f1 − f0) τ² / (2 span))
                phase = 2 * math.pi * (self._f0[j] * tau + (self._f1[j] - self._f0[j]) * tau * tau / (2 * span))
                out[j] = self._offset[j] + self._level[j] * math.sin(phase)
            elif kind == _BURST:
                c = self.config
                if t >= self._next_switch[j] - 1e-9:
                    amp = min(c.burst_amplitude[j], self._tmax[j])
                    self._level[j] = self._rng.uniform(-amp, amp)
                    self._next_switch[j] = t + int(self._rng.integers(c.burst_hold[0], c.burst_hold[1] + 1)) * self.dt
                out[j] = self._level[j] + self._kp[j] * (self._target[j] - q[j])
            else:
                kp = self._kp[j]
                out[j] = kp * (self._target[j] - q[j]) - kp * self.config.seek_damping * dq[j]
        return np.clip(out, -self._tmax, self._tmax)

    def command(self, t: float, q: np.ndarray | list[float], dq: np.ndarray | list[float]) -> np.ndarray:
        """The torque command [N·m] for the period starting at ``t`` given the measured state."""
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        raw = self._random_part(t, q, dq)
        alpha = 1.0 - math.exp(-self.dt / self.config.smoothing) if self.config.smoothing > 0 else 1.0
        self._filtered += alpha * (raw - self._filtered)
        burst = self._kind == _BURST
        self._filtered[burst] = raw[burst]  # fast steps stay steps
        u = self._filtered.copy()
        if self.gravity is not None:
            u += np.asarray(self.gravity(q), dtype=float)
        # soft guard: depth 0 at the margin's edge, 1 at the limit
        lo_depth = np.clip((self._qmin + self._margin - q) / self._margin, 0.0, None)
        hi_depth = np.clip((q - (self._qmax - self._margin)) / self._margin, 0.0, None)
        brake = self._tmax / self.config.brake_speed
        into_lo = (lo_depth > 0) & (u < 0)
        into_hi = (hi_depth > 0) & (u > 0)
        u = np.where(into_lo, u * np.clip(1.0 - lo_depth, 0.0, 1.0), u)
        u = np.where(into_hi, u * np.clip(1.0 - hi_depth, 0.0, 1.0), u)
        push = self.config.guard_push
        u += self._tmax * np.clip(push * lo_depth, 0.0, 1.0) + np.where(lo_depth > 0, brake * np.clip(-dq, 0, None), 0)
        u -= self._tmax * np.clip(push * hi_depth, 0.0, 1.0) + np.where(hi_depth > 0, brake * np.clip(dq, 0, None), 0)
        self.guard_active = (lo_depth > 0) | (hi_depth > 0)
        return np.clip(u, -self._tmax, self._tmax)
