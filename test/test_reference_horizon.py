"""A reference per step of the horizon (a trajectory sampled ahead) in the MPC problem, its compiled kernel and the
controller: the kernel equals the numpy oracle (test/cost_oracle.py) and its derivatives the finite differences,
and a constant reference given as equal rows is the paper's problem unchanged."""

from __future__ import annotations

import numpy as np
import pytest
from cost_oracle import derivatives, rollout
from test_mpc import R1, X0, make_model

from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.controller import NNMPC
from reach_nnmpc.mpc.problem import MPCProblem

N, n = 7, 4


def _moving_reference(horizon: int = N) -> tuple[np.ndarray, np.ndarray]:
    """A reference moving at 0.4 rad/s on every joint, sampled at the predicted states' times."""
    velocity = np.array([0.4, -0.4, 0.3, 0.5])
    t = 0.05 * np.arange(1, horizon + 1)[:, None]
    return R1 + velocity * t, np.tile(velocity, (horizon, 1))


def _problem() -> MPCProblem:
    return MPCProblem(make_model(), MPCConfig(blocks=None))


def test_kernel_and_oracle_agree_on_a_per_step_reference() -> None:
    r_q, r_dq = _moving_reference()
    rng = np.random.default_rng(3)
    model = make_model()
    problem = MPCProblem(model, MPCConfig(blocks=None))
    problem.set_state(X0, r_q, r_dq, u_prev=[0.5, 1.0, 0.0, 0.1], integral=[0.1, 0.2, -0.1, 0.05])
    for _ in range(20):
        v = rng.uniform(-1, 1, problem.n_vars)
        compiled, oracle = problem.evaluate(v), rollout(problem, model, v)
        assert compiled.cost == pytest.approx(oracle.cost, rel=1e-10)
        np.testing.assert_allclose(compiled.states, oracle.states, atol=1e-10)
        np.testing.assert_allclose(compiled.margins, oracle.margins, atol=1e-10)
        grad, jac, _ = derivatives(problem, model, v)
        _, kernel_grad, kernel_jac = problem.evaluate_with_derivatives(v)
        np.testing.assert_allclose(kernel_grad, grad, rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(kernel_jac, jac, rtol=1e-8, atol=1e-10)


def test_the_cost_uses_each_steps_reference() -> None:
    """The kernel's cost, written out by hand from its rollout with row k of the reference at step k+1."""
    r_q, r_dq = _moving_reference()
    problem = _problem()
    problem.set_state(X0, r_q, r_dq)
    v = np.random.default_rng(4).uniform(-1, 1, problem.n_vars)
    evaluation = problem.evaluate(v)
    q, dq = evaluation.states[1:, :n], evaluation.states[1:, n:]
    w = problem.weights
    integral = np.cumsum(0.05 * (r_q - q), axis=0)
    du = np.diff(np.vstack([np.zeros(n), problem.to_u(v)]), axis=0)
    expected = float(np.sum(w.p * integral**2) + np.sum(w.q1 * (r_q - q) ** 2) + np.sum(w.q2 * (r_dq - dq) ** 2)
                     + np.sum(w.r * du**2))
    assert evaluation.cost == pytest.approx(expected, rel=1e-12)


def test_gradient_with_a_per_step_reference_matches_finite_differences() -> None:
    r_q, r_dq = _moving_reference()
    problem = _problem()
    problem.set_state(X0, r_q, r_dq, u_prev=[0.5, 1.0, 0.0, 0.1])
    v = np.random.default_rng(5).uniform(-0.8, 0.8, problem.n_vars)
    _, grad, _ = problem.evaluate_with_derivatives(v)
    h = 1e-6
    numeric = np.array([(problem.evaluate(v + h * e).cost - problem.evaluate(v - h * e).cost) / (2 * h)
                        for e in np.eye(problem.n_vars)])
    np.testing.assert_allclose(grad, numeric, rtol=1e-4, atol=1e-6)


def test_a_constant_reference_is_its_rows_repeated() -> None:
    constant, rows = _problem(), _problem()
    constant.set_state(X0, R1, [0.1, 0.0, 0.0, -0.1])
    rows.set_state(X0, np.tile(R1, (N, 1)), np.tile([0.1, 0.0, 0.0, -0.1], (N, 1)))
    v = np.random.default_rng(6).uniform(-1, 1, constant.n_vars)
    assert constant.evaluate(v).cost == rows.evaluate(v).cost


def test_the_controller_takes_one_row_per_period_from_now() -> None:
    """(1 + d + N) rows; equal rows give exactly the constant-reference solve."""
    config = MPCConfig(solver="slsqp", max_solve_ms=1000.0)
    a, b = NNMPC(make_model(), config), NNMPC(make_model(), config)
    rows = 1 + config.delay_steps + config.horizon
    for _ in range(3):
        ra = a.solve(X0[:n], X0[n:], R1, now=None)
        rb = b.solve(X0[:n], X0[n:], np.tile(R1, (rows, 1)), np.zeros((rows, n)), now=None)
        np.testing.assert_array_equal(ra.u, rb.u)


def test_a_moving_reference_pulls_the_plan_along_it() -> None:
    """The same state and the same reference now, but one moving ahead (D at +0.5 rad/s): the plan's end lies
    further along D than the plan for the held reference (one whole period of delay: the rows fall on the plan's
    steps)."""
    config = MPCConfig(solver="slsqp", max_solve_ms=1000.0, delay_steps=1, delay_fraction=0.0)
    rows = 1 + config.delay_steps + config.horizon
    velocity = np.array([0.0, 0.5, 0.0, 0.0])
    t = 0.05 * np.arange(rows)[:, None]
    start = np.array([1.2, 1.3, 1.1, 1.1])
    held = NNMPC(make_model(), config).solve(start, np.zeros(n), start)
    moving = NNMPC(make_model(), config).solve(start, np.zeros(n), start + velocity * t, np.tile(velocity, (rows, 1)))
    assert moving.predicted[-1, 1] > held.predicted[-1, 1]


@pytest.mark.parametrize("shape", [(N, n), (3, n), (1 + 1 + N, 3)])
def test_a_reference_of_the_wrong_shape_is_a_clear_error(shape: tuple[int, int]) -> None:
    controller = NNMPC(make_model(), MPCConfig())
    with pytest.raises(ValueError, match="one row per step"):
        controller.solve(X0[:n], X0[n:], np.ones(shape))


def test_reference_changed_keeps_the_integral_while_following() -> None:
    config = MPCConfig(solver="slsqp", max_solve_ms=1000.0)
    controller = NNMPC(make_model(), config)
    rows = 1 + config.delay_steps + config.horizon
    near = X0[:n] + 0.01  # within the integral window: the integral accumulates
    for k in range(3):
        reference = near + 0.001 * (k + np.arange(rows)[:, None])
        controller.solve(X0[:n], X0[n:], reference, now=0.05 * k, reference_changed=(k == 0))
    assert np.all(np.abs(controller.integral) > 0)
    reference = near + 0.001 * (5 + np.arange(rows)[:, None])
    controller.solve(X0[:n], X0[n:], reference, now=0.15)  # None: compared with the last row 0, a new reference
    assert np.allclose(controller.integral, 0.05 * (reference[0] - X0[:n]))
