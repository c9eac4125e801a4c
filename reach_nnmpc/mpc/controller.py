"""``NNMPC``: one solve per control period, offset-free by an input-disturbance estimate, with a safe fallback.

Per ``solve(q, dq, r_q, r_dq=None, now=None, reference_changed=None)`` (a reference constant or one row per period):

1. Inputs are checked (sizes, finite): a NaN/inf state or reference raises ``ValueError`` and changes nothing.
   The reference is constant (n,) or one row per period from now ((1 + d + N) × n, e.g. a trajectory sampled
   ahead): row 0 sets the errors of this period, rows 1..d the delay steps, the rest the plan's predicted states.
2. Clock: Δt = now − previous now, clipped to [0, 2·dt] (dt when ``now`` is None). A new reference
   (``reference_changed``; None: row 0 differs from the previous solve's) resets the paper's integral (its sum
   starts when the reference is set) and the torque offset, never the disturbance estimate (the load is the same
   load).
3. Disturbance estimate (``disturbance_estimate``; mpc/disturbance.py): the Kalman filter compares the measured
   state with the model's one-step prediction from the previous measured state through the command that acted
   over the last period and moves d̂ (n,) [N·m], the torque the model is missing, by the residual. Which command
   acted: with ``delay_steps`` = d the command returned by the solve d periods before the previous one (the
   controller keeps the commands it sent, ``ControllerMemory.sent``); with ``delay_fraction`` α > 0 the first α
   of the period still ran on the one before. No update before a command of ours has acted for a whole period,
   nor across a gap in the clock (|Δt − dt| > dt/2: the one-step model does not describe it).
   Before the update the estimate takes the integral push d̂ −= K_I·φ(q̇)·(r − q)·Δt, φ = 1/(1 + (q̇/v₀)²)
   (``disturbance_integral_gain``, ``disturbance_integral_speed``): a joint resting off its target — static
   friction, which a residual cannot see — is believed to meet more resistance until the MPC pushes it loose; at
   rest φ = 1 whatever the size of the error.
   The same filter estimates the damping β̂ the model lacks (``disturbance_damping_*``; a zero limit turns it
   off): the delay roll-out and the plan then see ĝ⊙u + d̂ − β̂⊙q̇ at every step.
4. The paper's integral I_past += Δt·(r_q − q), clamped to ±``integral_limit`` (anti-windup by the clamp only),
   and, optional, the torque-offset integrator (``torque_integral_gain``, 0 = off; see ``_advance_torque_offset``).
5. Weights: the config's (or ``set_weights``'), through the adaptation law when one is given (``adaptation.py``).
   Optional model correction (``model_correction``): the filtered one-step error added to every predicted step.
6. Delay compensation: the committed commands c_1 … c_d (the last d sent, oldest first) are rolled through the
   model from the measured state, x̂_(k+i) = f(x̂_(k+i−1), ĝ⊙c_i + d̂ − β̂⊙q̇̂_(k+i−1)) + bias, and the plan is
   optimised from x̂_(k+d), where the arm is when u_0 takes effect; Δu_0 is taken against c_d, and the integral
   continues with the predicted errors of the delay steps. The problem predicts with ĝ⊙u_k + d̂ − β̂⊙q̇_k over the
   horizon (``MPCProblem.set_state(..., disturbance=d̂, damping=β̂)``, solved in w = ĝ⊙u): the plan is the command
   that holds the arm against the estimated load.
   A fractional lag α = ``delay_fraction`` (with d = 0: the command sent in the same cycle reaches the arm α of a
   period after the state was sampled) is compensated the same way for that fraction: the plan starts from
   x̂ = x_k + α·(f(x_k, u_now + d̂) + bias − x_k), u_now the command in force, the integral continues by
   α·dt·(r_q − q̂), and the one-step prediction compared with the next measurement is x̂ + (1 − α)·(x̂_1 − x̂).
7. Warm start: the previous plan shifted by one step (first solve: the last command held); with
   ``warm_start_candidates`` the best (feasible, then cheapest) of that and the candidates of ``warm_start.py``
   (the last command held, zero torque, the mirrored shift, and saturated-PD feedback plans rolled out through the
   model, which find the brake where the learned model's cost is flat).
8. The solver runs within its budgets and returns the best feasible point it saw; the command is
   ``clip(plan[0] + τ_d, u_min, u_max)``. No feasible point (or a solver/model exception, or a non-finite plan):
   the previous plan shifted by one step if it is still within the horizon and feasible (``shifted_plan``), else
   the last command held (``hold``; the torque offset frozen) — for a torque-driven arm under gravity and payload
   the last command is what was holding it, zero torque would drop the shoulder; ``fallbacks`` counts them by
   reason.

Memory: everything carried from one solve to the next is one ``ControllerMemory`` (memory.py); ``snapshot()``
returns a copy, ``restore()`` loads one, ``reset()`` starts afresh. ``set_last_command`` tells the controller what
was really applied (e.g. after clamping).
"""

from __future__ import annotations

import time
from collections import Counter

import numpy as np
import numpy.typing as npt

from reach_nnmpc.mpc.adaptation import AdaptationInput, WeightAdaptation
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.disturbance import DisturbanceEstimator
from reach_nnmpc.mpc.memory import AdaptationState, ControllerMemory
from reach_nnmpc.mpc.problem import MPCProblem, StepModel, Weights, finite_vector, reference_rows
from reach_nnmpc.mpc.solve_result import MPCResult, PreparedSolve
from reach_nnmpc.mpc.solvers import Solver, SolverResult, make_solver
from reach_nnmpc.mpc.warm_start import best_start

FloatArray = npt.NDArray[np.float64]

GAP_TOLERANCE = 0.5
"""A period whose measured length differs from dt by more than this fraction of dt gets no estimator update."""


class NNMPC:
    """The paper's NNMPC over a ``FastMLP``-like model (see ``problem.StepModel``), made offset-free."""

    def __init__(self, model: StepModel, config: MPCConfig | None = None,
                 adaptation: WeightAdaptation | None = None, solver: Solver | None = None) -> None:
        self.config = config if config is not None else MPCConfig()
        model_joints = tuple(getattr(model, "joint_names", self.config.joints))
        if model_joints != self.config.joints:
            raise ValueError(f"model joints {list(model_joints)} != controller joints {list(self.config.joints)}")
        model_dt = float(getattr(model, "dt", self.config.dt))
        if abs(model_dt - self.config.dt) > 1e-9:
            raise ValueError(f"model dt {model_dt} s != controller dt {self.config.dt} s")
        self.model = model
        self.problem = MPCProblem(model, self.config)
        self._u_center, self._u_half = self.problem.u_center.copy(), self.problem.u_half.copy()
        self.solver: Solver = solver if solver is not None else make_solver(self.config)
        self.estimator = DisturbanceEstimator(model, self.config.disturbance_settings())
        self.adaptation = adaptation
        self.base_weights = Weights.from_config(self.config)
        self.fallbacks: Counter[str] = Counter()
        self.solves = 0
        self.last_result: MPCResult | None = None
        self.memory = ControllerMemory.initial(self.config.n_joints, self.estimator.initial_cov())

    # --- memory --------------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything carried between solves (integral, estimate, plan, commands, clock, adaptation)."""
        self.memory = ControllerMemory.initial(self.config.n_joints, self.estimator.initial_cov())
        self.last_result = None
        if self.adaptation is not None:
            self.adaptation.reset()

    def snapshot(self) -> ControllerMemory:
        """A copy of the memory the next solve starts from (with the adaptation law's state)."""
        memory = self.memory.copy()
        if self.adaptation is not None:
            memory.adaptation = self.adaptation.state()
        return memory

    def restore(self, memory: ControllerMemory) -> None:
        """Load a snapshot (a copy is kept): the next solve starts from exactly that memory."""
        n = self.config.n_joints
        loaded = memory.copy()
        loaded.sent = np.asarray(loaded.sent, dtype=np.float64).reshape(-1, n)
        for name, shape in (("integral", (n,)), ("disturbance", (n,)), ("disturbance_gain", (n,)),
                            ("disturbance_cov", self.estimator.initial_cov().shape),
                            ("torque_offset", (n,)), ("bias", (2 * n,)), ("last_u", (n,))):
            if np.shape(getattr(loaded, name)) != shape:
                raise ValueError(f"controller memory {name}: expected shape {shape}, got "
                                 f"{np.shape(getattr(loaded, name))}")
        if loaded.disturbance_damping is not None:
            if not self.estimator.estimates_damping:
                raise ValueError("controller memory disturbance_damping: this controller does not estimate the "
                                 "damping (disturbance_damping_limit is 0)")
            if np.shape(loaded.disturbance_damping) != (n,):
                raise ValueError(f"controller memory disturbance_damping: expected shape {(n,)}, got "
                                 f"{np.shape(loaded.disturbance_damping)}")
        self.memory = loaded
        if self.adaptation is not None:
            self.adaptation.set_state(loaded.adaptation)
        else:
            loaded.adaptation = AdaptationState()

    # compatibility views of the memory (read-only uses: status, tests)
    @property
    def integral(self) -> FloatArray:
        return self.memory.integral

    @property
    def torque_offset(self) -> FloatArray:
        return self.memory.torque_offset

    @property
    def bias(self) -> FloatArray:
        return self.memory.bias

    @property
    def disturbance(self) -> FloatArray:
        return self.memory.disturbance

    @property
    def damping(self) -> FloatArray:
        """β̂ (n,) [N·m·s/rad], the damping the model lacks (zeros when it is not estimated)."""
        beta = self.memory.disturbance_damping
        return np.zeros(self.config.n_joints) if beta is None else np.asarray(beta, dtype=np.float64)

    @property
    def last_u(self) -> FloatArray:
        return self.memory.last_u

    def set_weights(self, weights: Weights) -> None:
        """Replace the base weights (the hook for a time- or state-dependent schedule)."""
        self.base_weights = weights

    def set_last_command(self, u: npt.ArrayLike) -> None:
        """Tell the controller what was actually applied (e.g. after clamping): the newest sent command becomes
        ``u``, its plan part u − τ_d."""
        mem = self.memory
        applied = finite_vector(u, self.config.n_joints, "last command")
        mem.last_u = applied - mem.torque_offset
        if len(mem.sent):
            mem.sent = mem.sent.copy()
            mem.sent[-1] = applied
        else:
            mem.sent = applied[None, :].copy()

    def committed(self) -> FloatArray:
        """The commands the arm applies before the next plan's u_0 takes effect (delay_steps × n), oldest first;
        before enough solves, the oldest known command (or ``last_u``) stands in for the missing ones."""
        d = self.config.delay_steps
        n = self.config.n_joints
        if d == 0:
            return np.zeros((0, n))
        sent = list(self.memory.sent[-d:])
        if not sent:
            sent = [self.memory.last_u + self.memory.torque_offset]
        pad = [sent[0]] * (d - len(sent))
        return np.asarray(pad + sent, dtype=np.float64).reshape(d, n)

    @property
    def fallback_count(self) -> int:
        return int(sum(self.fallbacks.values()))

    # --- the solve -----------------------------------------------------------------------------------------------
    def solve(self, q: npt.ArrayLike, dq: npt.ArrayLike, r_q: npt.ArrayLike, r_dq: npt.ArrayLike | None = None,
              now: float | None = None, reference_changed: bool | None = None) -> MPCResult:
        """One control period: ``prepare`` the problem, run the solver, ``finish`` (fallback, memory, command).

        ``r_q``, ``r_dq``: a constant reference (n,), or one row per period from now, (1 + d + N) × n: row i is the
        reference at t_k + i·dt (row 0 now, rows 1..d the delay steps, the rest the plan's predicted states), e.g. a
        trajectory sampled ahead. ``reference_changed``: whether this is a new reference (the integral and the torque
        offset restart); None compares row 0 with the previous solve's, which suits a constant reference — a caller
        that follows a trajectory says True once when a new one starts, False while following it."""
        t_start = time.perf_counter()
        prepared = self.prepare(q, dq, r_q, r_dq, now, reference_changed)
        try:
            result = self.solver.solve(self.problem, prepared.v0)
        except Exception as exc:  # a solver or model bug must not stop the arm: fall back
            result = SolverResult(None, float("inf"), float("inf"), self.problem.nfev, "error",
                                  f"{type(exc).__name__}: {exc}")
        return self.finish(prepared, result, t_start)

    def prepare(self, q: npt.ArrayLike, dq: npt.ArrayLike, r_q: npt.ArrayLike, r_dq: npt.ArrayLike | None = None,
                now: float | None = None, reference_changed: bool | None = None) -> PreparedSolve:
        """Steps 1–7 of a solve: check the inputs, advance the memory by this measurement (clock, estimate,
        integrals, weights) and pose ``self.problem`` with its warm start. Deterministic and continuous in its
        inputs but for a few thresholds: what a replay recomputes to check a recorded plan (replay/controller.py)."""
        cfg = self.config
        mem = self.memory
        n, horizon = cfg.n_joints, cfg.horizon
        q_arr = finite_vector(q, n, "q")
        dq_arr = finite_vector(dq, n, "dq")
        rows = 1 + cfg.delay_steps + horizon
        r_rows = reference_rows(r_q, rows, n, "r_q")
        rdq_rows = np.zeros((rows, n)) if r_dq is None else reference_rows(r_dq, rows, n, "r_dq")
        r_arr = r_rows[0]
        if now is not None and not np.isfinite(now):
            raise ValueError(f"now must be finite, got {now!r}")
        x_meas = np.concatenate([q_arr, dq_arr])
        # clock
        if now is None or mem.last_now is None:
            dt_eff = cfg.dt
        else:
            dt_eff = float(np.clip(now - mem.last_now, 0.0, 2.0 * cfg.dt))
        gap = now is not None and mem.last_now is not None and abs(now - mem.last_now - cfg.dt) > GAP_TOLERANCE * cfg.dt
        mem.last_now = now
        if reference_changed is None:
            reference_changed = mem.last_reference is not None and bool(
                np.any(np.abs(r_arr - mem.last_reference) > 1e-9))
        if reference_changed:
            mem.torque_offset = np.zeros(n)
            if cfg.reset_integral_on_new_reference:
                mem.integral = np.zeros(n)
        mem.last_reference = r_arr.copy()
        # disturbance estimate from the last period's residual, with the integral push
        reachable = np.clip(r_arr, self.problem.q_lo, self.problem.q_hi)
        if cfg.disturbance_estimate and not gap:
            # the push acts in proportion to how still the joint is (1 at rest, whatever the error): a stuck joint
            # is pushed, a moving one is left to the filter, which sees what it does
            stillness = 1.0 / (1.0 + np.square(dq_arr / cfg.disturbance_integral_speed))
            push = -cfg.array("disturbance_integral_gain") * stillness * (reachable - q_arr) * dt_eff
            self._update_disturbance(x_meas, push)
        mem.last_state = x_meas.copy()
        # the paper's integral and the optional torque offset
        mem.integral = np.clip(mem.integral + dt_eff * (r_arr - q_arr), -cfg.integral_limit, cfg.integral_limit)
        offset_before = mem.torque_offset
        self._advance_torque_offset(reachable - q_arr, dq_arr, dt_eff)
        # weights and the optional model correction
        weights = self.base_weights
        if self.adaptation is not None:
            weights = self.adaptation.update(weights, AdaptationInput(dt_eff, q_arr, dq_arr, r_arr,
                                                                      mem.last_prediction))
        if cfg.model_correction > 0 and mem.last_prediction is not None:
            lim = np.repeat(np.asarray(cfg.correction_limit, dtype=np.float64), n)
            mem.bias = np.clip(mem.bias + cfg.model_correction * (x_meas - mem.last_prediction), -lim, lim)
        # What the model is told acts besides the plan. With the estimator: d̂, which the filter estimated against
        # the commands as sent (offset included), so a sent command c enters as c + d̂ and the plan u as
        # u + τ_d + d̂. Without it the torque offset stays unknown to the model (its original design): c − τ_d.
        if cfg.disturbance_estimate:
            sent_shift, plan_shift = mem.disturbance, mem.disturbance + mem.torque_offset
        else:
            sent_shift, plan_shift = -mem.torque_offset, None
        # delay compensation: roll through the committed commands to where the arm will be when u_0 acts
        committed = self.committed()
        fraction = cfg.delay_fraction
        delay_states = np.empty((cfg.delay_steps + 1 + (fraction > 0), 2 * n))
        delay_states[0] = x = x_meas
        integral = mem.integral.copy()
        # the whole periods of delay through the committed commands, then the fractional lag (same-cycle mode):
        # the command in force now still acts for that fraction of the period, so the plan starts from the state
        # that far into its one-step prediction
        lags = [(c, 1.0) for c in committed] + ([(self._in_force(), fraction)] if fraction > 0 else [])
        # the plan is solved in the model's own input units w = ĝ⊙u (the estimated input gain; ones unless it is
        # estimated): bounds ĝ⊙u_min … ĝ⊙u_max, Δw weighted R/ĝ², then u = w/ĝ
        g = mem.disturbance_gain if cfg.disturbance_estimate else np.ones(n)
        beta = self.damping if cfg.disturbance_estimate else np.zeros(n)
        for i, (c, share) in enumerate(lags):
            x = x + share * (np.asarray(self.model.step(x, g * c + sent_shift - beta * x[n:]), dtype=np.float64)
                             + mem.bias - x)
            if not np.all(np.isfinite(x)):
                x = delay_states[i].copy()  # a broken model must not poison the problem; the solver falls back
            delay_states[i + 1] = x
            # the reference where this lag ends: row i + 1 after a whole period, in between after a fraction
            r_lag = r_rows[i] + share * (r_rows[i + 1] - r_rows[i])
            integral = integral + share * cfg.dt * (r_lag - x[:n])
        u_prev = (committed[-1] - mem.torque_offset) if cfg.delay_steps else mem.last_u
        problem = self.problem
        problem.u_center, problem.u_half = g * self._u_center, g * self._u_half
        if plan_shift is not None:
            plan_shift = mem.disturbance + g * mem.torque_offset
        plan_r, plan_rdq = r_rows[1 + cfg.delay_steps:], rdq_rows[1 + cfg.delay_steps:]
        if fraction > 0:
            # the plan starts a fraction of a period late, so its steps fall that far between the rows (the last
            # row, with none after it, held)
            plan_r = plan_r + fraction * (np.vstack([plan_r[1:], plan_r[-1:]]) - plan_r)
            plan_rdq = plan_rdq + fraction * (np.vstack([plan_rdq[1:], plan_rdq[-1:]]) - plan_rdq)
        problem.set_state(delay_states[-1], plan_r, plan_rdq, g * u_prev, integral, weights.scaled(r=1.0 / (g * g)),
                          mem.bias, disturbance=plan_shift, damping=beta)
        # warm start
        if mem.plan is not None:
            shifted = g * np.vstack([mem.plan[1:], mem.plan[-1:]])
        else:
            shifted = np.tile(g * mem.last_u, (horizon, 1))
        v0 = problem.to_v(shifted)
        if cfg.warm_start_candidates:
            v0 = best_start(problem, v0, g * mem.last_u, cfg.constraint_tol)
        return PreparedSolve(weights=weights, gain=g, shifted=shifted, v0=v0, delay_states=delay_states,
                             committed=committed, offset_before=offset_before)

    def finish(self, prepared: PreparedSolve, result: SolverResult, t_start: float | None = None) -> MPCResult:
        """Step 8: the command from the solver's result (or the fallback), and the memory the next solve starts
        from. ``result.v`` is in the problem's variables (``self.problem.to_v``)."""
        if t_start is None:
            t_start = time.perf_counter()
        cfg = self.config
        mem = self.memory
        problem = self.problem
        g, shifted, weights = prepared.gain, prepared.shifted, prepared.weights
        delay_states, committed, offset_before = prepared.delay_states, prepared.committed, prepared.offset_before
        fraction = cfg.delay_fraction
        fallback: str | None = None
        reason: str | None = None
        plan: FloatArray | None = None
        if result.v is not None:
            plan = problem.to_u(result.v)
            if not np.all(np.isfinite(plan)):
                plan = None
        if plan is not None:
            mem.plan_age = 0
        else:
            reason = "infeasible" if result.status == "converged" else result.status
            self.fallbacks[reason] += 1
            plan, fallback = self._fallback_plan(problem, shifted, g * mem.last_u)
            mem.torque_offset = offset_before  # a fallback repeats what was applied: the offset is frozen
        evaluation = problem.evaluate(problem.to_v(plan))
        plan = plan / g
        mem.plan = plan
        u_plan = plan[0].copy()
        mem.last_u = u_plan
        u_out = np.clip(u_plan + mem.torque_offset, cfg.array("u_min"), cfg.array("u_max"))
        keep = cfg.delay_steps + 2  # the committed ones and the two that acted over the last periods
        mem.sent = np.vstack([mem.sent, u_out[None, :]])[-keep:]
        if cfg.delay_steps:
            mem.last_prediction = delay_states[1].copy()
        elif fraction > 0:  # the next state is measured (1 − α) of a period into the plan's first step
            mem.last_prediction = evaluation.states[0] + (1.0 - fraction) * (evaluation.states[1]
                                                                              - evaluation.states[0])
        else:
            mem.last_prediction = evaluation.states[1].copy()
        self.solves += 1
        out = MPCResult(
            u=u_out, plan=plan, predicted=evaluation.states, cost=evaluation.cost, nfev=problem.nfev,
            solve_ms=(time.perf_counter() - t_start) * 1000.0, max_violation=evaluation.max_violation,
            status=result.status, fallback=fallback, solver_evals=result.evaluations,
            fallback_reason=reason if reason is None else (f"{reason}: {result.message}" if result.message else reason),
            weights=weights, integral=mem.integral.copy(), torque_offset=mem.torque_offset.copy(),
            delay_states=delay_states, committed=committed, disturbance=mem.disturbance.copy(),
            disturbance_gain=g.copy(), disturbance_damping=problem.damping.copy())
        self.last_result = out
        return out

    def _in_force(self) -> FloatArray:
        """The command the arm has now (the last one sent; before the first solve ``last_u``)."""
        mem = self.memory
        return np.asarray(mem.sent[-1] if len(mem.sent) else mem.last_u + mem.torque_offset, dtype=np.float64)

    def acting_command(self) -> FloatArray | None:
        """The model input (without d) the arm had over the period that ended now: the command sent delay_steps
        solves before the previous one (mixed with the one before by ``delay_fraction``); None before a command of
        ours has acted for a whole period."""
        d = self.config.delay_steps
        sent = self.memory.sent
        if len(sent) < d + 1:
            return None
        acting = sent[-(d + 1)]
        alpha = self.config.delay_fraction
        if alpha > 0:
            if len(sent) < d + 2:
                return None
            acting = (1.0 - alpha) * acting + alpha * sent[-(d + 2)]
        return np.asarray(acting, dtype=np.float64)

    def _update_disturbance(self, x_meas: FloatArray, drift: FloatArray) -> None:
        mem = self.memory
        acting = self.acting_command()
        if mem.last_state is None or acting is None:
            return
        d = self.config.delay_steps
        # the command the period before (none of ours: zero, so the first command counts as a step)
        before = mem.sent[-(d + 2)] if len(mem.sent) >= d + 2 else np.zeros_like(acting)
        step = self.estimator.update(mem.disturbance, mem.disturbance_gain, mem.disturbance_cov, mem.last_state,
                                     acting, x_meas, drift, command_change=acting - before,
                                     damping=mem.disturbance_damping)
        mem.disturbance, mem.disturbance_gain, mem.disturbance_cov = step.d, step.g, step.cov
        if self.estimator.estimates_damping:
            mem.disturbance_damping = step.damping
        mem.disturbance_updates += 1

    def _advance_torque_offset(self, err: FloatArray, dq: FloatArray, dt: float) -> None:
        """The optional torque-offset integrator: τ_d += K_i·e·Δt for joints at rest (|q̇| <
        ``torque_integral_speed``) between ``torque_integral_deadband`` and ``torque_integral_window`` of the
        reference; 0 for moving joints; clamped to ±``torque_integral_limit``."""
        cfg = self.config
        mem = self.memory
        resting = (np.abs(err) > cfg.torque_integral_deadband) & (np.abs(err) < cfg.torque_integral_window) & \
            (np.abs(dq) < cfg.torque_integral_speed)
        limit = cfg.array("torque_integral_limit")
        step = cfg.array("torque_integral_gain") * np.where(resting, err, 0.0) * dt
        offset = np.where(np.abs(dq) >= cfg.torque_integral_speed, 0.0, mem.torque_offset)
        mem.torque_offset = np.clip(offset + step, -limit, limit)

    def _fallback_plan(self, problem: MPCProblem, shifted: FloatArray, hold_command: FloatArray,
                       ) -> tuple[FloatArray, str]:
        """The previous plan shifted (if young enough and feasible) or the last command held, in the problem's
        units (both clipped to its bounds)."""
        cfg = self.config
        mem = self.memory
        lo, hi = problem.u_center - problem.u_half, problem.u_center + problem.u_half
        if mem.plan is not None and mem.plan_age + 1 < cfg.horizon:
            candidate = np.clip(shifted, lo, hi)
            if problem.evaluate(problem.to_v(candidate)).max_violation <= cfg.constraint_tol:
                mem.plan_age += 1
                return candidate, "shifted_plan"
        mem.plan_age = cfg.horizon
        return np.tile(np.clip(hold_command, lo, hi), (cfg.horizon, 1)), "hold"
