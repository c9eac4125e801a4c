"""Tier 1: the compiled cost kernel against the numpy oracle and finite differences; the disturbance as specified; the
fractional command lag of the same-cycle mode; the QP; the solvers' guarantees (feasible, never worse than a
feasible warm start, an active limit held); the model's public weights view."""

from __future__ import annotations

import cost_oracle
import numpy as np
import pytest
from test_mpc import R1, UNIT_WEIGHTS, X0, make_model, paper

from reach_nnmpc.model.fast import FastMLP
from reach_nnmpc.mpc.config import MPCConfig, MPCConfigError
from reach_nnmpc.mpc.controller import NNMPC
from reach_nnmpc.mpc.kernel import PlanKernel
from reach_nnmpc.mpc.problem import MPCProblem, Weights
from reach_nnmpc.mpc.qp import solve_qp
from reach_nnmpc.mpc.solvers import SqpSolver, make_solver, reference_solve

RTOL = 1e-10
CASES = [  # (activation, blocks, with a disturbance and a damping of either sign)
    ("relu", None, False), ("relu", (1, 2, 4), True), ("relu", None, True), ("tanh", None, True),
    ("tanh", (1, 2, 4), False), ("softplus", (2, 5), True),
]


def _problem(activation: str, blocks: tuple[int, ...] | None, disturbed: bool,
             seed: int = 3) -> tuple[MPCProblem, FastMLP]:
    model = make_model(seed, activation)
    problem = MPCProblem(model, paper(blocks=blocks))
    rng = np.random.default_rng(seed)
    problem.set_state(X0, R1, [0.1, 0.0, 0.0, -0.1], u_prev=[0.5, 1.0, 0.0, 0.1], integral=[0.1, 0.2, -0.1, 0.05],
                      weights=Weights.from_config(problem.config).scaled(q1=[1, 2, 0.5, 1], r=[1, 2, 3, 4]),
                      bias=rng.normal(0, 0.01, 8), disturbance=rng.normal(0, 0.5, 4) if disturbed else None,
                      damping=rng.normal(0, 0.5, 4) if disturbed else None)
    return problem, model


def _close(actual: np.ndarray, expected: np.ndarray) -> None:
    scale = float(np.max(np.abs(expected))) if np.size(expected) else 1.0
    np.testing.assert_allclose(actual, expected, rtol=RTOL, atol=RTOL * scale)


@pytest.mark.parametrize(("activation", "blocks", "disturbed"), CASES)
def test_kernel_matches_the_numpy_oracle(activation: str, blocks: tuple[int, ...] | None, disturbed: bool) -> None:
    problem, model = _problem(activation, blocks, disturbed)
    rng = np.random.default_rng(11)
    for _ in range(5):
        v = rng.uniform(-1, 1, problem.n_vars)
        expected = cost_oracle.rollout(problem, model, v)
        evaluation = problem.evaluate(v)
        _close(evaluation.states, expected.states)
        _close(evaluation.margins, expected.margins)
        assert evaluation.cost == pytest.approx(expected.cost, rel=RTOL)
        grad, jac, hess = cost_oracle.derivatives(problem, model, v)
        d = problem.derivatives(v, hessian=True)
        assert d.hessian is not None
        assert d.evaluation.cost == pytest.approx(expected.cost, rel=RTOL)
        _close(d.gradient, grad)
        _close(d.jacobian, jac)
        _close(d.hessian, hess)


@pytest.mark.parametrize(("activation", "blocks", "disturbed"), CASES)
def test_gradient_and_jacobian_match_finite_differences(activation: str, blocks: tuple[int, ...] | None,
                                                        disturbed: bool) -> None:
    problem, _ = _problem(activation, blocks, disturbed)
    rng = np.random.default_rng(2)
    for _ in range(3):
        v = rng.uniform(-0.7, 0.7, problem.n_vars)
        d = problem.derivatives(v)
        eps = 1e-6
        grad_fd = np.zeros(problem.n_vars)
        jac_fd = np.zeros_like(d.jacobian)
        for i in range(problem.n_vars):
            step = np.zeros(problem.n_vars)
            step[i] = eps
            grad_fd[i] = (problem.cost(v + step) - problem.cost(v - step)) / (2 * eps)
            jac_fd[:, i] = (problem.margins(v + step) - problem.margins(v - step)) / (2 * eps)
        np.testing.assert_allclose(d.gradient, grad_fd, rtol=1e-5, atol=1e-6 * np.abs(d.gradient).max())
        np.testing.assert_allclose(d.jacobian, jac_fd, atol=1e-7)


def test_gauss_newton_hessian_is_twice_the_residual_jacobian_product() -> None:
    """H = 2·∂ρᵀ∂ρ with ∂ρ by finite differences of the oracle's residuals (J = ‖ρ‖² checked too)."""
    problem, model = _problem("relu", (1, 2, 4), True)
    v = np.random.default_rng(4).uniform(-0.5, 0.5, problem.n_vars)
    rho = cost_oracle.rollout(problem, model, v).residuals
    assert rho @ rho == pytest.approx(problem.cost(v), rel=RTOL)
    eps = 1e-6
    jr = np.column_stack([(cost_oracle.rollout(problem, model, v + eps * e).residuals
                           - cost_oracle.rollout(problem, model, v - eps * e).residuals) / (2 * eps)
                          for e in np.eye(problem.n_vars)])
    hessian = problem.derivatives(v, hessian=True).hessian
    assert hessian is not None
    np.testing.assert_allclose(hessian, 2 * jr.T @ jr, rtol=1e-5, atol=1e-6 * np.abs(hessian).max())
    assert np.min(np.linalg.eigvalsh(hessian)) > 0  # the Δu terms make it positive definite


def test_disturbance_is_added_to_the_command_the_model_sees() -> None:
    """States and cost with (u, u_prev, d) equal those with (u + d, u_prev + d, 0): d enters where the command does and
    is constant, so Δu does not change; zero is the default; derivatives with d match the oracle (the kernel test);
    the torque bounds stay on the command."""
    model = make_model(5)
    cfg = paper(blocks=None)
    d = np.array([0.3, -0.5, 0.2, 0.05])
    u = np.random.default_rng(1).uniform(-0.5, 0.5, (7, 4)) * cfg.array("u_max")  # u + d inside the box
    u_prev = np.array([0.5, 1.0, 0.0, 0.1])
    with_d, shifted, plain = MPCProblem(model, cfg), MPCProblem(model, cfg), MPCProblem(model, cfg)
    with_d.set_state(X0, R1, u_prev=u_prev, disturbance=d)
    shifted.set_state(X0, R1, u_prev=u_prev + d)
    plain.set_state(X0, R1, u_prev=u_prev)
    a, b = with_d.evaluate(with_d.to_v(u)), shifted.evaluate(shifted.to_v(u + d))
    _close(a.states, b.states)
    assert a.cost == pytest.approx(b.cost, rel=RTOL)  # Δu is the same: d is constant
    np.testing.assert_allclose(a.states[1], model.step(X0, u[0] + d), rtol=1e-12)
    assert np.max(np.abs(plain.evaluate(plain.to_v(u)).states - a.states)) > 1e-4
    np.testing.assert_array_equal(plain.disturbance, np.zeros(4))
    ctl = NNMPC(model, paper(solver="sqp", max_solve_ms=1000.0))
    ctl.problem.set_state(X0, R1, disturbance=[5.0, 5.0, 5.0, 0.5])
    res = make_solver(ctl.config).solve(ctl.problem, np.zeros(ctl.problem.n_vars))
    assert res.v is not None and np.all(np.abs(res.v) <= 1.0)  # bounds on u, not on u + d


def test_bad_disturbance_and_delay_fraction_are_clear_errors() -> None:
    problem = MPCProblem(make_model(), paper())
    with pytest.raises(ValueError, match="disturbance: expected 4 values"):
        problem.set_state(X0, R1, disturbance=[1.0, 2.0])
    with pytest.raises(ValueError, match="disturbance: contains NaN"):
        problem.set_state(X0, R1, disturbance=[1.0, float("nan"), 0.0, 0.0])
    with pytest.raises(MPCConfigError, match="delay_fraction must be a number in"):
        MPCConfig(delay_fraction=1.0, delay_steps=0)
    with pytest.raises(MPCConfigError, match="needs delay_steps = 0"):
        MPCConfig(delay_fraction=0.4, delay_steps=1)


def test_delay_fraction_plans_from_the_state_a_fraction_of_a_period_ahead() -> None:
    """Same-cycle mode (delay_steps 0, delay_fraction α): the command in force now acts for α of a period before the
    plan's u_0: the plan starts at x + α·(f(x, u_now) + bias − x), the integral advances by α·dt·e there, and the
    one-step prediction the model correction compares with the next state is α of the way back along the first
    step; α = 0 plans from the measured state."""
    model = make_model(2)
    ctl = NNMPC(model, paper(solver="slsqp", delay_steps=0, delay_fraction=0.4, model_correction=0.0,
                                 max_solve_ms=1000.0))
    ctl.set_last_command([0.5, -0.5, 0.2, 0.1])
    integral_before = ctl.integral.copy()
    res = ctl.solve(X0[:4], X0[4:], R1)
    ahead = X0 + 0.4 * (model.step(X0, [0.5, -0.5, 0.2, 0.1]) - X0)
    np.testing.assert_allclose(ctl.problem.x0, ahead, rtol=1e-12)
    np.testing.assert_allclose(res.predicted[0], ahead, rtol=1e-12)
    assert res.delay_states is not None and res.delay_states.shape == (2, 8)
    np.testing.assert_allclose(res.delay_states[0], X0)
    limit = ctl.config.integral_limit
    measured_integral = np.clip(integral_before + 0.05 * (R1 - X0[:4]), -limit, limit)
    np.testing.assert_allclose(ctl.problem.integral, measured_integral + 0.4 * 0.05 * (R1 - ahead[:4]), rtol=1e-12)
    np.testing.assert_allclose(ctl.snapshot().last_prediction, ahead + 0.6 * (res.predicted[1] - ahead), rtol=1e-12)
    plain = NNMPC(model, paper(solver="slsqp", delay_steps=0, delay_fraction=0.0, max_solve_ms=1000.0))
    plain.solve(X0[:4], X0[4:], R1)
    np.testing.assert_allclose(plain.problem.x0, X0)


def test_every_fast_activation_compiles_and_other_models_are_refused() -> None:
    for activation in ("relu", "tanh", "softplus"):
        assert MPCProblem(make_model(activation=activation), paper()).kernel is not None
    with pytest.raises(ValueError, match="FastMLP"):
        MPCProblem(object(), paper())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="block_of_step"):
        PlanKernel(make_model(), 7, [0, 2, 2, 2, 2, 2, 2])


def test_folded_weights_view_is_read_only_and_reproduces_the_model() -> None:
    model = make_model(7, "tanh")
    folded = model.folded
    for array in (*folded.weights, *folded.biases, folded.output_scale, folded.output_offset):
        with pytest.raises(ValueError, match="read-only"):
            array[...] = 0.0
    x, u = np.random.default_rng(0).normal(size=(2, 8)), np.random.default_rng(1).normal(size=(2, 4))
    a = np.hstack([x, u])
    for w, b in zip(folded.weights[:-1], folded.biases[:-1], strict=True):
        a = np.tanh(a @ w.T + b)
    delta = folded.output_offset + folded.output_scale * np.tanh(a @ folded.weights[-1].T + folded.biases[-1])
    np.testing.assert_allclose(delta, model.delta(x, u), rtol=1e-12)


# --- the QP ---------------------------------------------------------------------------------------------------------
def test_qp_solution_satisfies_the_kkt_conditions() -> None:
    rng = np.random.default_rng(0)
    for _ in range(5):
        n, rows = 12, 60
        half = rng.normal(size=(n, n))
        h = half @ half.T + 0.1 * np.eye(n)
        g = rng.normal(size=n) * 10
        a = rng.normal(size=(rows, n))
        a /= np.linalg.norm(a, axis=1)[:, None]
        inside = rng.uniform(-0.5, 0.5, n)  # a feasible point; p = 0 violates some rows (no feasible start needed)
        b = a @ inside + rng.uniform(0.0, 0.3, rows)
        assert np.any(b < 0)
        p, lam = np.zeros(n), np.zeros(rows)
        assert solve_qp(h, g, a, b, 1e-9, 50, p, lam) >= 0
        assert np.max(a @ p - b) < 1e-8  # primal feasible
        assert np.min(lam) >= 0  # dual feasible
        np.testing.assert_allclose(h @ p + g + a.T @ lam, 0, atol=1e-7)  # stationary
        assert np.max(np.abs(lam * (b - a @ p))) < 1e-7  # complementary
    p = np.zeros(2)
    assert solve_qp(np.eye(2), np.array([1.0, -2.0]), np.zeros((0, 2)), np.zeros(0), 1e-9, 50, p, np.zeros(0)) == 0
    np.testing.assert_allclose(p, [-1.0, 2.0])


# --- solvers ---------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("solver", ["cobyla", "slsqp", "sqp"])
def test_never_worse_than_a_feasible_warm_start_and_constraints_hold(solver: str) -> None:
    """Random states near and away from the limits, random feasible warm starts."""
    cfg = paper(solver=solver, max_solve_ms=1000.0, **UNIT_WEIGHTS)
    model = make_model(4)
    problem = MPCProblem(model, cfg)
    rng = np.random.default_rng(5)
    seen = 0
    for _ in range(12):
        x0 = np.r_[rng.uniform(0.02, 0.4, 4), rng.normal(0, 0.3, 4)]  # near q_min
        problem.set_state(x0, rng.uniform(0.0, 0.5, 4), u_prev=rng.uniform(-1, 1, 4))
        v0 = rng.uniform(-0.3, 0.3, problem.n_vars)
        start = problem.evaluate(v0)
        if start.max_violation > cfg.constraint_tol:
            continue
        seen += 1
        res = make_solver(cfg).solve(problem, v0)
        assert res.v is not None
        assert res.cost <= start.cost + 1e-12
        assert res.max_violation <= cfg.constraint_tol
        assert np.all(np.abs(res.v) <= 1.0)
    assert seen >= 4


@pytest.mark.parametrize(("seed", "blocks"), [(1, None), (2, (1, 2, 4)), (5, None)])
def test_sqp_converges_to_the_reference_on_a_smooth_model(seed: int, blocks: tuple[int, ...] | None) -> None:
    """Cold start, softplus network (smooth: no kinks to stall on), tight tolerances: the SQP reaches the tightly
    converged SLSQP reference to 1e-5 (measured 1e-8..3e-7 on these seeds)."""
    cfg = paper(solver="sqp", max_solve_ms=2000.0, blocks=blocks, sqp_ftol=1e-10, sqp_xtol=1e-8,
                    **UNIT_WEIGHTS)
    problem, _ = _problem("softplus", blocks, False, seed=seed)
    problem.set_state(X0, R1, u_prev=[0.5, 1.0, 0.0, 0.1], weights=Weights.from_config(cfg))
    res = SqpSolver(cfg, maxiter=60).solve(problem, np.zeros(problem.n_vars))
    ref = reference_solve(problem, [np.zeros(problem.n_vars), *([] if res.v is None else [res.v])])
    assert res.v is not None and ref.v is not None
    assert res.status == "converged"
    assert (res.cost - ref.cost) / ref.cost < 1e-5


def test_sqp_with_an_infeasible_start_returns_a_feasible_point_or_none() -> None:
    """A start that violates the lower limit: the elastic QP steps towards feasibility; the answer is feasible."""
    # the random model's torque inputs are scaled for about ±6 N·m: a bound that keeps full torque informative
    cfg = paper(solver="sqp", max_solve_ms=1000.0, u_min=(-6.0, -6.0, -6.0, -0.55), u_max=(6.0, 6.0, 6.0, 0.55),
                **UNIT_WEIGHTS)
    problem = MPCProblem(make_model(4), cfg)
    problem.set_state(np.r_[0.05, 1.0, 1.0, 1.0, -0.3, 0.0, 0.0, 0.0], np.r_[0.0, 1.0, 1.0, 1.0])
    v0 = -np.ones(problem.n_vars)  # full negative torque into the limit
    assert problem.evaluate(v0).max_violation > cfg.constraint_tol
    res = SqpSolver(cfg).solve(problem, v0)
    assert res.v is None or res.max_violation <= cfg.constraint_tol


@pytest.mark.parametrize("solver", ["cobyla", "slsqp", "sqp"])
def test_an_active_joint_limit_holds(solver: str) -> None:
    """A reference beyond joint E's upper limit, just below it: the plan stops at the limit (a margin close to 0, so
    the constraint is active) and never past it; the warm start (full negative torque) is feasible."""
    cfg = paper(solver=solver, max_solve_ms=1000.0, **UNIT_WEIGHTS)
    problem = MPCProblem(make_model(4), cfg)
    hi = problem.q_hi[0]
    problem.set_state(np.r_[hi - 0.05, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0], np.r_[hi + 0.5, 1.0, 1.0, 1.0])
    unconstrained = MPCProblem(make_model(4), cfg.replace(q_max=(hi + 10.0, *cfg.q_max[1:])))
    unconstrained.set_state(problem.x0, problem.r_q)
    free = SqpSolver(cfg, maxiter=50).solve(unconstrained, np.zeros(problem.n_vars))
    assert free.v is not None and problem.evaluate(free.v).max_violation > 1e-3  # the limit matters here
    v0 = -np.ones(problem.n_vars)
    assert problem.evaluate(v0).max_violation <= cfg.constraint_tol
    res = make_solver(cfg).solve(problem, v0)
    assert res.v is not None and res.max_violation <= cfg.constraint_tol
    assert float(np.min(problem.evaluate(res.v).margins)) < 0.05


def test_sqp_restart_from_zero_keeps_the_better_answer() -> None:
    """With sqp_restart_iters the answer is the better of the warm-started run and the short run from zero torque
    (each reproduced alone here), and it is feasible."""
    cfg = paper(solver="sqp", max_solve_ms=1000.0, sqp_restart_iters=0, **UNIT_WEIGHTS)
    problem, _ = _problem("relu", (1, 2, 4), True, seed=6)
    problem.set_state(X0, R1, u_prev=[0.5, 1.0, 0.0, 0.1], weights=Weights.from_config(cfg))
    v0 = np.random.default_rng(8).uniform(-0.3, 0.3, problem.n_vars)
    zero = problem.to_v(np.zeros((7, 4)))
    warm = SqpSolver(cfg).solve(problem, v0)
    short = SqpSolver(cfg, maxiter=3).solve(problem, zero)
    both = SqpSolver(cfg.replace(sqp_restart_iters=3)).solve(problem, v0)
    assert warm.v is not None and short.v is not None and both.v is not None
    assert both.cost == pytest.approx(min(warm.cost, short.cost), rel=1e-12)
    assert both.max_violation <= cfg.constraint_tol
    assert both.evaluations == warm.evaluations + short.evaluations


def test_feedback_warm_starts_roll_out_through_the_problem_s_own_model() -> None:
    """Each feedback candidate's command k is the PD law at the state the kernel predicts for step k — with the
    problem's disturbance and damping — so the candidate is a plan of the model the solver optimises."""
    from reach_nnmpc.mpc.warm_start import FEEDBACK_BAND, feedback_plan

    problem, _ = _problem("tanh", None, True)
    assert np.any(problem.damping != 0) and np.any(problem.disturbance != 0)
    u_hold = np.array([0.2, -0.1, 0.0, 0.05])
    lo, hi = problem.u_center - problem.u_half, problem.u_center + problem.u_half
    gain = problem.u_half / FEEDBACK_BAND
    n = problem.n_joints
    for lead in (0.15, 0.5):
        plan = feedback_plan(problem, u_hold, lead)
        states = problem.evaluate(problem.to_v(plan)).states
        expected = np.clip(u_hold + gain * ((problem.r_q - states[:-1, :n]) + lead * (problem.r_dq - states[:-1, n:])),
                           lo, hi)
        np.testing.assert_allclose(plan, expected, atol=1e-9)
