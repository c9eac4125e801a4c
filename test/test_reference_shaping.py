"""Reference shaping (reach_nnmpc/mpc/reference_shaping.py): the profile's shape, the shaper's moves, the config."""

from __future__ import annotations

import numpy as np
import pytest

from reach_nnmpc.mpc.config import MPCConfig, MPCConfigError
from reach_nnmpc.mpc.reference_shaping import ShapingSettings, StepShaper, profile

SETTINGS = ShapingSettings(speed=(0.7, 0.7, 0.7, 0.8), accel=(3.0, 3.0, 3.0, 4.0), rate=(3.0, 3.0, 3.0, 3.0))
DELTAS = np.array([0.8, -0.25, 0.03, -0.6])  # a cruising move, short ones without cruise, both signs
DT = 1e-3


def _sampled(delta: np.ndarray, duration: float = 6.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(0.0, duration, DT)
    pos, vel = profile(delta, t, SETTINGS)
    return t, pos, vel


def test_profile_starts_at_rest_and_ends_at_the_target() -> None:
    _, pos, vel = _sampled(DELTAS)
    np.testing.assert_allclose(pos[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(vel[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(pos[-1], DELTAS, atol=1e-3 * np.abs(DELTAS).max())
    late, _ = profile(DELTAS, 100.0, SETTINGS)
    np.testing.assert_allclose(late, DELTAS, atol=1e-12)


def test_profile_velocity_is_the_derivative_of_its_position_and_both_are_continuous() -> None:
    _, pos, vel = _sampled(DELTAS)
    derivative = np.diff(pos, axis=0) / DT
    midpoint = 0.5 * (vel[1:] + vel[:-1])
    np.testing.assert_allclose(derivative, midpoint, atol=5e-3)
    # continuity: no jump bigger than the acceleration limit allows over one sample
    assert np.all(np.abs(np.diff(vel, axis=0)) <= np.asarray(SETTINGS.accel) * DT * 1.0001 + 1e-12)


def test_profile_respects_its_limits_and_never_passes_the_target() -> None:
    _, pos, vel = _sampled(DELTAS)
    assert np.all(np.abs(vel) <= np.asarray(SETTINGS.speed) + 1e-12)
    progress = pos * np.sign(DELTAS)
    assert np.all(np.diff(progress, axis=0) >= -1e-12)  # monotone towards the target
    assert np.all(progress <= np.abs(DELTAS) + 1e-12)
    # the long move cruises at its speed; the approach slows with the distance left (speed = rate · distance)
    assert np.isclose(np.abs(vel[:, 0]).max(), SETTINGS.speed[0])
    tail = np.abs(vel[:, 0]) < 0.5 * SETTINGS.speed[0]
    tail &= np.arange(len(vel)) > np.argmax(np.abs(vel[:, 0]))
    left = np.abs(DELTAS[0] - pos[tail, 0])
    np.testing.assert_allclose(np.abs(vel[tail, 0]), SETTINGS.rate[0] * left, rtol=1e-9, atol=1e-12)


def test_profile_of_no_move_is_zero_and_negative_time_is_the_start() -> None:
    pos, vel = profile(np.zeros(4), np.array([-1.0, 0.0, 2.0]), SETTINGS)
    assert np.all(pos == 0.0) and np.all(vel == 0.0)
    pos, vel = profile(DELTAS, -0.5, SETTINGS)
    assert np.all(pos == 0.0) and np.all(vel == 0.0)


def test_shaper_starts_a_move_from_the_measured_position_when_the_target_changes() -> None:
    shaper = StepShaper(SETTINGS, dt=0.05, rows=9)
    q0 = np.array([1.0, 1.5, 2.0, 3.0])
    target = q0 + DELTAS
    r_q, r_dq, started = shaper.reference_rows(10.0, q0, target)
    assert started and r_q.shape == (9, 4) and r_dq.shape == (9, 4)
    np.testing.assert_allclose(r_q[0], q0)
    expected, _ = profile(DELTAS, 0.05 * np.arange(9), SETTINGS)
    np.testing.assert_allclose(r_q, q0 + expected)
    # the same target later: the same move, further on, whatever the arm measures now
    r_q2, _, started2 = shaper.reference_rows(10.5, q0 + 0.3, target)
    assert not started2
    later, _ = profile(DELTAS, 0.5 + 0.05 * np.arange(9), SETTINGS)
    np.testing.assert_allclose(r_q2, q0 + later)
    # a new target: a new move from where the arm is
    q_now = q0 + 0.2
    r_q3, r_dq3, started3 = shaper.reference_rows(11.0, q_now, q0)
    assert started3
    np.testing.assert_allclose(r_q3[0], q_now)
    np.testing.assert_allclose(r_dq3[0], 0.0)
    shaper.reset()
    assert shaper.reference_rows(12.0, q0, q0)[2]


def test_settings_and_config_refuse_bad_values() -> None:
    with pytest.raises(ValueError, match="speed"):
        ShapingSettings((0.7, 0.0), (1.0, 1.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="accel has 1 values"):
        ShapingSettings((0.7, 0.7), (1.0,), (1.0, 1.0))
    with pytest.raises(MPCConfigError, match="shaping_rate"):
        MPCConfig(shaping_rate=(3.0, 3.0, -1.0, 3.0))
    with pytest.raises(MPCConfigError, match="shaping_speed"):
        MPCConfig(shaping_speed=(0.7, 0.7, 0.7))
    with pytest.raises(MPCConfigError, match="reference_shaping"):
        MPCConfig(reference_shaping="yes")  # type: ignore[arg-type]
    assert MPCConfig().reference_rows == 1 + MPCConfig().delay_steps + MPCConfig().horizon


def test_shaping_removes_the_overshoot_of_a_step_on_the_simulated_arm() -> None:
    """Tier 2, nominal unloaded arm, the packaged model: the shoulder up and the elbow down at once, where the
    unshaped controller carries the elbow and the wrist some 9-10 % past the target (arrival speed × delay). In the
    cycle command mode (a whole period of delay), where that overshoot is large enough to measure against: with the
    same-cycle default the unshaped run overshoots ~4 %."""
    from reach_nnmpc.loop.closed_loop import MPCPolicy, mujoco_plant, run_closed_loop
    from reach_nnmpc.model.modelfile import load_model, packaged_model_path
    from reach_nnmpc.mpc.controller import NNMPC

    model = load_model(packaged_model_path("upright")).fast
    start, target = [3.0, 1.2, 1.6, 3.0], [3.3, 1.6, 1.2, 3.3]
    overshoot = {}
    for shaping in (False, True):
        # untimed: the same on a busy machine
        config = MPCConfig(reference_shaping=shaping, max_solve_ms=1000.0, delay_steps=1, delay_fraction=0.0)
        policy = MPCPolicy(NNMPC(model, config))
        assert (policy.shaper is not None) == shaping
        res = run_closed_loop(mujoco_plant(None, start), policy, target, 4.0)
        overshoot[shaping] = max(res.metrics.overshoot_pct)
        if shaping:
            settled = res.metrics.settling_time_s
            assert all(s is not None and s <= 3.0 for s in settled), settled
    assert overshoot[True] <= 4.0, overshoot
    assert overshoot[False] >= 2.0 * max(overshoot[True], 2.0), overshoot
