"""What a solve returns (``MPCResult``) and what ``NNMPC.prepare`` hands to the solver and to ``finish``
(``PreparedSolve``): plain records, apart from the controller so that readers of results need not import it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from reach_nnmpc.mpc.problem import Weights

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
    disturbance: FloatArray | None = None
    """d̂ [N·m] the solve predicted with (after this period's update)."""
    disturbance_gain: FloatArray | None = None
    """ĝ, the input gain the solve predicted with (the model input was ĝ⊙u + d̂ − β̂⊙q̇)."""
    disturbance_damping: FloatArray | None = None
    """β̂ [N·m·s/rad], the damping the solve predicted with (zeros when it is not estimated)."""


@dataclass(frozen=True)
class PreparedSolve:
    """What ``NNMPC.prepare`` hands to the solver and to ``finish``; the problem itself is ``NNMPC.problem``."""

    weights: Weights
    """The weights of this solve (after the adaptation law)."""
    gain: FloatArray
    """ĝ (n,): the plan is solved in the model's input units w = ĝ⊙u."""
    shifted: FloatArray
    """The previous plan shifted by one step, in w units (N × n): the warm start and the first fallback."""
    v0: FloatArray
    """The warm start in the solver's variables."""
    delay_states: FloatArray
    committed: FloatArray
    offset_before: FloatArray
    """τ_d before this period's update (a fallback freezes it there)."""
