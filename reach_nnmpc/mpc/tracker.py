"""What every solver returns (``SolverResult``) and how it keeps its answer (``Tracker``): the best *feasible* point
it evaluated (margins ≥ −constraint_tol), so the answer is never worse than the warm start when the warm start is
feasible, and an out-of-budget solve still returns a usable point. When no feasible point was seen,
``SolverResult.v`` is None and the controller falls back (controller.py).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from reach_nnmpc.mpc.problem import Evaluation, MPCProblem

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SolverResult:
    """The best feasible point found (None if none), its cost and violation, and how the solve ended.

    ``status``: ``converged`` (the solver's own tolerance), ``max_evals``, ``max_time`` (budgets),
    ``roundoff``, ``failed`` (the solver reported failure) or ``error`` (it raised; ``message`` says what).
    """

    v: FloatArray | None
    cost: float
    max_violation: float
    nfev: int
    status: str
    message: str = ""
    evaluations: int = 0
    """The solver's own objective calls (``nfev`` also counts the warm-start and cached rollouts): COBYLA re-run
    with ``max_evals`` = this and no clock retraces the same path — how a replay reproduces a solve the wall-time
    budget cut."""

    @property
    def feasible(self) -> bool:
        return self.v is not None


class Solver(Protocol):
    name: str

    def solve(self, problem: MPCProblem, v0: FloatArray) -> SolverResult: ...


class Tracker:
    """Keeps the best feasible evaluated point and the deadline of one solve."""

    def __init__(self, tol: float, budget_s: float) -> None:
        self.tol = tol
        self.calls = 0
        self.deadline = time.perf_counter() + budget_s
        self.best_v: FloatArray | None = None
        self.best_cost = float("inf")
        self.least_violation = float("inf")

    def see(self, v: FloatArray, evaluation: Evaluation) -> None:
        violation = evaluation.max_violation
        self.least_violation = min(self.least_violation, violation)
        if violation <= self.tol and evaluation.cost < self.best_cost:
            self.best_cost = evaluation.cost
            self.best_v = np.array(v, dtype=np.float64)

    def result(self, problem: MPCProblem, status: str, message: str = "") -> SolverResult:
        if self.best_v is None:
            return SolverResult(None, float("inf"), self.least_violation, problem.nfev, status,
                                message or "no feasible point evaluated", self.calls)
        violation = problem.evaluate(self.best_v).max_violation
        return SolverResult(self.best_v, self.best_cost, violation, problem.nfev, status, message, self.calls)
