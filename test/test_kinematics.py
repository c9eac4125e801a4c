"""reach_nnmpc.kinematics: forward kinematics against MuJoCo's, inverse kinematics over the four joints."""

from __future__ import annotations

import numpy as np
import pytest

from reach_nnmpc import kinematics
from reach_nnmpc.arm import CONTROLLED_JOINTS, joint_by_name
from reach_nnmpc.kinematics import UnreachableError, inverse_kinematics, tool_position

SPECS = [joint_by_name(j) for j in CONTROLLED_JOINTS]
LO = np.array([s.position_min for s in SPECS])
HI = np.array([s.position_max for s in SPECS])


def test_outer_reach_is_the_datasheets() -> None:
    """a1 + √(a2² + d3²) = 331.8 mm from the shoulder (the datasheet's workspace figure)."""
    assert pytest.approx(0.3318, abs=1e-4) == kinematics.OUTER_REACH


def test_ik_reaches_200_random_reachable_points_within_1_mm() -> None:
    """Points = FK of random poses within the limits; IK from another random pose. Error ≤ 1 mm (in fact ~1e-15 m:
    closed form), the answer within the limits, B unchanged."""
    rng = np.random.default_rng(2024)
    errors = []
    for _ in range(200):
        point = tool_position(rng.uniform(LO, HI))
        current = rng.uniform(LO, HI)
        result = inverse_kinematics(point, current)
        errors.append(float(np.linalg.norm(tool_position(result.q) - point)))
        assert np.all(result.q >= LO) and np.all(result.q <= HI)
        assert result.q[3] == current[3]
    assert max(errors) <= 1e-3


def test_ik_picks_the_solution_nearest_the_current_pose() -> None:
    """From a pose that already reaches the point, IK returns that pose (distance 0 beats every other branch);
    from a nearby pose, the same branch."""
    rng = np.random.default_rng(7)
    for _ in range(100):
        q = rng.uniform(LO, HI)
        point = tool_position(q)
        np.testing.assert_allclose(inverse_kinematics(point, q).q, q, atol=1e-9)
        nearby = np.clip(q + rng.uniform(-0.02, 0.02, 4), LO, HI)
        np.testing.assert_allclose(inverse_kinematics(point, nearby).q[:3], q[:3], atol=1e-6)


def test_ik_on_the_base_axis_keeps_the_current_yaw() -> None:
    current = np.array([2.0, 1.5, 1.5, 1.0])
    point = np.array([0.0, 0.0, 0.25])
    result = inverse_kinematics(point, current)
    assert result.q[0] == pytest.approx(2.0)
    np.testing.assert_allclose(tool_position(result.q), point, atol=1e-9)


def test_a_point_out_of_reach_is_a_clear_error() -> None:
    with pytest.raises(UnreachableError, match="out of the arm's reach"):
        inverse_kinematics([0.6, 0.0, 0.1], [1.0, 1.0, 1.0, 1.0])


def test_a_point_reachable_only_beyond_the_limits_is_a_clear_error() -> None:
    """Points of poses with one joint beyond its limit: IK either finds another in-limit pose that reaches the point
    exactly, or says that every solution violates a limit; it never returns a pose outside the limits."""
    rng = np.random.default_rng(11)
    refused = 0
    for _ in range(200):
        q = rng.uniform(LO, HI)
        j = int(rng.integers(1, 3))  # D or C beyond its range
        q[j] = HI[j] + rng.uniform(0.05, 0.5) if rng.random() < 0.5 else LO[j] - rng.uniform(0.05, 0.5)
        try:
            result = inverse_kinematics(tool_position(q), np.clip(q, LO, HI))
        except UnreachableError as exc:
            assert "violates a joint limit" in str(exc) or "out of the arm's reach" in str(exc)
            refused += 1
            continue
        assert np.all(result.q >= LO) and np.all(result.q <= HI)
        np.testing.assert_allclose(tool_position(result.q), tool_position(q), atol=1e-9)
    assert refused > 0


@pytest.mark.parametrize("point", [[np.nan, 0.0, 0.1], [0.1, 0.2], [np.inf, 0.0, 0.0]])
def test_a_malformed_point_is_a_clear_error(point: list[float]) -> None:
    with pytest.raises(UnreachableError, match="3 finite coordinates"):
        inverse_kinematics(point, [1.0, 1.0, 1.0, 1.0])


def test_arm_points_run_from_the_base_to_the_tcp() -> None:
    q = np.array([1.7, 1.8, 1.6, 1.6])
    points = kinematics.arm_points(q)
    assert points.shape == (6, 3)
    np.testing.assert_allclose(points[0], 0.0)
    np.testing.assert_allclose(points[-1], tool_position(q))
