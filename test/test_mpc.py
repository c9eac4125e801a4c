"""Tier 1: the NNMPC's cost, derivatives, constraints, solvers, fallback, adaptation, PID and metrics."""

from __future__ import annotations

import numpy as np
import pytest

from reach_nnmpc.model.fast import FastMLP
from reach_nnmpc.mpc.adaptation import AdaptationConfig, AdaptationInput, WeightAdaptation
from reach_nnmpc.mpc.config import SAME_CYCLE_DELAY_FRACTION, MPCConfig, MPCConfigError
from reach_nnmpc.mpc.controller import NNMPC
from reach_nnmpc.mpc.metrics import percentiles, step_metrics
from reach_nnmpc.mpc.pid import JointPID, PIDGains
from reach_nnmpc.mpc.problem import MPCProblem, Weights
from reach_nnmpc.mpc.solvers import CobylaSolver, SlsqpSolver, SolverResult, make_solver, reference_solve

JOINTS = ("axis_e", "axis_d", "axis_c", "axis_b")
X0 = np.array([1.2, 1.3, 1.1, 1.1, 0.1, 0.0, -0.05, 0.1])
R1 = np.array([1.7, 1.8, 1.6, 1.6])
UNIT_WEIGHTS = {"q1": (60.0,) * 4, "q2": (1.0,) * 4, "r": (0.05, 0.05, 0.05, 5.0), "p": (40.0,) * 4}
"""Fixed weights for the solver-accuracy checks on the random model (independent of the tuned defaults)."""


def paper(**changes: object) -> MPCConfig:
    """The paper's problem: horizon 7 (0.35 s) with move blocks [1, 2, 4], over the defaults; the shapes below
    (7 × 4 plans, 28 variables without blocking) are that problem's."""
    return MPCConfig(**{"horizon": 7, "blocks": (1, 2, 4), **changes})  # type: ignore[arg-type]


def make_model(seed: int = 0, activation: str = "relu") -> FastMLP:
    """A random but well-scaled delta-state MLP: Δq of a few 0.01 rad, Δq̇ of a few 0.1 rad/s per step."""
    rng = np.random.default_rng(seed)
    weights = [rng.normal(0, 0.5, (25, 12)), rng.normal(0, 0.3, (25, 25)), rng.normal(0, 0.3, (8, 25))]
    biases = [rng.normal(0, 0.1, 25), rng.normal(0, 0.1, 25), rng.normal(0, 0.1, 8)]
    mean = np.r_[np.full(4, 1.5), np.zeros(8)]
    std = np.r_[np.ones(4), np.full(4, 0.3), np.array([3.0, 3.0, 3.0, 0.3])]
    return FastMLP(weights, biases, mean, std, np.r_[np.full(4, 0.03), np.full(4, 0.3)], np.zeros(8), JOINTS, 0.05,
                   activation=activation)


def loaded_problem(model: FastMLP, config: MPCConfig | None = None) -> MPCProblem:
    problem = MPCProblem(model, config or paper(blocks=None))
    problem.set_state(X0, R1, [0.1, 0.0, 0.0, -0.1], u_prev=[0.5, 1.0, 0.0, 0.1], integral=[0.1, 0.2, -0.1, 0.05])
    return problem


# --- config ----------------------------------------------------------------------------------------------------------
def test_config_defaults() -> None:
    """Properties of the defaults (the tuned values themselves are config/nnmpc.yaml's, test_config_file.py)."""
    from reach_nnmpc.arm import joint_by_name

    cfg = MPCConfig()
    assert cfg.dt == 0.05 and cfg.solver in ("sqp", "cobyla", "slsqp")
    assert sum(cfg.block_lengths) == cfg.horizon and cfg.n_vars == len(cfg.block_lengths) * 4
    assert MPCConfig(blocks=None).n_vars == cfg.horizon * 4
    assert cfg.q_max == (6.10, 3.49, 3.22, 5.70) and cfg.q_min == (0.0, 0.0, 0.0, 0.0)
    # the torque bound stays inside the driver's current clamp (what the model is told is applied is applied)
    clamp = [joint_by_name(j).torque_limit for j in cfg.joints]
    assert all(0 < hi <= c and -c <= lo < 0 for lo, hi, c in zip(cfg.u_min, cfg.u_max, clamp, strict=True))
    assert cfg.max_solve_ms < 50.0  # a guard inside the period
    # the driver's default command_sync: immediate, the command half a period behind its state (bench_latency.py)
    assert (cfg.delay_steps, cfg.delay_fraction) == (0, SAME_CYCLE_DELAY_FRACTION)


@pytest.mark.parametrize(("changes", "match"), [
    ({"horizon": 0}, "horizon"),
    ({"dt": -0.05}, "dt"),
    ({"q1": (1.0, 2.0)}, "q1 has 2 values"),
    ({"r": (1.0, float("nan"), 1.0, 1.0)}, "finite"),
    ({"p": (1.0, -1.0, 1.0, 1.0)}, "weights must be >= 0"),
    ({"u_min": (1.0, -1.0, -1.0, -1.0), "u_max": (1.0, 1.0, 1.0, 1.0)}, "u_min < u_max"),
    ({"solver": "ipopt"}, "unknown solver"),
    ({"max_evals": 0}, "max_evals"),
    ({"max_solve_ms": 0.0}, "max_solve_ms"),
    ({"rhobeg": 5.0, "cobyla_scaling": "box"}, "rhobeg"),
    ({"cobyla_scaling": "newton"}, "cobyla_scaling"),
    ({"sqp_maxiter": 0}, "sqp_maxiter"),
    ({"sqp_restart_iters": -1}, "sqp_restart_iters"),
    ({"delay_steps": -1}, "delay_steps"),
    ({"delay_steps": 1.5}, "delay_steps"),
])
def test_config_validation(changes: dict[str, object], match: str) -> None:
    with pytest.raises(MPCConfigError, match=match):
        MPCConfig(**changes)  # type: ignore[arg-type]


# --- cost, derivatives, constraints ---------------------------------------------------------------------------------
def test_one_rollout_per_point_is_cached() -> None:
    problem = loaded_problem(make_model())
    v = np.zeros(problem.n_vars)
    problem.cost(v)
    problem.margins(v)
    problem.cost(v)
    assert problem.nfev == 1
    problem.cost_and_gradient(v)
    problem.margins_jacobian(v)
    problem.margins(v)
    assert problem.nfev == 2 and problem.ngev == 1


def test_scaling_round_trip_and_box() -> None:
    cfg = paper(u_min=(-2.0, -6.0, -6.0, -0.5), u_max=(4.0, 6.0, 6.0, 0.5), blocks=None)
    problem = MPCProblem(make_model(), cfg)
    u = np.tile([1.0, -3.0, 2.0, 0.25], (7, 1))
    np.testing.assert_allclose(problem.to_u(problem.to_v(u)), u)
    np.testing.assert_allclose(problem.to_u(-np.ones(28))[0], cfg.u_min)
    np.testing.assert_allclose(problem.to_u(np.ones(28))[0], cfg.u_max)


def test_joint_limit_margins_flag_violation() -> None:
    problem = MPCProblem(make_model(), paper())
    problem.set_state(np.r_[0.005, 1.0, 1.0, 1.0, -0.5, 0.0, 0.0, 0.0], R1)  # joint E inside the 0.01 rad margin
    evaluation = problem.evaluate(np.zeros(problem.n_vars))
    assert evaluation.max_violation > 0


# --- solvers and controller -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("solver", ["cobyla", "slsqp", "sqp"])
def test_a_wrong_number_of_variables_is_a_value_error_before_the_kernel(solver: str) -> None:
    """The compiled kernel indexes v without bounds checks: a vector for another horizon or blocking must be refused
    in Python (it used to abort the interpreter inside problem.derivatives)."""
    cfg = paper(solver=solver, blocks=None)
    problem = loaded_problem(make_model(), cfg)
    wrong = np.zeros(16 * 4)  # a horizon-16 vector for the 28-variable problem
    for call in (problem.evaluate, problem.derivatives, lambda v: problem.derivatives(v, hessian=True)):
        with pytest.raises(ValueError, match="expected 28 values"):
            call(wrong)
    with pytest.raises(ValueError, match="expected 28 values"):
        make_solver(cfg).solve(problem, wrong)
    assert problem.evaluate(np.zeros(28)).cost < np.inf  # the right size still works


@pytest.mark.parametrize("solver", ["cobyla", "slsqp", "sqp"])
def test_solvers_respect_bounds_and_limits_and_improve_on_the_warm_start(solver: str) -> None:
    cfg = paper(solver=solver, max_solve_ms=200.0)
    ctl = NNMPC(make_model(), cfg)
    v0 = ctl.problem.to_v(np.zeros((7, 4)))
    res = ctl.solve(X0[:4], X0[4:], R1)
    assert res.fallback is None
    assert res.plan.shape == (7, 4) and res.predicted.shape == (8, 8) and res.u.shape == (4,)
    assert np.all(res.plan >= np.array(cfg.u_min) - 1e-12) and np.all(res.plan <= np.array(cfg.u_max) + 1e-12)
    assert res.max_violation <= cfg.constraint_tol
    assert res.cost <= ctl.problem.evaluate(v0).cost + 1e-9
    assert res.nfev >= 1 and res.solve_ms > 0


@pytest.mark.parametrize(("scaling", "rhobeg"), [("box", 0.3), ("hessian", 1.5)])
def test_cobyla_near_the_tight_reference_solution(scaling: str, rhobeg: float) -> None:
    cfg = paper(max_evals=1000, max_solve_ms=5000.0, xtol=1e-6, rhobeg=rhobeg, cobyla_scaling=scaling,
                    blocks=None, **UNIT_WEIGHTS)
    problem = loaded_problem(make_model(5), cfg)
    v0 = np.zeros(28)
    res = CobylaSolver(cfg).solve(problem, v0)
    ref = reference_solve(problem, [v0, res.v if res.v is not None else v0])
    assert res.v is not None and ref.v is not None
    assert (res.cost - ref.cost) / ref.cost < 0.05  # cold start, non-convex: a loose check


def test_slsqp_converges_to_the_reference() -> None:
    cfg = paper(solver="slsqp", max_solve_ms=2000.0, blocks=None, **UNIT_WEIGHTS)
    problem = loaded_problem(make_model(5), cfg)
    res = SlsqpSolver(cfg).solve(problem, np.zeros(28))
    ref = reference_solve(problem, [np.zeros(28)])
    assert res.v is not None and (res.cost - ref.cost) / ref.cost < 1e-2


class _SpySolver:
    name = "spy"

    def __init__(self, fail_after: int | None = None) -> None:
        self.starts: list[np.ndarray] = []
        self.fail_after = fail_after
        self.inner = SlsqpSolver(paper(solver="slsqp", max_solve_ms=500.0))

    def solve(self, problem: MPCProblem, v0: np.ndarray) -> SolverResult:
        self.starts.append(v0.copy())
        if self.fail_after is not None and len(self.starts) > self.fail_after:
            raise RuntimeError("forced failure")
        return self.inner.solve(problem, v0)


def test_warm_start_is_the_shifted_previous_plan() -> None:
    spy = _SpySolver()
    ctl = NNMPC(make_model(), paper(warm_start_candidates=False, blocks=None), solver=spy)
    ctl.set_last_command([0.5, 1.0, 0.0, 0.1])
    first = ctl.solve(X0[:4], X0[4:], R1)
    np.testing.assert_allclose(ctl.problem.to_u(spy.starts[0]), np.tile([0.5, 1.0, 0.0, 0.1], (7, 1)))
    x1 = first.predicted[1]
    second = ctl.solve(x1[:4], x1[4:], R1)
    # in the model's input units w = ĝ⊙u (the estimated input gain, mpc/disturbance.py)
    assert second.disturbance_gain is not None
    shifted = second.disturbance_gain * np.vstack([first.plan[1:], first.plan[-1:]])
    np.testing.assert_allclose(ctl.problem.to_u(spy.starts[1]), shifted, atol=1e-12)


def test_warm_start_candidates_never_worse_than_the_shift() -> None:
    spy = _SpySolver()
    ctl = NNMPC(make_model(), paper(), solver=spy)
    first = ctl.solve(X0[:4], X0[4:], R1)
    x1 = first.predicted[1]
    ctl.solve(x1[:4], x1[4:], R1)
    shifted = ctl.problem.to_v(np.vstack([first.plan[1:], first.plan[-1:]]))
    assert ctl.problem.evaluate(spy.starts[1]).cost <= ctl.problem.evaluate(shifted).cost


# --- delay compensation ---------------------------------------------------------------------------------------------
def test_delay_compensation_plans_from_the_state_after_the_committed_command() -> None:
    """delay_steps = 1: x_0 of the plan = model.step(measured, last command); Δu_0 against that command; the
    integral continued with the predicted error of the delay step; the next one-step prediction is x̂_(k+1)."""
    model = make_model()
    cfg = paper(solver="slsqp", model_correction=0.0, delay_steps=1, delay_fraction=0.0)
    ctl = NNMPC(model, cfg)
    committed = np.array([0.5, 1.0, 0.0, 0.1])
    ctl.set_last_command(committed)
    res = ctl.solve(X0[:4], X0[4:], R1, now=0.0)
    x1 = model.step(X0, committed)
    np.testing.assert_allclose(ctl.problem.x0, x1, atol=1e-12)
    np.testing.assert_allclose(ctl.problem.u_prev, committed)
    np.testing.assert_allclose(ctl.problem.integral, ctl.integral + 0.05 * (R1 - x1[:4]), atol=1e-12)
    np.testing.assert_allclose(ctl.integral, 0.05 * (R1 - X0[:4]))  # the measured integral is unchanged by it
    assert res.delay_states is not None and res.committed is not None
    np.testing.assert_allclose(res.delay_states, np.vstack([X0, x1]), atol=1e-12)
    np.testing.assert_allclose(res.committed, [committed])
    np.testing.assert_allclose(res.predicted[0], x1, atol=1e-12)  # the plan starts where u_0 takes effect
    np.testing.assert_allclose(ctl.snapshot().last_prediction, x1, atol=1e-12)  # compared with the next measurement
    # next period: the command just returned is the committed one
    nxt = ctl.solve(x1[:4], x1[4:], R1, now=0.05)
    # ... rolled through with the estimate of this period's update (input gain ĝ, disturbance d̂, damping β̂)
    assert nxt.disturbance_gain is not None and nxt.disturbance is not None and nxt.disturbance_damping is not None
    assert np.any(nxt.disturbance != 0.0)  # the estimator did update: the check below covers it
    np.testing.assert_allclose(ctl.problem.x0, model.step(x1, nxt.disturbance_gain * res.u + nxt.disturbance
                                                          - nxt.disturbance_damping * x1[4:]), atol=1e-12)
    np.testing.assert_array_equal(ctl.problem.damping, nxt.disturbance_damping)
    np.testing.assert_allclose(ctl.problem.u_prev, nxt.disturbance_gain * res.u)


def test_no_delay_plans_from_the_measured_state() -> None:
    ctl = NNMPC(make_model(), paper(solver="slsqp", delay_steps=0, delay_fraction=0.0))
    ctl.set_last_command([0.5, 1.0, 0.0, 0.1])
    res = ctl.solve(X0[:4], X0[4:], R1)
    np.testing.assert_allclose(ctl.problem.x0, X0)
    np.testing.assert_allclose(ctl.problem.u_prev, [0.5, 1.0, 0.0, 0.1])
    assert res.committed is not None and res.committed.shape == (0, 4)
    np.testing.assert_allclose(res.predicted[0], X0)


def test_two_step_delay_rolls_through_both_committed_commands_oldest_first() -> None:
    model = make_model()
    ctl = NNMPC(model, paper(solver="slsqp", delay_steps=2, delay_fraction=0.0, model_correction=0.0))
    first = ctl.solve(X0[:4], X0[4:], R1)
    assert first.committed is not None and np.all(first.committed == 0.0)  # nothing sent yet: zero held
    x = first.predicted[0]
    second = ctl.solve(x[:4], x[4:], R1)
    assert second.committed is not None
    np.testing.assert_allclose(second.committed, [first.u, first.u])  # one known command stands in for both
    third = ctl.solve(x[:4], x[4:], R1)
    assert third.committed is not None
    np.testing.assert_allclose(third.committed, [first.u, second.u])
    expected = model.step(model.step(np.r_[x[:4], x[4:]], first.u), second.u)
    np.testing.assert_allclose(ctl.problem.x0, expected, atol=1e-12)


def test_fallback_shifted_plan_then_hold_and_counted() -> None:
    spy = _SpySolver(fail_after=1)
    ctl = NNMPC(make_model(), paper(), solver=spy)
    good = ctl.solve(X0[:4], X0[4:], R1)
    assert good.fallback is None
    x = good.predicted[1]
    actions = []
    for _ in range(8):
        res = ctl.solve(x[:4], x[4:], R1)
        actions.append(res.fallback)
        assert res.status == "error" and res.fallback_reason is not None and "forced failure" in res.fallback_reason
        assert np.all(np.isfinite(res.u))
    assert actions[0] == "shifted_plan"
    assert ctl.last_result is not None
    np.testing.assert_allclose(ctl.last_result.u, ctl.last_u)
    assert actions[-1] == "hold" and "hold" in actions
    assert ctl.fallbacks["error"] == 8 and ctl.fallback_count == 8


def test_fallback_hold_when_the_first_solve_fails() -> None:
    ctl = NNMPC(make_model(), paper(), solver=_SpySolver(fail_after=0))
    ctl.set_last_command([0.1, 0.9, 0.2, 0.0])
    res = ctl.solve(X0[:4], X0[4:], R1)
    assert res.fallback == "hold"
    np.testing.assert_allclose(res.u, [0.1, 0.9, 0.2, 0.0])


def test_cobyla_out_of_budget_without_feasible_point_falls_back() -> None:
    """maxeval = 1 from a state outside the joint limits: no feasible point can be seen, so the solve falls back."""
    ctl = NNMPC(make_model(), paper(max_evals=1))
    res = ctl.solve([-0.3, 1.0, 1.0, 1.0], [-0.5, 0.0, 0.0, 0.0], R1)
    assert res.status == "max_evals" and res.fallback == "hold"
    assert ctl.fallbacks["max_evals"] == 1


@pytest.mark.parametrize("bad", [
    {"q": [np.nan, 1.0, 1.0, 1.0]}, {"dq": [0.0, np.inf, 0.0, 0.0]}, {"r_q": [1.0, 1.0, np.nan, 1.0]},
    {"q": [1.0, 1.0, 1.0]},
])
def test_bad_state_rejected_and_nothing_changes(bad: dict[str, list[float]]) -> None:
    ctl = NNMPC(make_model(), paper(solver="slsqp"))
    args = {"q": X0[:4], "dq": X0[4:], "r_q": R1}
    ctl.solve(**args)
    integral, last_u = ctl.integral.copy(), ctl.last_u.copy()
    with pytest.raises(ValueError):
        ctl.solve(**{**args, **bad})
    np.testing.assert_array_equal(ctl.integral, integral)
    np.testing.assert_array_equal(ctl.last_u, last_u)


def test_integral_state_accumulates_resets_and_is_clamped() -> None:
    cfg = paper(solver="slsqp", integral_limit=0.05)
    ctl = NNMPC(make_model(), cfg)
    q, dq = X0[:4], np.zeros(4)
    ctl.solve(q, dq, R1, now=0.0)
    np.testing.assert_allclose(ctl.integral, 0.05 * (R1 - q))
    for k in range(1, 5):
        ctl.solve(q, dq, R1, now=0.05 * k)
    assert np.all(np.abs(ctl.integral) <= 0.05 + 1e-12) and np.all(ctl.integral == 0.05)
    ctl.solve(q, dq, R1 + 0.1, now=0.25)  # new reference: the paper's sum restarts at t0
    np.testing.assert_allclose(ctl.integral, 0.05 * (R1 + 0.1 - q))
    ctl.reset()
    assert np.all(ctl.integral == 0) and ctl.last_result is None


def test_torque_offset_integrates_only_for_a_joint_resting_near_its_reference() -> None:
    cfg = paper(solver="slsqp", torque_integral_gain=(10.0, 20.0, 30.0, 40.0), torque_integral_window=0.1,
                    disturbance_estimate=False,
                    torque_integral_deadband=0.005, torque_integral_speed=0.05,
                    torque_integral_limit=(1.0, 1.0, 1.0, 0.03))
    ctl = NNMPC(make_model(), cfg)
    r = R1
    # E rests 0.02 short of r: integrates; D rests inside the dead band; C moves; B is 0.2 away (outside the window)
    q = r - np.array([0.02, 0.004, 0.02, 0.2])
    dq = np.array([0.0, 0.0, 0.1, 0.0])
    ctl.solve(q, dq, r, now=0.0)
    np.testing.assert_allclose(ctl.torque_offset, [10.0 * 0.02 * 0.05, 0.0, 0.0, 0.0])
    ctl.solve(q, dq, r, now=0.05)
    np.testing.assert_allclose(ctl.torque_offset, [2 * 10.0 * 0.02 * 0.05, 0.0, 0.0, 0.0])
    # the command is the plan's first step plus the offset, clipped to the torque bounds
    res = ctl.solve(q, dq, r, now=0.1)
    assert res.torque_offset is not None
    np.testing.assert_allclose(res.u, np.clip(res.plan[0] + res.torque_offset, cfg.u_min, cfg.u_max))
    np.testing.assert_allclose(ctl.last_u, res.plan[0])  # the model is told the plan, not the offset
    # the replay hook: a recorded command has the offset in it
    ctl.set_last_command(res.u)
    np.testing.assert_allclose(ctl.last_u, res.u - res.torque_offset)
    # B resting 0.02 past its reference: negative, and clamped at its limit
    q_b = r + np.array([0.0, 0.0, 0.0, 0.02])
    for k in range(20):
        ctl.solve(q_b, np.zeros(4), r, now=0.15 + 0.05 * k)
    assert ctl.torque_offset[3] == pytest.approx(-0.03)
    # B breaks away (moves faster than torque_integral_speed): its offset is released, E's (at rest) is kept
    e_offset = ctl.torque_offset[0]
    ctl.solve(q_b, np.array([0.0, 0.0, 0.0, -0.2]), r, now=1.2)
    assert ctl.torque_offset[3] == 0.0 and ctl.torque_offset[0] == e_offset
    # a fallback repeats what was applied: the offset does not move
    frozen = ctl.torque_offset.copy()
    working = ctl.solver
    ctl.solver = _SpySolver(fail_after=0)
    res = ctl.solve(r - np.array([0.02, 0.0, 0.0, 0.0]), np.zeros(4), r, now=1.25)
    assert res.fallback is not None
    np.testing.assert_array_equal(ctl.torque_offset, frozen)
    ctl.solver = working
    # a reference beyond a joint limit: the joint held at the (tightened) limit is where it can be, no push
    ctl.reset()
    beyond = np.array(cfg.q_max) + 0.05
    at_limit = np.array(cfg.q_max) - cfg.limit_margin
    for k in range(5):
        ctl.solve(at_limit, np.zeros(4), beyond, now=0.05 * k)
    np.testing.assert_array_equal(ctl.torque_offset, np.zeros(4))
    ctl.solve(q_b, np.zeros(4), r + 0.1, now=1.5)  # a new reference starts from zero
    assert np.all(ctl.torque_offset[:3] == 0.0)
    ctl.reset()
    assert np.all(ctl.torque_offset == 0.0)


def test_model_joint_and_dt_mismatch_rejected() -> None:
    with pytest.raises(ValueError, match="joints"):
        NNMPC(make_model(), paper(joints=("a", "b", "c", "d")))
    with pytest.raises(ValueError, match="dt"):
        NNMPC(make_model(), paper(dt=0.1))


# --- adaptation -----------------------------------------------------------------------------------------------------
def test_adaptation_grows_under_persistent_error_is_bounded_and_decays() -> None:
    law = WeightAdaptation(AdaptationConfig(max_gain=4.0))
    base = Weights.from_config(paper(**UNIT_WEIGHTS))
    q = np.array([1.7, 1.75, 1.6, 1.6])  # joint D sags 0.05 rad at rest
    r = R1
    weights = base
    gains = []
    for _ in range(400):
        weights = law.update(base, AdaptationInput(0.05, q, np.zeros(4), r, np.r_[q, np.zeros(4)]))
        gains.append(law.gain.copy())
    g = np.array(gains)
    assert g[-1, 1] == pytest.approx(4.0) and np.all(g <= 4.0 + 1e-12) and np.all(g >= 1.0)
    assert np.all(np.diff(g[:, 1]) >= -1e-12)  # monotone growth while the error persists
    np.testing.assert_allclose(g[-1, [0, 2, 3]], 1.0)  # joints without error keep their weights
    assert weights.p[1] == pytest.approx(4.0 * base.p[1]) and weights.q1[1] == pytest.approx(2.0 * base.q1[1])
    np.testing.assert_allclose(weights.r, base.r)
    for _ in range(400):  # the payload is gone: error vanishes, the gain leaks back to 1
        law.update(base, AdaptationInput(0.05, r, np.zeros(4), r, np.r_[r, np.zeros(4)]))
    np.testing.assert_allclose(law.gain, 1.0)


def test_adaptation_reacts_to_prediction_error_and_ignores_motion() -> None:
    law = WeightAdaptation()
    base = Weights.from_config(paper(**UNIT_WEIGHTS))
    q = np.array([1.0, 1.0, 1.0, 1.0])
    dq = np.array([0.3, 0.3, 0.3, 0.3])  # moving: the tracking error does not count
    predicted = np.r_[q, dq + np.array([0.0, 0.3, 0.0, 0.0])]  # but the model mispredicts joint D's velocity
    for _ in range(40):
        law.update(base, AdaptationInput(0.05, q, dq, q + 0.5, predicted))
    assert law.gain[1] > 1.5 and np.allclose(law.gain[[0, 2, 3]], 1.0)


def test_adaptation_ignores_the_start_of_a_step() -> None:
    """At rest a whole step away (the first periods of a step, longer with the command delay) is not a steady
    error: the gains stay at 1."""
    law = WeightAdaptation()
    base = Weights.from_config(paper(**UNIT_WEIGHTS))
    q = R1 - 0.5
    for _ in range(10):
        law.update(base, AdaptationInput(0.05, q, np.zeros(4), R1, np.r_[q, np.zeros(4)]))
    np.testing.assert_allclose(law.gain, 1.0)


def test_adaptation_averages_out_sign_changing_prediction_errors() -> None:
    law = WeightAdaptation()
    base = Weights.from_config(paper(**UNIT_WEIGHTS))
    q, dq = np.ones(4), np.full(4, 0.3)
    for k in range(40):  # ±0.4 rad/s misprediction alternating, as in a fast transient: no evidence
        wobble = 0.4 * (-1) ** k
        law.update(base, AdaptationInput(0.05, q, dq, q + 0.5, np.r_[q, dq + wobble]))
    np.testing.assert_allclose(law.gain, 1.0)


def test_controller_uses_adapted_weights() -> None:
    ctl = NNMPC(make_model(), paper(solver="slsqp", **UNIT_WEIGHTS), adaptation=WeightAdaptation())
    q = np.array([1.7, 1.75, 1.6, 1.6])  # D sags 0.05 rad at rest, inside the law's steady_window
    res = None
    for k in range(30):
        res = ctl.solve(q, np.zeros(4), R1, now=0.05 * k)
    assert res is not None and res.weights is not None and res.weights.p[1] > ctl.base_weights.p[1]


# --- PID ------------------------------------------------------------------------------------------------------------
def test_pid_clamps_and_does_not_wind_up() -> None:
    cfg = paper()
    pid = JointPID(PIDGains.default(cfg))
    u = np.zeros(4)
    for _ in range(200):
        u = pid.step([0.0, 0.0, 0.0, 0.0], np.zeros(4), [3.0, 3.0, 3.0, 3.0], 0.05)
    np.testing.assert_allclose(u, cfg.u_max)
    assert np.all(np.abs(pid.integral) < 0.05)  # saturated all along: conditional integration kept it small
    u = pid.step([1.0, 1.0, 1.0, 1.0], [0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0], 0.05)
    assert np.all(np.abs(u) < 0.2)
    with pytest.raises(ValueError):
        pid.step([np.nan, 0, 0, 0], np.zeros(4), np.zeros(4), 0.05)


def test_pid_gravity_feedforward() -> None:
    pid = JointPID(PIDGains.default(), gravity=lambda q: np.array([0.0, 1.0, 0.2, 0.0]))
    np.testing.assert_allclose(pid.step(np.ones(4), np.zeros(4), np.ones(4), 0.05), [0.0, 1.0, 0.2, 0.0])


# --- metrics --------------------------------------------------------------------------------------------------------
def test_step_metrics_first_order_response() -> None:
    t = np.arange(0, 5.0001, 0.01)
    tau = 0.5
    q = 1.0 + 0.5 * (1 - np.exp(-t / tau))
    m = step_metrics(t, np.c_[q, q], [1.5, 1.5])
    expected_settle = -tau * np.log(0.02)  # 1.956 s
    assert m.settling_time_s[0] == pytest.approx(expected_settle, abs=0.011)
    assert m.rise_time_s[0] == pytest.approx(tau * np.log(9), abs=0.02)
    assert m.overshoot_pct[0] == 0.0 and m.steady_state_error[0] < 1e-3
    assert m.all_settled and m.max_settling_time() == m.settling_time_s[0]


def test_step_metrics_overshoot_and_never_settling() -> None:
    t = np.arange(0, 3.0001, 0.05)
    q_over = 1.0 + 0.5 * (1 - np.exp(-t / 0.2) * np.cos(6 * t))
    q_stuck = 1.0 + 0.4 * (1 - np.exp(-t / 0.2))  # stops at 80 % of the step
    m = step_metrics(t, np.c_[q_over, q_stuck], [1.5, 1.5])
    assert m.overshoot_pct[0] > 5
    assert m.settling_time_s[1] is None and m.rise_time_s[1] is None
    assert m.steady_state_error[1] == pytest.approx(0.1, abs=1e-3)
    assert m.as_json()["settling_time_s"][1] is None and m.max_settling_time() is None


def test_percentiles() -> None:
    p = percentiles(np.arange(101.0))
    assert p["p50"] == 50 and p["p99"] == 99 and p["max"] == 100


# --- closed-loop timing (tier-2 loop, stub plant) -------------------------------------------------------------------
class _StubPlant:
    """Records when each current setpoint arrives; joint positions count the periods."""

    def __init__(self) -> None:
        self.time = 0.0
        self.setpoints: list[tuple[float, int, float]] = []

    def set_mode(self, device_id: int, mode: object) -> None:
        pass

    def mode(self, device_id: int) -> object:
        return None

    def set_setpoint(self, device_id: int, mode: object, value: float) -> None:
        self.setpoints.append((round(self.time, 9), device_id, value))

    def advance(self, dt: float) -> None:
        self.time += dt

    def read(self, device_id: int) -> object:
        from reach_nnmpc.sim.plant import DeviceReading

        return DeviceReading(1.0, 0.0, 0.0)


class _CountingPolicy:
    name = "count"

    def __init__(self) -> None:
        self.k = 0

    def reset(self) -> None:
        self.k = 0

    def __call__(self, t: float, q: np.ndarray, dq: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, object]:
        from reach_nnmpc.loop.closed_loop import StepInfo

        self.k += 1
        return np.full(4, 0.1 * self.k), StepInfo()


@pytest.mark.parametrize(("latency", "first_apply"),
                         [(None, SAME_CYCLE_DELAY_FRACTION * 0.05), ("period", 0.05), (0.0, 0.0), (0.02, 0.02)])
def test_closed_loop_default_timing_is_the_ros_loops(latency: object, first_apply: float) -> None:
    """Default (None, for a policy without an NNMPC: the package default's timing): the command from the state at
    t_k starts half a period later (driver command_sync: immediate); "period": at t_(k+1) (command_sync: cycle)."""
    from reach_nnmpc.arm import joint_by_name
    from reach_nnmpc.loop.closed_loop import run_closed_loop

    plant = _StubPlant()
    kwargs = {} if latency is None else {"latency": latency}
    result = run_closed_loop(plant, _CountingPolicy(), np.ones(4), 0.2, **kwargs)  # type: ignore[arg-type]
    e = joint_by_name("axis_e")
    sent = [(t, v) for t, dev, v in plant.setpoints if dev == e.device_id and v != 0.0]
    assert sent[0][0] == pytest.approx(first_apply)
    assert e.current_ma_to_torque(sent[0][1]) == pytest.approx(0.1, rel=1e-3)  # the first command computed
    # the currents are the driver's (reach_nnmpc.arm: clamped, float32 as on the wire), and so are the recorded u
    assert [v for _, v in sent] == [e.command_current_ma(0.1 * k) for k in range(1, len(sent) + 1)]
    assert list(result.u[:, 0]) == [e.applied_torque(0.1 * k) for k in range(1, len(result.u) + 1)]
    assert all(v != 0.0 for t, dev, v in plant.setpoints)  # nothing forced to zero current at the start
    assert [t for t, _ in sent] == pytest.approx([first_apply + 0.05 * k for k in range(len(sent))])


def test_same_cycle_mode_pairs_a_period_with_the_blend_of_the_two_commands_that_acted() -> None:
    """delay_steps 0, delay_fraction α: over the period that just ended the previous command acted for α of it and
    the newest for the rest, so the filter's input is (1 − α)·u_newest + α·u_previous; before two commands were
    sent there is none."""
    alpha = 0.3
    ctl = NNMPC(make_model(), paper(solver="slsqp", delay_steps=0, delay_fraction=alpha, max_solve_ms=1000.0))
    first = ctl.solve(X0[:4], X0[4:], R1, now=0.0)
    assert ctl.acting_command() is None
    second = ctl.solve(X0[:4], X0[4:], R1, now=0.05)
    acting = ctl.acting_command()
    assert acting is not None
    np.testing.assert_allclose(acting, (1 - alpha) * second.u + alpha * first.u)
