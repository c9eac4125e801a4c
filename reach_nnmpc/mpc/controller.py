"""``NNMPC``: one solve per control period, with the integral state, warm start, weights and a safe fallback.

Per ``solve(q, dq, r_q, r_dq=None, now=None, reference_changed=None)`` (a reference constant or one row per period):

1. Inputs are checked (sizes, finite): a NaN/inf state or reference raises ``ValueError`` and changes nothing.
2. The integral of the position error I_past += Δt·(r_q − q) is advanced (Δt = now − previous now, clipped to
   [0, 2·dt], or dt when ``now`` is None), only for joints within ``integral_window`` of the reference and clamped
   to ±integral_limit (anti-windup), and reset to zero when the reference changes (the paper's sum starts at t0,
   the time the reference was set).
   The torque offset τ_d (``MPCConfig.torque_integral_gain``; not in the paper) advances too: τ_d += K_i·(r − q)·Δt
   for joints at rest (|q̇| < ``torque_integral_speed``) between ``torque_integral_deadband`` and
   ``integral_window`` of the reference, clamped to ±``torque_integral_limit``, reset with the reference and
   when the joint moves faster than ``torque_integral_speed`` (it has broken away). Why:
   the shipped model, trained on the unloaded arm, has learned the wrist's and elbow's static friction as a dead
   zone where torque does nothing, so near the target the MPC sees no benefit in a small torque change and the
   paper's integral term — which acts only through that model — takes seconds to build enough cost to jump the
   dead zone (a joint stuck 2–3 % off target, issue 5). τ_d is an input-disturbance estimate: it is added to the
   command after the solve and the model is not told (``last_u``, Δu and the committed commands are the plan's),
   so the MPC does not cancel it; what it sees is the motion it causes, through the model correction, which is
   the point: once the joint breaks away the MPC is in charge again. The offset pushes towards the reference
   clipped to the joint limits (a reference beyond a limit does not wind it up) and is frozen during a fallback.
3. Delay compensation (``delay_steps`` = d, 1 by default: the driver's ``command_sync: cycle`` applies the command
   computed from the state of cycle k over [t_(k+1), t_(k+2)]): the commands already committed — the last d
   commands sent, oldest first; for d = 1 the last command, which the arm applies during the coming period — are
   rolled through the model (with the model correction) from the measured state x_k, x̂_(k+i) = f(x̂_(k+i−1),
   c_i) + bias, and the plan u_0 … u_(N−1) is optimised from x̂_(k+d), where the arm will be when u_0 takes
   effect. Δu_0 is taken against the newest committed command (the one u_0 follows on the arm), and the
   integral term continues the measured integral with the predicted errors of the delay steps,
   I = I_past + dt·Σ_(i=1..d) (r_q,k+i − q̂_(k+i)), exactly as the horizon continues it. The one-step prediction
   the model correction and the adaptation law compare with the next measurement is x̂_(k+1) (the committed
   command's), not the plan's first step. d = 0 plans from the measured state (the command applied at once).
   ``MPCResult.predicted`` is the plan's rollout from x̂_(k+d) (``delay_states`` holds x_k … x̂_(k+d)).
   A fractional lag α = ``delay_fraction`` (with d = 0: the command sent in the same cycle, as soon as the solve is
   done, reaches the arm α of a period after the state was sampled) is compensated the same way for that fraction:
   the plan starts from x̂ = x_k + α·(f(x_k, u_now) + bias − x_k), u_now the command in force, the integral
   continues by α·dt·(r_q − q̂), and the one-step prediction compared with the next measurement is x̂ + (1 − α)·
   (x̂_1 − x̂) (``delay_states`` gets the row x̂). The model keeps seeing commands held over whole periods, as it
   was trained; a blend of the two commands over the first step was tried and settled worse in the tier-2 loop
   (``docs/benchmarks.md`` §Solvers).
4. Weights: the config's (or those set with ``set_weights``), passed through the adaptation law if one is given
   (``adaptation.py``); the law sees the one-step prediction made in the previous period.
5. Warm start: the previous plan shifted by one step, its last command repeated (the first solve: the last
   command held over the horizon). With ``warm_start_candidates`` the solver starts from the best (feasible, then
   cheapest) of that, the last command held, zero torque and the mirrored shift (a braking plan): four rollouts,
   ~0.4 ms, which saves the derivative-free solver from crawling out of a stale plan when the arm must brake.
6. The solver runs within its budgets and returns the best feasible point it saw. The command is
   ``clip(plan[0] + τ_d, u_min, u_max)``.
7. Safe fallback when it returns no feasible point, raises, or produces a non-finite command: the previous plan
   shifted (if one exists, is younger than the horizon and still satisfies the joint limits from the measured
   state) — ``fallback="shifted_plan"``; otherwise hold: repeat the last applied command (Δu = 0; the torque
   offset is frozen during a fallback, so the command is the last one applied) — ``fallback="hold"``. Holding
   the last command rather than zero torque is the safe choice for a torque-driven arm under gravity and
   payload: zero torque drops the shoulder, while the last command is what was holding it.
   Fallbacks are counted by reason (the solver status that caused them) in ``fallbacks``.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from reach_nnmpc.mpc.adaptation import AdaptationInput, WeightAdaptation
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.problem import MPCProblem, StepModel, Weights, finite_vector, reference_rows
from reach_nnmpc.mpc.solvers import Solver, SolverResult, make_solver

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class MPCResult:
    u: FloatArray
    """The command to apply now (n,) [N·m]."""
    plan: FloatArray
    """The planned commands u_0 … u_{N−1} (N × n)."""
    predicted: FloatArray
    """Predicted states x_0 … x_N (N+1 × 2n) for the plan, x = [q, q̇]."""
    cost: float
    nfev: int
    solve_ms: float
    max_violation: float
    status: str
    """The solver's status (converged, max_evals, max_time, roundoff, failed, error)."""
    fallback: str | None = None
    """None, ``shifted_plan`` or ``hold``."""
    solver_evals: int = 0
    """The solver's own objective calls (``SolverResult.evaluations``)."""
    fallback_reason: str | None = None
    weights: Weights | None = None
    integral: FloatArray | None = None
    torque_offset: FloatArray | None = None
    """τ_d, the torque-offset integrator's part of ``u`` (``u`` = clip(plan[0] + τ_d))."""
    delay_states: FloatArray | None = None
    """x_k (measured) … x̂_(k+d): the states through the committed commands ((d+1) × 2n; one row when d = 0)."""
    committed: FloatArray | None = None
    """The committed commands rolled through before the plan (d × n), oldest first."""


class NNMPC:
    """The paper's NNMPC over a ``FastMLP``-like model (see ``problem.StepModel``)."""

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
        self.solver: Solver = solver if solver is not None else make_solver(self.config)
        self.adaptation = adaptation
        self.base_weights = Weights.from_config(self.config)
        self.fallbacks: Counter[str] = Counter()
        self.solves = 0
        self.reset()

    def reset(self) -> None:
        """Forget the integral, the plan, the last command, the clock and the adaptation state."""
        n = self.config.n_joints
        self.integral: FloatArray = np.zeros(n)
        self.last_u: FloatArray = np.zeros(n)
        self.torque_offset: FloatArray = np.zeros(n)
        """τ_d, the torque-offset integrator's output [N·m] (added to the command, unknown to the model)."""
        self._sent: list[FloatArray] = []  # the last delay_steps commands returned, oldest first
        self._plan: FloatArray | None = None
        self._plan_age = 0
        self._last_now: float | None = None
        self._last_ref: FloatArray | None = None
        self._last_prediction: FloatArray | None = None
        self.bias: FloatArray = np.zeros(2 * n)
        self.last_result: MPCResult | None = None
        if self.adaptation is not None:
            self.adaptation.reset()

    def set_weights(self, weights: Weights) -> None:
        """Replace the base weights (the hook for a time- or state-dependent schedule)."""
        self.base_weights = weights

    def set_last_command(self, u: npt.ArrayLike) -> None:
        """Tell the controller what was actually applied (e.g. after clamping), for Δu and the hold fallback."""
        self.last_u = finite_vector(u, self.config.n_joints, "last command") - self.torque_offset
        if self._sent:
            self._sent[-1] = self.last_u.copy()

    def committed(self) -> FloatArray:
        """The commands the arm applies before the next plan's u_0 takes effect (delay_steps × n), oldest first;
        before enough solves, the oldest known command (or ``last_u``) stands in for the missing ones."""
        d = self.config.delay_steps
        if d == 0:
            return np.zeros((0, self.config.n_joints))
        sent = self._sent[-d:]
        if not sent:
            sent = [self.last_u]
        pad = [sent[0]] * (d - len(sent))
        return np.asarray(pad + sent, dtype=np.float64).reshape(d, self.config.n_joints)

    @property
    def fallback_count(self) -> int:
        return int(sum(self.fallbacks.values()))

    def solve(self, q: npt.ArrayLike, dq: npt.ArrayLike, r_q: npt.ArrayLike, r_dq: npt.ArrayLike | None = None,
              now: float | None = None, reference_changed: bool | None = None) -> MPCResult:
        """``r_q``, ``r_dq``: a constant reference (n,), or one row per period from now, (1 + d + N) × n: row i is the
        reference at t_k + i·dt (row 0 now, rows 1..d the delay steps, the rest the plan's predicted states), e.g. a
        trajectory sampled ahead. ``reference_changed``: whether this is a new reference (the integral and the torque
        offset restart); None compares row 0 with the previous solve's, which suits a constant reference — a caller
        that follows a trajectory says True once when a new one starts, False while following it."""
        t_start = time.perf_counter()
        cfg = self.config
        n, horizon = cfg.n_joints, cfg.horizon
        q_arr = finite_vector(q, n, "q")
        dq_arr = finite_vector(dq, n, "dq")
        rows = 1 + cfg.delay_steps + horizon
        r_rows = reference_rows(r_q, rows, n, "r_q")
        rdq_rows = np.zeros((rows, n)) if r_dq is None else reference_rows(r_dq, rows, n, "r_dq")
        r_arr = r_rows[0]
        if now is not None and not np.isfinite(now):
            raise ValueError(f"now must be finite, got {now!r}")
        # clock and integral
        if now is None or self._last_now is None:
            dt_eff = cfg.dt
        else:
            dt_eff = float(np.clip(now - self._last_now, 0.0, 2.0 * cfg.dt))
        self._last_now = now
        if reference_changed is None:
            reference_changed = self._last_ref is not None and bool(np.any(np.abs(r_arr - self._last_ref) > 1e-9))
        if reference_changed:
            self.torque_offset = np.zeros(n)
            if cfg.reset_integral_on_new_reference:
                self.integral = np.zeros(n)
        self._last_ref = r_arr
        err = r_arr - q_arr
        err = np.where(np.abs(err) < cfg.integral_window, err, 0.0)
        self.integral = np.clip(self.integral + dt_eff * err, -cfg.integral_limit, cfg.integral_limit)
        offset_before = self.torque_offset
        # the offset pushes towards the reachable target: a reference beyond a joint limit must not wind it up
        # against the limit the plan respects
        reachable = np.clip(r_arr, self.problem.q_lo, self.problem.q_hi)
        self._advance_torque_offset(reachable - q_arr, dq_arr, dt_eff)
        # weights
        weights = self.base_weights
        if self.adaptation is not None:
            weights = self.adaptation.update(weights, AdaptationInput(dt_eff, q_arr, dq_arr, r_arr,
                                                                      self._last_prediction))
        x_meas = np.concatenate([q_arr, dq_arr])
        if cfg.model_correction > 0 and self._last_prediction is not None:
            lim = np.repeat(np.asarray(cfg.correction_limit, dtype=np.float64), n)
            self.bias = np.clip(self.bias + cfg.model_correction * (x_meas - self._last_prediction), -lim, lim)
        # delay compensation: roll through the committed commands to where the arm will be when u_0 acts
        committed = self.committed()
        fraction = cfg.delay_fraction
        delay_states = np.empty((cfg.delay_steps + 1 + (fraction > 0), 2 * n))
        delay_states[0] = x = x_meas
        integral = self.integral.copy()
        # the whole periods of delay through the committed commands, then the fractional lag (same-cycle mode):
        # the command in force now still acts for that fraction of the period, so the plan starts from the state
        # that far into its one-step prediction
        lags = [(c, 1.0) for c in committed] + ([(self.last_u, fraction)] if fraction > 0 else [])
        for i, (c, share) in enumerate(lags):
            x = x + share * (np.asarray(self.model.step(x, c), dtype=np.float64) + self.bias - x)
            if not np.all(np.isfinite(x)):
                x = delay_states[i].copy()  # a broken model must not poison the problem; the solver falls back
            delay_states[i + 1] = x
            # the reference where this lag ends: row i + 1 after a whole period, in between after a fraction
            r_lag = r_rows[i] + share * (r_rows[i + 1] - r_rows[i])
            integral = integral + share * cfg.dt * (r_lag - x[:n])
        u_prev = committed[-1] if cfg.delay_steps else self.last_u
        problem = self.problem
        plan_r, plan_rdq = r_rows[1 + cfg.delay_steps:], rdq_rows[1 + cfg.delay_steps:]
        if fraction > 0:
            # the plan starts a fraction of a period late, so its steps fall that far between the rows (the last
            # row, with none after it, held)
            plan_r = plan_r + fraction * (np.vstack([plan_r[1:], plan_r[-1:]]) - plan_r)
            plan_rdq = plan_rdq + fraction * (np.vstack([plan_rdq[1:], plan_rdq[-1:]]) - plan_rdq)
        problem.set_state(delay_states[-1], plan_r, plan_rdq, u_prev, integral, weights, self.bias)
        # warm start
        if self._plan is not None:
            shifted = np.vstack([self._plan[1:], self._plan[-1:]])
        else:
            shifted = np.tile(self.last_u, (horizon, 1))
        v0 = problem.to_v(shifted)
        if cfg.warm_start_candidates:
            v0 = self.best_start(problem, v0)
        try:
            result = self.solver.solve(problem, v0)
        except Exception as exc:  # a solver or model bug must not stop the arm: fall back
            result = SolverResult(None, float("inf"), float("inf"), problem.nfev, "error",
                                  f"{type(exc).__name__}: {exc}")
        fallback: str | None = None
        reason: str | None = None
        plan: FloatArray | None = None
        if result.v is not None:
            plan = problem.to_u(result.v)
            if not np.all(np.isfinite(plan)):
                plan = None
        if plan is not None:
            self._plan_age = 0
        else:
            reason = "infeasible" if result.status == "converged" else result.status
            self.fallbacks[reason] += 1
            plan, fallback = self._fallback_plan(problem, shifted)
            self.torque_offset = offset_before  # a fallback repeats what was applied: the offset is frozen
        evaluation = problem.evaluate(problem.to_v(plan))
        self._plan = plan
        u = plan[0].copy()
        self.last_u = u
        if cfg.delay_steps:
            self._sent = [*self._sent[-(cfg.delay_steps - 1):], u.copy()] if cfg.delay_steps > 1 else [u.copy()]
            self._last_prediction = delay_states[1].copy()
        elif fraction > 0:  # the next state is measured (1 − α) of a period into the plan's first step
            self._last_prediction = evaluation.states[0] + (1.0 - fraction) * (evaluation.states[1]
                                                                               - evaluation.states[0])
        else:
            self._last_prediction = evaluation.states[1].copy()
        self.solves += 1
        out = MPCResult(
            u=np.clip(u + self.torque_offset, cfg.array("u_min"), cfg.array("u_max")), plan=plan,
            predicted=evaluation.states, cost=evaluation.cost, nfev=problem.nfev,
            solve_ms=(time.perf_counter() - t_start) * 1000.0, max_violation=evaluation.max_violation,
            status=result.status, fallback=fallback, solver_evals=result.evaluations,
            fallback_reason=reason if reason is None else (f"{reason}: {result.message}" if result.message else reason),
            weights=weights, integral=self.integral.copy(), torque_offset=self.torque_offset.copy(),
            delay_states=delay_states, committed=committed)
        self.last_result = out
        return out

    def _advance_torque_offset(self, err: FloatArray, dq: FloatArray, dt: float) -> None:
        """τ_d += K_i·e·Δt for the joints at rest near (not at) their reference; 0 for moving joints; clamped."""
        cfg = self.config
        resting = (np.abs(err) > cfg.torque_integral_deadband) & (np.abs(err) < cfg.integral_window) & \
            (np.abs(dq) < cfg.torque_integral_speed)
        limit = cfg.array("torque_integral_limit")
        step = cfg.array("torque_integral_gain") * np.where(resting, err, 0.0) * dt
        # a joint that moves has broken away: the static friction τ_d pushed it through is gone, and τ_d kept
        # would carry it past the target (in the tier-2 loop: 4 of 36 runs over 3 s when kept, 0 of 36 reset)
        offset = np.where(np.abs(dq) >= cfg.torque_integral_speed, 0.0, self.torque_offset)
        self.torque_offset = np.clip(offset + step, -limit, limit)

    def best_start(self, problem: MPCProblem, v_shifted: FloatArray) -> FloatArray:
        """The best of a few cheap starts (one rollout each): the shifted plan, the last command held, zero torque,
        and the shifted plan mirrored (a braking plan). Feasible before infeasible, then lowest cost."""
        candidates = [v_shifted, problem.to_v(np.tile(self.last_u, (self.config.horizon, 1))),
                      problem.to_v(np.zeros((self.config.horizon, self.config.n_joints))), -v_shifted]
        tol = self.config.constraint_tol

        def key(v: FloatArray) -> tuple[bool, float]:
            evaluation = problem.evaluate(v)
            return evaluation.max_violation > tol, evaluation.cost

        return min(candidates, key=key)

    def _fallback_plan(self, problem: MPCProblem, shifted: FloatArray) -> tuple[FloatArray, str]:
        cfg = self.config
        if self._plan is not None and self._plan_age + 1 < cfg.horizon:
            candidate = np.clip(shifted, cfg.array("u_min"), cfg.array("u_max"))
            if problem.evaluate(problem.to_v(candidate)).max_violation <= cfg.constraint_tol:
                self._plan_age += 1
                return candidate, "shifted_plan"
        self._plan_age = cfg.horizon
        hold = np.clip(self.last_u, cfg.array("u_min"), cfg.array("u_max"))
        return np.tile(hold, (cfg.horizon, 1)), "hold"
