"""Warm starts: the best of a few cheap candidate plans, one rollout each, before the local solver runs.

The solvers are local, and the learned model has plateaus — where the arm runs at its speed limit a torque change
barely changes the prediction, so the cost is flat and neither COBYLA's linear models nor a gradient point to the
brake. Starting from the previous plan alone, a solve can then stay on the plateau while its own prediction runs
far past the target (seen on the control benchmark's randomised plants). The candidates:

- the previous plan shifted by one step (the usual warm start), the last command held, zero torque, and the shifted
  plan mirrored (a braking plan);
- **feedback plans**: the model rolled out from the problem's start under a saturated PD law towards the reference,
  u_k = clip(u_hold + K_p·(e_k − τ·q̇_k), u_min, u_max), e_k = r_q − q_k on the predicted state, with
  K_p = (u_max − u_min)/(2·``FEEDBACK_BAND``) (full torque at that much error) and the lead times τ of
  ``FEEDBACK_LEAD_S``; u_hold is the last command (what was holding or moving the arm). Each brakes in time for its
  own τ, whatever plateau the arm is on.

Feasible candidates come before infeasible ones, then the lowest cost.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from reach_nnmpc.mpc.problem import MPCProblem

FloatArray = npt.NDArray[np.float64]

FEEDBACK_BAND = 0.1
"""[rad] position error at which a feedback candidate's command saturates."""
FEEDBACK_LEAD_S: tuple[float, ...] = (0.15, 0.3, 0.5)
"""[s] lead times τ of the feedback candidates (how early each one brakes)."""


def feedback_plan(problem: MPCProblem, u_hold: FloatArray, lead_s: float, band: float = FEEDBACK_BAND) -> FloatArray:
    """The plan (N × n) of the saturated PD law of the module docstring, rolled out through the problem's model
    (with its disturbance, damping and bias) from its start state."""
    n, horizon = problem.n_joints, problem.horizon
    lo = problem.u_center - problem.u_half
    hi = problem.u_center + problem.u_half
    gain = problem.u_half / band
    x = problem.x0.copy()
    plan = np.empty((horizon, n))
    for k in range(horizon):
        # the reference row of the state this command leads to (a trajectory moves it; a set point repeats it)
        u = np.clip(u_hold + gain * ((problem.r_q[k] - x[:n]) + lead_s * (problem.r_dq[k] - x[n:])), lo, hi)
        plan[k] = u
        model_input = u + problem.disturbance - problem.damping * x[n:]
        x = np.asarray(problem.model.step(x, model_input), dtype=np.float64) + problem.bias
        if not np.all(np.isfinite(x)):
            plan[k + 1:] = u
            break
    return plan


def best_start(problem: MPCProblem, v_shifted: FloatArray, last_u: FloatArray, tol: float,
               leads: Sequence[float] = FEEDBACK_LEAD_S) -> FloatArray:
    """The best candidate start (scaled variables) of the module docstring."""
    horizon, n = problem.horizon, problem.n_joints
    candidates = [v_shifted, problem.to_v(np.tile(last_u, (horizon, 1))), problem.to_v(np.zeros((horizon, n))),
                  -v_shifted]
    candidates += [problem.to_v(feedback_plan(problem, last_u, lead)) for lead in leads]

    def key(v: FloatArray) -> tuple[bool, float]:
        evaluation = problem.evaluate(v)
        return evaluation.max_violation > tol, evaluation.cost

    return min(candidates, key=key)
