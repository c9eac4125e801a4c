"""Tier 1: the input-disturbance estimator (mpc/disturbance.py) and the controller's use of it.

The "plant" here is the shipped model itself with a constant torque d added to its input (x_(k+1) = f(x_k, u_k + d)
+ measurement noise), so the estimate has a known right answer.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from reach_nnmpc.model.fast import FastMLP
from reach_nnmpc.mpc.config import MPCConfig, MPCConfigError
from reach_nnmpc.mpc.controller import NNMPC
from reach_nnmpc.mpc.disturbance import DisturbanceEstimator, DisturbanceSettings, DisturbanceUpdate

D_TRUE = np.array([0.8, -1.5, 0.6, -0.08])
"""[N·m] E, D, C, B: the size of an unknown payload's holding torque (docs/physics.md §5.3)."""
NOISE_Q, NOISE_DQ = 2e-4, 0.01  # rad, rad/s: the measurement noise the synthetic plant adds


@pytest.fixture(scope="module")
def model(packaged_model: FastMLP) -> FastMLP:
    return packaged_model


D_ONLY = {"disturbance_gain_initial_std": (0.0,) * 4, "disturbance_gain_process_std": (0.0,) * 4,
          "disturbance_integral_gain": (0.0,) * 4}
"""The estimator's d alone (no input-gain estimate, no integral push): the synthetic plant's gain is 1 and its d is
constant, so the estimate has one right answer and the alignment of states and commands is all that is checked."""


def settings(process_std: float = 1.0) -> DisturbanceSettings:
    return DisturbanceSettings(process_std=(process_std,) * 3 + (0.1,), noise_q=(0.002,) * 4,
                               noise_dq=(0.05,) * 4, initial_std=(3.0, 3.0, 3.0, 0.5),
                               limit=(6.0, 6.0, 6.0, 1.0), dt=0.05)


def pd_command(x: np.ndarray, r: np.ndarray) -> np.ndarray:
    """A stabilising PD law that keeps the synthetic plant in the model's range."""
    u = np.array([20.0, 20.0, 10.0, 2.0]) * (r - x[:4]) - np.array([2.0, 2.0, 1.0, 0.2]) * x[4:]
    return np.clip(u, [-6.0, -6.0, -6.0, -0.55], [6.0, 6.0, 6.0, 0.55])


def reference(k: int) -> np.ndarray:
    """A slowly moving reference through the middle of the workspace (excites every joint)."""
    return np.array([2.0, 1.6, 1.4, 1.6]) + 0.3 * np.sin(2 * np.pi * k * 0.05 / np.array([3.0, 4.0, 2.5, 2.0]))


def test_converges_to_a_constant_input_disturbance(model: FastMLP) -> None:
    rng = np.random.default_rng(0)
    est = DisturbanceEstimator(model, settings(process_std=0.3))
    d, g, cov = np.zeros(4), np.ones(4), est.initial_cov()
    x = np.array([2.0, 1.6, 1.4, 1.6, 0.0, 0.0, 0.0, 0.0])
    measured = x.copy()
    errors = []
    for k in range(300):
        u = pd_command(measured, reference(k))
        x = model.step(x, u + D_TRUE)
        previous, measured = measured, x + np.r_[rng.normal(0, NOISE_Q, 4), rng.normal(0, NOISE_DQ, 4)]
        step = est.update(d, g, cov, previous, u, measured)
        d, cov = step.d, step.cov
        assert np.all(step.g == 1.0)  # the gain is not estimated here
        errors.append(np.abs(d - D_TRUE))
    late = np.array(errors[-100:])
    # over the last 5 s: within 5 % of each joint's disturbance on average (B: 0.01 N·m, 2 % of its ±0.55 N·m
    # range) and never off by more than 15 % (B 0.03 N·m)
    assert np.all(late.mean(axis=0) < np.maximum(0.05 * np.abs(D_TRUE), 0.01)), late.mean(axis=0)
    assert np.all(late.max(axis=0) < np.maximum(0.15 * np.abs(D_TRUE), 0.03)), late.max(axis=0)


def test_covariance_stays_symmetric_positive_and_bounded(model: FastMLP) -> None:
    rng = np.random.default_rng(1)
    s = settings(process_std=5.0)
    est = DisturbanceEstimator(model, s)
    d, cov = np.zeros(4), est.initial_cov()
    cap = np.diag(est.initial_cov())
    for _ in range(500):
        x = np.r_[rng.uniform(0.5, 2.5, 4), rng.normal(0, 0.3, 4)]
        u = rng.uniform(-3.0, 3.0, 4) * np.array([1, 1, 1, 0.1])
        step = est.update(d, np.ones(4), cov, x, u, model.step(x, u) + rng.normal(0, 0.05, 8))
        d, cov = step.d, step.cov
        np.testing.assert_allclose(cov, cov.T, atol=1e-15)
        assert np.linalg.eigvalsh(cov).min() > -1e-12
        assert np.all(np.diag(cov) <= cap + 1e-12)
        assert np.all(np.abs(d) <= np.array(s.limit) + 1e-12)
    assert np.all(np.diag(cov)[:4] < 0.5 * cap[:4])  # informative data shrink it


def test_a_command_that_moves_nothing_leaves_the_estimate_and_caps_the_covariance() -> None:
    """Where the model says torque does nothing (B = 0), the residual says nothing about d: d̂ stays, P grows by W
    each period only up to its initial value."""

    class Deaf:
        def step_jacobian(self, x: Any, u: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            return np.asarray(x, dtype=float) + 0.01, np.eye(8), np.zeros((8, 4))

    s = settings()
    est = DisturbanceEstimator(Deaf(), s)
    d0 = np.array([0.3, -0.2, 0.1, 0.0])
    d, cov = d0.copy(), 0.01 * est.initial_cov()
    for _ in range(10_000):
        step = est.update(d, np.ones(4), cov, np.zeros(8), np.ones(4), np.full(8, 0.5))
        d, cov = step.d, step.cov
    np.testing.assert_array_equal(d, d0)
    np.testing.assert_allclose(np.diag(cov)[:4], np.square(s.initial_std), rtol=1e-12)


def test_a_broken_prediction_keeps_the_estimate() -> None:
    class Broken:
        def step_jacobian(self, x: Any, u: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            return np.full(8, np.nan), np.eye(8), np.ones((8, 4))

    est = DisturbanceEstimator(Broken(), settings())
    step = est.update(np.ones(4), np.ones(4), est.initial_cov(), np.zeros(8), np.zeros(4), np.zeros(8))
    np.testing.assert_array_equal(step.d, np.ones(4))
    assert np.all(np.isfinite(step.cov))


def test_settings_are_validated() -> None:
    with pytest.raises(ValueError, match="noise_dq"):
        DisturbanceSettings((1.0,) * 4, (0.01,) * 4, (0.0,) * 4, (1.0,) * 4, (1.0,) * 4, 0.05)
    with pytest.raises(ValueError, match="3 values"):
        DisturbanceSettings((1.0,) * 4, (0.01,) * 3, (0.1,) * 4, (1.0,) * 4, (1.0,) * 4, 0.05)


def _delayed_loop(model: FastMLP, ctl: NNMPC, steps: int, delay: int = 1) -> list[np.ndarray]:
    """The controller against the model-with-d plant; the command computed at t_k acts over [t_(k+delay),
    t_(k+delay+1)] (delay 1: the ROS loop's timing); zero torque acts before the first command."""
    rng = np.random.default_rng(2)
    x = np.array([2.0, 1.6, 1.4, 1.6, 0.0, 0.0, 0.0, 0.0])
    queue = [np.zeros(4)] * delay
    estimates = []
    for k in range(steps):
        res = ctl.solve(x[:4], x[4:], reference(k), now=0.05 * k)
        queue.append(res.u)
        acting = queue.pop(0)
        x = model.step(x, acting + D_TRUE) + np.r_[rng.normal(0, NOISE_Q, 4), rng.normal(0, NOISE_DQ, 4)]
        estimates.append(ctl.disturbance.copy())
    return estimates


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_the_controller_estimates_the_disturbance_through_the_command_delay(model: FastMLP, delay: int) -> None:
    """The controller pairs each measured period with the command that acted over it (the one sent ``delay``
    solves earlier) and so finds d; the problem then predicts with it."""
    cfg = MPCConfig(delay_steps=delay, delay_fraction=0.0, disturbance_process_std=(1.0, 1.0, 1.0, 0.1),
                    max_solve_ms=1000.0, **D_ONLY)
    ctl = NNMPC(model, cfg)
    estimates = np.array(_delayed_loop(model, ctl, 120, delay))
    assert np.all(estimates[: delay + 1] == 0.0)  # no update before a command of ours acted for a whole period
    late = np.abs(estimates[-40:] - D_TRUE)
    # over the last 2 s: within 10 % of each joint's disturbance on average (B: 0.02 N·m), never beyond 25 %
    assert np.all(late.mean(axis=0) < np.maximum(0.10 * np.abs(D_TRUE), 0.02)), late.mean(axis=0)
    assert np.all(late.max(axis=0) < np.maximum(0.25 * np.abs(D_TRUE), 0.04)), late.max(axis=0)
    np.testing.assert_allclose(ctl.problem.disturbance, ctl.disturbance)


def test_a_misaligned_delay_estimates_worse(model: FastMLP) -> None:
    """The same plant (one period of delay) with the controller told there is none: the pairing of states and
    commands is wrong and so is the estimate — the alignment is what the test above checks."""
    def told(delay: int) -> NNMPC:
        return NNMPC(model, MPCConfig(delay_steps=delay, delay_fraction=0.0, max_solve_ms=1000.0, **D_ONLY))

    right = np.array(_delayed_loop(model, told(1), 120, 1))
    wrong = np.array(_delayed_loop(model, told(0), 120, 1))
    err_right = np.abs(right[-40:] - D_TRUE).mean()
    err_wrong = np.abs(wrong[-40:] - D_TRUE).mean()
    assert err_wrong > 2 * err_right


def test_a_gap_in_the_clock_skips_the_update(model: FastMLP) -> None:
    ctl = NNMPC(model, MPCConfig(max_solve_ms=1000.0))
    x = np.array([2.0, 1.6, 1.4, 1.6, 0.0, 0.0, 0.0, 0.0])
    for k in range(3):
        ctl.solve(x[:4], x[4:], x[:4], now=0.05 * k)
    updates = ctl.snapshot().disturbance_updates
    assert updates == 1
    ctl.solve(x[:4], x[4:], x[:4], now=0.3)  # 0.2 s since the last state: not one model step
    assert ctl.snapshot().disturbance_updates == updates
    ctl.solve(x[:4], x[4:], x[:4], now=0.35)
    assert ctl.snapshot().disturbance_updates == updates + 1


def test_estimator_off_predicts_without_disturbance(model: FastMLP) -> None:
    ctl = NNMPC(model, MPCConfig(disturbance_estimate=False, max_solve_ms=1000.0))
    _delayed_loop(model, ctl, 20)
    assert np.all(ctl.disturbance == 0.0) and np.all(ctl.problem.disturbance == 0.0)


def test_the_residual_noise_grows_with_speed_and_command_steps(model: FastMLP) -> None:
    """V's velocity variance is σ² + (c_v·q̇)² + (c_u·Δu)² per joint (the larger speed of the period's ends), the
    position variance scaled alike: the filter listens less during a fast transient."""
    s = DisturbanceSettings((1.0,) * 4, (0.002,) * 4, (0.05,) * 4, (3.0,) * 4, (6.0,) * 4, 0.05,
                            noise_per_speed=(0.1,) * 4, noise_per_torque=(0.04,) * 4)
    est = DisturbanceEstimator(model, s)
    x0 = np.array([2.0, 1.6, 1.4, 1.6, 0.0, 0.5, 0.0, 0.0])
    x1 = np.array([2.0, 1.6, 1.4, 1.6, 0.0, 0.0, -1.0, 0.0])
    v = np.diag(est.noise(x0, x1, np.array([0.0, 0.0, 0.0, 2.0])))
    expected_dq = 0.05**2 + np.array([0.0, 0.05**2, 0.1**2, 0.08**2])
    np.testing.assert_allclose(v[4:], expected_dq)
    np.testing.assert_allclose(v[:4], 0.002**2 * expected_dq / 0.05**2)
    # a slower update for the same residual while moving
    cov = est.initial_cov()
    rest = np.r_[x0[:4], np.zeros(4)]
    # the same state and residual, with and without a torque step: the step makes the update smaller
    steady = est.update(np.zeros(4), np.ones(4), cov, rest, np.zeros(4), rest + 0.01)
    stepped = est.update(np.zeros(4), np.ones(4), cov, rest, np.zeros(4), rest + 0.01,
                         command_change=np.full(4, 3.0))
    assert np.linalg.norm(stepped.d) < np.linalg.norm(steady.d)


def test_the_input_gain_is_estimated_where_the_command_varies(model: FastMLP) -> None:
    """A plant whose torque per amp differs from the model's by a factor (0.6 on E, 1.5 on C) and a constant torque:
    with the gain estimated, the filter finds both while the commands vary (the PD law on a moving reference)."""
    true_gain = np.array([0.6, 1.0, 1.5, 1.0])
    s = DisturbanceSettings((0.3,) * 3 + (0.03,), (0.002,) * 4, (0.05,) * 4, (3.0, 3.0, 3.0, 0.5),
                            (6.0, 6.0, 6.0, 1.0), 0.05, gain_process_std=(0.05,) * 4, gain_initial_std=(0.5,) * 4)
    est = DisturbanceEstimator(model, s)
    assert est.estimates_gain
    rng = np.random.default_rng(3)
    d, g, cov = np.zeros(4), np.ones(4), est.initial_cov()
    x = np.array([2.0, 1.6, 1.4, 1.6, 0.0, 0.0, 0.0, 0.0])
    measured = x.copy()
    gains = []
    for k in range(400):
        u = pd_command(measured, reference(k))
        x = model.step(x, true_gain * u + D_TRUE)
        previous, measured = measured, x + np.r_[rng.normal(0, NOISE_Q, 4), rng.normal(0, NOISE_DQ, 4)]
        step = est.update(d, g, cov, previous, u, measured)
        d, g, cov = step.d, step.g, step.cov
        gains.append(g.copy())
    late = np.array(gains[-100:])
    assert np.all(np.abs(late.mean(axis=0) - true_gain)[:3] < 0.15), late.mean(axis=0)
    assert np.all(late >= s.gain_range[0]) and np.all(late <= s.gain_range[1])


def test_the_input_gain_follows_a_light_joint_up_to_its_configured_ceiling(model: FastMLP) -> None:
    """A joint that answers a torque five times more than the model predicts (a light wrist with little friction):
    the estimate climbs past the former fixed ceiling of 3 when ``disturbance_gain_max`` allows it, and stops at the
    ceiling when it does not."""
    true_gain = np.array([1.0, 1.0, 5.0, 1.0])
    finals = {}
    for ceiling in (3.0, 10.0):
        config = MPCConfig(disturbance_gain_max=ceiling)
        assert config.disturbance_settings().gain_range == (0.3, ceiling)
        s = replace(config.disturbance_settings(), process_std=(0.3,) * 4, gain_process_std=(0.2,) * 4,
                    gain_initial_std=(1.0,) * 4, noise_per_speed=(), noise_per_torque=())
        est = DisturbanceEstimator(model, s)
        d, g, cov = np.zeros(4), np.ones(4), est.initial_cov()
        x = np.array([2.0, 1.6, 1.4, 1.6, 0.0, 0.0, 0.0, 0.0])
        rng = np.random.default_rng(4)
        for k in range(400):
            u = 0.2 * pd_command(x, reference(k))
            previous = x
            x = model.step(x, true_gain * u) + np.r_[rng.normal(0, NOISE_Q, 4), rng.normal(0, NOISE_DQ, 4)]
            step = est.update(d, g, cov, previous, u, x)
            d, g, cov = step.d, step.g, step.cov
        finals[ceiling] = g[2]
    assert finals[3.0] == pytest.approx(3.0)
    assert 4.0 < finals[10.0] < 6.5, finals


def test_the_gain_ceiling_is_validated() -> None:
    with pytest.raises(MPCConfigError, match="disturbance_gain_max"):
        MPCConfig(disturbance_gain_max=0.5)
    with pytest.raises(MPCConfigError, match="disturbance_gain_max"):
        MPCConfig(disturbance_gain_max=float("nan"))


DAMPING_TRUE = np.array([1.5, 0.0, -0.4, 0.0])
"""[N·m·s/rad] the damping the synthetic plant has beyond the model's: more on E, less on C."""


def damping_settings(limit: tuple[float, ...]) -> DisturbanceSettings:
    """A filter with d and β (no input gain): the synthetic damped plant's right answer is D_TRUE and DAMPING_TRUE."""
    return DisturbanceSettings((0.3,) * 3 + (0.03,), (0.002,) * 4, (0.05,) * 4, (3.0, 3.0, 3.0, 0.5),
                               (6.0, 6.0, 6.0, 1.0), 0.05, damping_process_std=(0.02,) * 4,
                               damping_initial_std=(1.0, 1.0, 1.0, 0.2), damping_limit=limit)


def run_damped_plant(model: FastMLP, est: DisturbanceEstimator, steps: int, seed: int) -> list[DisturbanceUpdate]:
    """Every update of ``est`` over ``steps`` periods of the PD law on the synthetic plant x⁺ = f(x, u + D_TRUE −
    DAMPING_TRUE⊙q̇) with measurement noise."""
    rng = np.random.default_rng(seed)
    d, g, beta, cov = np.zeros(4), np.ones(4), np.zeros(4), est.initial_cov()
    x = np.array([2.0, 1.6, 1.4, 1.6, 0.0, 0.0, 0.0, 0.0])
    measured = x.copy()
    updates = []
    for k in range(steps):
        u = pd_command(measured, reference(k))
        x = model.step(x, u + D_TRUE - DAMPING_TRUE * x[4:])
        previous, measured = measured, x + np.r_[rng.normal(0, NOISE_Q, 4), rng.normal(0, NOISE_DQ, 4)]
        step = est.update(d, g, cov, previous, u, measured, damping=beta)
        d, g, beta, cov = step.d, step.g, step.damping, step.cov
        updates.append(step)
    return updates


def test_the_damping_the_model_lacks_is_estimated_while_the_joints_move(model: FastMLP) -> None:
    """A plant damped more on E (+1.5 N·m·s/rad) and less on C (−0.4) than the model, with a constant torque: with β
    estimated, the filter finds it from the moving joints (its regressor −B·q̇ differs from d's B and g's B·u), and
    the covariance grows to 3n × 3n."""
    s = damping_settings((3.0, 3.0, 3.0, 0.5))
    est = DisturbanceEstimator(model, s)
    assert est.estimates_damping and not est.estimates_gain
    assert est.initial_cov().shape == (12, 12)
    late = np.array([step.damping for step in run_damped_plant(model, est, 400, seed=4)[-100:]])
    assert np.all(np.abs(late.mean(axis=0) - DAMPING_TRUE)[[0, 2]] < 0.3), late.mean(axis=0)
    # without a damping limit nothing is estimated, whatever the priors
    off = DisturbanceEstimator(model, replace(s, damping_limit=(0.0,) * 4))
    assert not off.estimates_damping and off.initial_cov().shape == (8, 8)


def test_a_damping_limit_holds_and_a_zero_limit_leaves_that_joint_without_a_state(model: FastMLP) -> None:
    """C's β clamped at 0.2 against a true −0.4 sits on the clamp; E, with a zero limit, keeps β = 0 and no
    variance (its prior is zeroed), whatever its configured prior."""
    est = DisturbanceEstimator(model, damping_settings((0.0, 3.0, 0.2, 0.5)))
    assert est.estimates_damping
    assert est.initial_cov()[8, 8] == 0.0 and est.initial_cov()[10, 10] > 0.0
    updates = run_damped_plant(model, est, 300, seed=5)
    for step in updates:
        assert step.damping[0] == 0.0 and step.cov[8, 8] == 0.0
    late = np.array([step.damping[2] for step in updates[-100:]])
    assert late.min() == -0.2 and late.max() < -0.19, late  # pressed against its clamp (the truth is -0.4)


def test_the_controller_plans_with_the_estimated_damping(model: FastMLP) -> None:
    """The controller's β̂ reaches the plan (problem.damping) and its memory round-trips through a snapshot."""
    cfg = MPCConfig().replace(disturbance_damping_initial_std=(1.0, 1.0, 1.0, 0.2),
                              disturbance_damping_process_std=(0.1,) * 4,
                              disturbance_damping_limit=(3.0, 3.0, 3.0, 0.5))
    ctl = NNMPC(model, cfg)
    x = np.array([2.0, 1.6, 1.4, 1.6, 0.0, 0.0, 0.0, 0.0])
    for k in range(40):
        res = ctl.solve(x[:4], x[4:], reference(k), now=k * 0.05)
        x = model.step(x, res.u + D_TRUE - DAMPING_TRUE * x[4:])
    assert np.any(ctl.damping != 0.0)
    np.testing.assert_array_equal(ctl.problem.damping, ctl.damping)
    memory = ctl.snapshot()
    assert memory.disturbance_cov.shape == (12, 12)
    ctl.restore(type(memory).from_dict(memory.as_dict()))
    np.testing.assert_array_equal(ctl.damping, memory.disturbance_damping)
