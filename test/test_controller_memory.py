"""Tier 1: ``ControllerMemory`` — everything the NNMPC carries between solves; snapshot, restore, JSON form.

Restoring a snapshot and solving again with the same inputs must pose the same problem, so on the same machine it
gives the same plan (exact equality is right here: same process, same code path; a replay on another CPU compares
costs, not bits).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from reach_nnmpc.model.fast import FastMLP
from reach_nnmpc.mpc.adaptation import WeightAdaptation
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.controller import NNMPC
from reach_nnmpc.mpc.memory import ControllerMemory

D_TRUE = np.array([0.5, -1.0, 0.4, -0.05])


@pytest.fixture(scope="module")
def model(packaged_model: FastMLP) -> FastMLP:
    return packaged_model


def run(ctl: NNMPC, model: FastMLP, steps: int, x: np.ndarray, k0: int = 0) -> np.ndarray:
    """``steps`` periods against the model-with-d plant (one period of command delay); returns the last state."""
    acting = np.zeros(4)
    for k in range(k0, k0 + steps):
        res = ctl.solve(x[:4], x[4:], [2.3, 1.9, 1.2, 1.9], now=0.05 * k)
        x = model.step(x, acting + D_TRUE)
        acting = res.u
    return x


@pytest.mark.parametrize("adaptation", [False, True])
@pytest.mark.parametrize("torque_offset", [False, True])
def test_restoring_a_snapshot_reproduces_the_solve(model: FastMLP, adaptation: bool, torque_offset: bool) -> None:
    cfg = MPCConfig(max_solve_ms=1000.0, model_correction=0.3,
                    torque_integral_gain=(5.0,) * 4 if torque_offset else (0.0,) * 4)
    ctl = NNMPC(model, cfg, WeightAdaptation() if adaptation else None)
    x = run(ctl, model, 12, np.array([2.0, 1.6, 1.4, 1.6, 0.0, 0.0, 0.0, 0.0]))
    memory = ctl.snapshot()
    inputs = {"q": x[:4], "dq": x[4:], "r_q": [2.3, 1.9, 1.2, 1.9], "now": 0.6}
    first = ctl.solve(**inputs)
    after_first = ctl.snapshot()
    run(ctl, model, 5, x, k0=13)  # move on: the memory changes
    ctl.restore(memory)
    second = ctl.solve(**inputs)
    np.testing.assert_array_equal(second.plan, first.plan)
    np.testing.assert_array_equal(second.u, first.u)
    assert second.cost == first.cost
    assert _same(ctl.snapshot(), after_first)


def test_the_json_form_round_trips_at_full_precision(model: FastMLP) -> None:
    ctl = NNMPC(model, MPCConfig(max_solve_ms=1000.0), WeightAdaptation())
    x = run(ctl, model, 8, np.array([2.0, 1.6, 1.4, 1.6, 0.0, 0.0, 0.0, 0.0]))
    memory = ctl.snapshot()
    assert memory.disturbance_updates > 0 and np.any(memory.disturbance != 0)
    text = json.dumps(memory.as_dict())
    restored = ControllerMemory.from_dict(json.loads(text))
    assert _same(restored, memory)
    inputs = {"q": x[:4], "dq": x[4:], "r_q": [2.3, 1.9, 1.2, 1.9], "now": 0.4}
    first = ctl.solve(**inputs)
    ctl.restore(restored)
    np.testing.assert_array_equal(ctl.solve(**inputs).plan, first.plan)


def test_snapshot_is_a_copy_and_reset_forgets(model: FastMLP) -> None:
    ctl = NNMPC(model, MPCConfig(max_solve_ms=1000.0))
    run(ctl, model, 6, np.array([2.0, 1.6, 1.4, 1.6, 0.0, 0.0, 0.0, 0.0]))
    memory = ctl.snapshot()
    kept = memory.copy()
    run(ctl, model, 3, np.array([2.0, 1.6, 1.4, 1.6, 0.0, 0.0, 0.0, 0.0]), k0=6)
    assert _same(memory, kept)
    ctl.reset()
    fresh = ctl.snapshot()
    assert fresh.plan is None and fresh.last_now is None and len(fresh.sent) == 0
    assert np.all(fresh.disturbance == 0) and np.all(fresh.integral == 0) and fresh.disturbance_updates == 0


def test_restore_rejects_a_memory_of_the_wrong_shape(model: FastMLP) -> None:
    ctl = NNMPC(model, MPCConfig())
    memory = ctl.snapshot()
    memory.disturbance_cov = np.zeros((3, 3))
    with pytest.raises(ValueError, match="disturbance_cov"):
        ctl.restore(memory)
    with pytest.raises(ValueError, match="missing"):
        ControllerMemory.from_dict({"integral": [0.0] * 4})
    memory = ctl.snapshot()
    memory.disturbance_damping = np.zeros(3)
    with pytest.raises(ValueError, match="disturbance_damping"):
        ctl.restore(memory)


def test_a_memory_recorded_before_the_damping_estimate_still_loads(model: FastMLP) -> None:
    """A memory recorded before ``disturbance_damping`` existed lacks the key and has an 8 × 8 covariance: it loads
    (β None = 0) into a controller without the damping estimate — what the replay runs such a recording with — and
    a controller with it refuses it by the covariance's shape, as it refuses a β given to a controller without."""
    without = MPCConfig(max_solve_ms=1000.0, disturbance_damping_limit=(0.0,) * 4)
    ctl = NNMPC(model, without)
    run(ctl, model, 4, np.array([2.0, 1.6, 1.4, 1.6, 0.0, 0.0, 0.0, 0.0]))
    data = ctl.snapshot().as_dict()
    assert data["disturbance_damping"] is None and np.shape(data["disturbance_cov"]) == (8, 8)
    del data["disturbance_damping"]
    restored = ControllerMemory.from_dict(data)
    assert restored.disturbance_damping is None
    ctl.restore(restored)
    np.testing.assert_array_equal(ctl.damping, np.zeros(4))
    with pytest.raises(ValueError, match="disturbance_cov"):
        NNMPC(model, MPCConfig()).restore(restored)
    restored.disturbance_damping = np.zeros(4)
    with pytest.raises(ValueError, match="does not estimate the damping"):
        ctl.restore(restored)


def _same(a: ControllerMemory, b: ControllerMemory) -> bool:
    return json.dumps(a.as_dict()) == json.dumps(b.as_dict())
