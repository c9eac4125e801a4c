"""Task-space goals in the tier-2 closed loop (no ROS): a point → inverse kinematics → the joint reference → the
NNMPC against the MuJoCo arm; the simulator's own TCP ends within 5 mm of the point.

The model is the packaged default (reach_nnmpc/data/default_model.npz), with the controller's tuned defaults.

Bound: 12 random goals drawn as here (seed 1, 5 s each) ended 0.29–1.19 mm from the point (median 0.38 mm); 5 mm
leaves a margin of over 4× on the worst of them. The goals here are drawn the same way with other seeds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("nlopt")

from reach_nnmpc.kinematics import inverse_kinematics, tool_position
from reach_nnmpc.loop.closed_loop import MPCPolicy, mujoco_plant, run_closed_loop
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.controller import NNMPC

MODEL = Path(__file__).resolve().parent.parent / "reach_nnmpc" / "data" / "default_model.npz"
START = np.array([1.2, 1.3, 1.1, 1.1])
INSIDE_LO, INSIDE_HI = np.full(4, 0.2), np.array([5.9, 3.29, 3.02, 3.02])  # 0.2 rad inside the limits


@pytest.fixture(scope="module")
def model() -> Any:
    from reach_nnmpc.model.modelfile import load_model

    return load_model(MODEL).fast


def _goal(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A point the arm can reach from START without leaving its limits, and the IK reference for it."""
    while True:
        goal = tool_position(np.clip(START + rng.uniform(-0.6, 0.6, 4), INSIDE_LO, INSIDE_HI))
        try:
            return goal, inverse_kinematics(goal, START).q
        except ValueError:
            continue


@pytest.mark.parametrize("seed", [2, 3])
def test_the_tool_ends_within_5_mm_of_a_goal_point(model: Any, seed: int) -> None:
    goal, reference = _goal(np.random.default_rng(seed))
    assert np.linalg.norm(goal - tool_position(START)) > 0.03  # a real move, not a hold
    plant = mujoco_plant(None, START)
    # deterministic: the evaluation budget binds, not the wall clock
    controller = NNMPC(model, MPCConfig(max_solve_ms=500.0))
    result = run_closed_loop(plant, MPCPolicy(controller), reference, 5.0)
    assert result.limit_violation == 0.0
    error = float(np.linalg.norm(plant.tcp_position() - goal))  # the simulator's TCP, not our FK
    assert error < 5e-3, f"tool {error * 1000:.2f} mm from the goal"
