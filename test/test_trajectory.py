"""reach_nnmpc.trajectory: sampling a joint trajectory over the horizon, and the minimum-jerk test trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from reach_nnmpc.trajectory import JointTrajectoryReference, TrajectoryError, minimum_jerk


def _exact(q0: np.ndarray, q1: np.ndarray, duration: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = np.clip(t / duration, 0, 1)[:, None]
    return (q0 + (q1 - q0) * (10 * s**3 - 15 * s**4 + 6 * s**5),
            (q1 - q0) * (30 * s**2 - 60 * s**3 + 30 * s**4) / duration)


def test_hermite_samples_follow_a_minimum_jerk_segment() -> None:
    """Samples every 0.1 s with exact velocities: the spline between them is within 1e-4 rad and 2e-3 rad/s."""
    q0, q1 = np.array([1.0, 1.5, 1.2, 1.0]), np.array([1.6, 1.1, 1.8, 2.0])
    trajectory = minimum_jerk([q0, q1], [2.0], sample_dt=0.1, start=10.0)
    t = np.linspace(0.0, 2.0, 401)
    q, dq = trajectory.sample(10.0 + t)
    q_ref, dq_ref = _exact(q0, q1, 2.0, t)
    assert np.max(np.abs(q - q_ref)) < 1e-4
    assert np.max(np.abs(dq - dq_ref)) < 2e-3


def test_linear_points_give_the_segment_slope_as_velocity() -> None:
    trajectory = JointTrajectoryReference.from_points(0.0, [0.0, 1.0, 3.0], [[0.0], [1.0], [0.0]])
    q, dq = trajectory.sample(np.array([0.5, 2.0]))
    np.testing.assert_allclose(q[:, 0], [0.5, 0.5])
    np.testing.assert_allclose(dq[:, 0], [1.0, -0.5])


def test_after_the_end_the_last_point_is_held_at_rest() -> None:
    trajectory = minimum_jerk([[0.0, 0.0], [1.0, 2.0]], [1.0], 0.1)
    q, dq = trajectory.sample(5.0)
    np.testing.assert_allclose(q, [1.0, 2.0])
    np.testing.assert_allclose(dq, 0.0)


def test_a_late_first_point_is_reached_from_the_current_position() -> None:
    trajectory = JointTrajectoryReference.from_points(0.0, [2.0], [[1.0]], current=[0.0])
    q, dq = trajectory.sample(1.0)
    assert q[0] == pytest.approx(0.5) and dq[0] == pytest.approx(0.5)


def test_horizon_samples_the_next_steps() -> None:
    trajectory = JointTrajectoryReference.from_points(0.0, [0.0, 10.0], [[0.0, 0.0], [10.0, -10.0]])
    q, dq = trajectory.horizon(now=1.0, dt=0.05, steps=7)
    assert q.shape == dq.shape == (7, 2)
    np.testing.assert_allclose(q[:, 0], 1.0 + 0.05 * np.arange(1, 8))
    np.testing.assert_allclose(dq, np.tile([1.0, -1.0], (7, 1)))


@pytest.mark.parametrize(("times", "positions", "kwargs", "words"), [
    ([], np.zeros((0, 2)), {}, "no points"),
    ([0.0, 1.0], [[0.0, 0.0]], {}, "one position vector per point"),
    ([0.0, 0.0], [[0.0], [1.0]], {}, "strictly increasing"),
    ([0.0, 1.0], [[0.0], [np.nan]], {}, "non-finite"),
    ([1.0], [[0.0]], {}, "current position is needed"),
    ([0.0, 1.0], [[0.0], [1.0]], {"velocities": [[0.0]]}, "do not match"),
])
def test_a_bad_trajectory_is_one_clear_error(times: list[float], positions: object, kwargs: dict[str, object],
                                             words: str) -> None:
    with pytest.raises(TrajectoryError, match=words):
        JointTrajectoryReference.from_points(0.0, times, positions, **kwargs)  # type: ignore[arg-type]
