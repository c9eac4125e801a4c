"""Joint trajectories as a reference: sampled over the controller's horizon, so a moving reference is tracked.

ROS-free; ``nnmpc_node`` builds a :class:`JointTrajectoryReference` from a ``trajectory_msgs/JointTrajectory``
(the joint_trajectory_controller's convention: ``time_from_start`` of each point counts from the header stamp, or
from the moment it arrives when the stamp is zero; points are in the order of the message's ``joint_names``).

Between points the reference is a cubic Hermite spline when the points carry velocities (position and velocity
continuous), linear otherwise (the velocity is the segment's slope). A first point later than t = 0 is reached from
the position the arm had when the trajectory arrived. After the last point the reference holds it with zero
velocity. :func:`minimum_jerk` makes the smooth test trajectories of the tracking benchmark.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class TrajectoryError(ValueError):
    """A trajectory that cannot be followed; the message says what is wrong with it."""


@dataclass(frozen=True)
class JointTrajectoryReference:
    start: float
    """The clock time [s] that ``times`` count from."""
    times: FloatArray
    """(K,) seconds from ``start``, strictly increasing, the first one 0."""
    positions: FloatArray
    """(K, n) [rad]."""
    velocities: FloatArray | None
    """(K, n) [rad/s], or None: linear interpolation."""

    @classmethod
    def from_points(cls, start: float, times: Sequence[float] | npt.ArrayLike, positions: npt.ArrayLike,
                    velocities: npt.ArrayLike | None = None,
                    current: npt.ArrayLike | None = None) -> JointTrajectoryReference:
        """Checked construction. ``current``: the arm's position when the trajectory arrives, the start of the
        reference when the first point is later than t = 0 (required then)."""
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        q = np.asarray(positions, dtype=np.float64)
        if t.size == 0:
            raise TrajectoryError("trajectory has no points")
        if q.ndim != 2 or q.shape[0] != t.size:
            raise TrajectoryError(f"trajectory needs one position vector per point ({t.size} points, positions "
                                  f"{q.shape})")
        v = None if velocities is None else np.asarray(velocities, dtype=np.float64)
        if v is not None and v.shape != q.shape:
            raise TrajectoryError(f"velocities {v.shape} do not match positions {q.shape}")
        if not (np.isfinite(start) and np.all(np.isfinite(t)) and np.all(np.isfinite(q))
                and (v is None or np.all(np.isfinite(v)))):
            raise TrajectoryError("trajectory holds a non-finite time, position or velocity")
        if t[0] < 0 or np.any(np.diff(t) <= 0):
            raise TrajectoryError("time_from_start must be >= 0 and strictly increasing")
        if t[0] > 0:
            if current is None:
                raise TrajectoryError("the first point is later than t = 0: the current position is needed")
            here = np.asarray(current, dtype=np.float64).reshape(1, -1)
            if here.shape[1] != q.shape[1] or not np.all(np.isfinite(here)):
                raise TrajectoryError("current position does not match the trajectory's joints")
            t = np.concatenate([[0.0], t])
            q = np.vstack([here, q])
            if v is not None:
                v = np.vstack([np.zeros_like(here), v])
        return cls(float(start), t, q, v)

    @property
    def n_joints(self) -> int:
        return int(self.positions.shape[1])

    @property
    def end(self) -> float:
        """The clock time of the last point."""
        return self.start + float(self.times[-1])

    def sample(self, when: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Positions and velocities at clock time(s) ``when``: (n,) each for a scalar, (m, n) for m times."""
        scalar = np.ndim(when) == 0
        t = np.atleast_1d(np.asarray(when, dtype=np.float64)) - self.start
        times, q = self.times, self.positions
        if times.size == 1:
            pos = np.repeat(q, t.size, axis=0)
            return (pos[0], np.zeros(self.n_joints)) if scalar else (pos, np.zeros_like(pos))
        t_clip = np.clip(t, times[0], times[-1])
        i = np.clip(np.searchsorted(times, t_clip, side="right") - 1, 0, times.size - 2)
        h = (times[i + 1] - times[i])[:, None]
        s = ((t_clip - times[i]) / h[:, 0])[:, None]
        q0, q1 = q[i], q[i + 1]
        if self.velocities is None:
            pos = q0 + s * (q1 - q0)
            vel = (q1 - q0) / h
        else:
            v0, v1 = self.velocities[i] * h, self.velocities[i + 1] * h  # tangents in units of the segment
            s2, s3 = s * s, s * s * s
            pos = (2 * s3 - 3 * s2 + 1) * q0 + (s3 - 2 * s2 + s) * v0 + (-2 * s3 + 3 * s2) * q1 + (s3 - s2) * v1
            vel = ((6 * s2 - 6 * s) * q0 + (3 * s2 - 4 * s + 1) * v0 + (-6 * s2 + 6 * s) * q1
                   + (3 * s2 - 2 * s) * v1) / h
        outside = (t < times[0]) | (t > times[-1])  # before the start or after the end: hold, at rest
        vel = np.where(outside[:, None], 0.0, vel)
        return (pos[0], vel[0]) if scalar else (pos, vel)

    def horizon(self, now: float, dt: float, steps: int) -> tuple[FloatArray, FloatArray]:
        """The reference at now + dt, …, now + steps·dt (steps × n each): what the MPC predicts against."""
        return self.sample(now + dt * np.arange(1, steps + 1))


def minimum_jerk(waypoints: npt.ArrayLike, durations: Sequence[float], sample_dt: float,
                 start: float = 0.0) -> JointTrajectoryReference:
    """Minimum-jerk segments between ``waypoints`` (W × n; at rest at each one), sampled every ``sample_dt`` with
    exact positions and velocities (so the Hermite spline between samples follows the curve closely)."""
    points = np.asarray(waypoints, dtype=np.float64)
    if points.ndim != 2 or points.shape[0] < 2 or len(durations) != points.shape[0] - 1:
        raise TrajectoryError("minimum_jerk needs W >= 2 waypoints and W - 1 durations")
    if not (sample_dt > 0 and all(d > 0 for d in durations)):
        raise TrajectoryError("durations and sample_dt must be positive")
    times: list[float] = []
    positions: list[FloatArray] = []
    velocities: list[FloatArray] = []
    t0 = 0.0
    for k, duration in enumerate(durations):
        count = max(1, round(duration / sample_dt))
        first = 0 if k == 0 else 1
        for j in range(first, count + 1):
            s = j / count
            delta = points[k + 1] - points[k]
            times.append(t0 + s * duration)
            positions.append(points[k] + delta * (10 * s**3 - 15 * s**4 + 6 * s**5))
            velocities.append(delta * (30 * s**2 - 60 * s**3 + 30 * s**4) / duration)
        t0 += duration
    return JointTrajectoryReference(float(start), np.asarray(times), np.asarray(positions), np.asarray(velocities))
