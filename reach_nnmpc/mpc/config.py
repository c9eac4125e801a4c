"""``MPCConfig``: the NNMPC's horizon, weights, bounds and solver budget, validated once at construction.

Defaults (tuned in the tier-2 closed loop, MuJoCo arm + the shipped model; see ``test/test_closed_loop.py``):

- ``horizon`` N = 7, ``dt`` = 0.05 s: the seed paper's values.
- Weights are diagonal, one value per joint, constant unless an adaptation law changes them on line: ``q1`` position
  error [1/rad²], ``q2`` velocity error [s²/rad²], ``r`` command change [1/(N·m)²], ``p`` the integral-of-error term
  [1/(rad·s)²] (see ``problem.py`` for the exact cost). Tuned defaults Q1 = [929.5, 370.2, 304.6, 303.4], Q2 = [14.12,
  21.76, 7.822, 12.0], R = [0.6, 1.0, 1.563, 23.03], P = [307.9, 263.0, 1333.8, 60.0], ``model_correction`` 0.5, with
  the one-period delay compensated (``delay_steps`` = 1) and the default model retrained on the excitation with fast
  torque steps. Found by random searches (log-uniform perturbations, ~150 candidates in all) in the tier-2 loop with
  the ROS loop's timing (``loop.closed_loop.run_closed_loop`` default: the command from the state at t_k holds over
  [t_(k+1), t_(k+2)]), MuJoCo arm (nominal physics, sensor-noise seeds 0–3) + the shipped model, COBYLA at 110
  evaluations, scored on the slowest joint's 2 % settling time and the overshoot over the paper's two payload cases
  and the unloaded step. R for E (×1.5) and D (×3) was raised afterwards: in the ROS demo the shoulder hunted at ~2.5
  Hz around the target with the searched values (6 demo runs each way, see the issue-5 note). The loop is sensitive:
  the 2 % band of a 0.5 rad step is 0.01 rad, about what Coulomb friction and the current dead-band let a joint stick
  at, so a joint that overshoots by 2–4 % may stay there for a second or more (B and E most often); rounding the
  weights to two digits moved single settling times by ±1 s. Re-tune when the model changes
  (``bench/tune_mpc.py``). The torque-offset integrator (``torque_integral_gain`` = (0, 0, 60, 20) for E, D, C, B,
  dead band 5 mrad, rest speed 0.05 rad/s, limits (2, 2, 2, 0.4) N·m; hand-tuned in the tier-2 loop, 6 seeds × the
  3 cases, then confirmed by ``bench/tune_mpc.py``: none of 23 random perturbations of it and of Q1, R did better)
  is what removed the stuck joints: without it 9 of 12 tier-2 runs reached 2 % in 3 s, with it 12 of 12 (18 of 18
  with the unloaded step; with 12 seeds × the 3 cases and the final weights: 25 of 36 without, 36 of 36 with);
  the same gain of 20 or 60 on E and D too gave 9 of 12. With the offset on, B's integral
  weight P was lowered from 235.5 to 60: the paper's integral, wound up during the approach, held the wrist 1–2 %
  past its target against the offset (ROS demo: 10 of 12 runs within 3 s at 235.5 — one miss ran beside another
  demo —, 12 of 12 at 60; tier 2 with 12 seeds: 0 of 36 runs over 3 s either way). C's must stay high (400
  instead of 1333.8: 23 of 36 over 3 s): the elbow C gets the largest integral weight (least damped joint). B's
  small torque range (±0.55 N·m) makes its Δu weight 20–40× E/D's.
- Torque bounds ``u_min`` / ``u_max`` [N·m]: ±6 N·m for E, D, C and ±0.55 N·m for B. The driver clamps at the
  current limit (``arm.py``: 450 mA → 9.07 N·m for E/D/C, 85 mA → 0.60 N·m for B). The MPC keeps inside
  that clamp so that what the model is told is applied is what the arm gets (a clamped command is a model error),
  with headroom for rounding in the mA conversion. ±6 N·m is 1.5× the largest static load in the reference table
  (the 1 kg block at full shoulder extension needs 3.95 N·m; physics ref §5.3), so holding plus acceleration fits;
  on B the wrench's off-axis torque (0.2–0.4 N·m) fits inside ±0.55 N·m.
- Joint position limits ``q_min`` / ``q_max`` [rad]: ``arm.py`` (RDML joint_limits.yaml), tightened by
  ``limit_margin`` inside the optimisation (the predicted q_k must stay ``limit_margin`` inside the hard limit).
- Solver: ``"cobyla"`` (NLopt LN_COBYLA, derivative-free, the paper's algorithm), ``"slsqp"`` (scipy SLSQP with the
  exact gradients of the compiled kernel) or ``"sqp"`` (Gauss-Newton SQP, sqp.py). Budget: ``max_evals`` COBYLA
  evaluations, ``slsqp_maxiter`` / ``sqp_maxiter`` iterations, and ``max_solve_ms`` of wall time per solve (a
  guard: the solver stops there and the best feasible point seen is used). COBYLA searches in variables scaled by
  the Gauss-Newton curvature at the warm start (``cobyla_scaling`` = "hessian"), ``rhobeg`` = 1.5 and ``xtol`` in
  those units; 110 evaluations then reach a cost gap p95 of ~1.6 % on ``reach-nnmpc bench mpc`` (in v = u/u_max,
  the previous scaling, ~15 %); figures and the choice in ``docs/benchmarks.md`` §Solvers.
- Move blocking ``blocks`` = (1, 2, 4) by default: u_0 free, u_1 = u_2, u_3 = … = u_6 — 12 variables instead of 28
  (COBYLA spends n+1 evaluations on its first linear model and its step cost grows with n). ``blocks=None``
  restores the full N·n problem.
- ``delay_steps`` = 1: the one-period command delay of the driver's default ``command_sync: cycle`` (the command
  computed at t_k holds over [t_(k+1), t_(k+2)]); the controller rolls the measured state forward through the
  command already committed before it plans (controller.py). 0 for ``command_sync: immediate``.
- ``model_correction`` = 0.5: the offset-free velocity correction (controller.py); without it an unknown payload
  leaves a sag that the integral term, acting through the (wrong) model, removes only slowly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from reach_nnmpc.arm import CONTROLLED_JOINTS, joint_by_name

SOLVERS: tuple[str, ...] = ("cobyla", "slsqp", "sqp")
COBYLA_SCALINGS: tuple[str, ...] = ("box", "hessian")
SAME_CYCLE_DELAY_FRACTION = 0.5
"""``delay_fraction`` for a command sent in the same cycle (driver ``command_sync: immediate``, ``delay_steps`` 0):
the median dead time from the state request to the current on the wire over the period, measured through ROS on
the simulated arm by ``bench/bench_latency.py`` (``docs/benchmarks.md`` §Solvers); the wire time of the replies
(~14 ms of 50 at 115200 baud) is most of it, so it carries over to the real arm's link."""

FloatArray = npt.NDArray[np.float64]


def _limits(attr: str) -> tuple[float, ...]:
    return tuple(float(getattr(joint_by_name(name), attr)) for name in CONTROLLED_JOINTS)


class MPCConfigError(ValueError):
    """A malformed MPC configuration; the message names the field."""


@dataclass(frozen=True)
class MPCConfig:
    """Everything the NNMPC needs besides the model. Per-joint fields are tuples in ``joints`` order."""

    joints: tuple[str, ...] = CONTROLLED_JOINTS
    horizon: int = 7
    dt: float = 0.05
    q1: tuple[float, ...] = (929.5, 370.2, 304.6, 303.4)
    q2: tuple[float, ...] = (14.12, 21.76, 7.822, 12.0)
    r: tuple[float, ...] = (0.6, 1.0, 1.563, 23.03)
    p: tuple[float, ...] = (307.9, 263.0, 1333.8, 60.0)
    u_min: tuple[float, ...] = (-6.0, -6.0, -6.0, -0.55)
    u_max: tuple[float, ...] = (6.0, 6.0, 6.0, 0.55)
    q_min: tuple[float, ...] = field(default_factory=lambda: _limits("position_min"))
    q_max: tuple[float, ...] = field(default_factory=lambda: _limits("position_max"))
    limit_margin: float = 0.01
    integral_limit: float = 0.5
    """|∫e dt| per joint is clamped here [rad·s] (anti-windup of the P term)."""
    integral_window: float = 0.1
    """The measured integral advances only for joints with |r − q| below this [rad] (conditional integration:
    the error of a large move's transient would otherwise wind the integral up and force an overshoot)."""
    reset_integral_on_new_reference: bool = True
    blocks: tuple[int, ...] | None = (1, 2, 4)
    """Move blocking: lengths of the horizon's blocks of equal commands (sum = horizon), e.g. (1, 2, 4): u_0 free,
    u_1 = u_2, u_3 = … = u_6, so 3·n variables instead of N·n. None = every step free (N blocks of 1)."""
    model_correction: float = 0.5
    """Offset-free correction (not in the paper; 0 = off): each period the one-step prediction error of the last
    period, filtered with this coefficient in (0, 1], is added to every predicted step (clamped to
    ``correction_limit`` = (rad, rad/s) per step). It removes the steady bias of a model that does not know the
    payload; the P term then only has to handle what is left."""
    correction_limit: tuple[float, float] = (0.0, 0.1)
    """Per-step limits of the correction on (q, q̇) [rad, rad/s]; 0 switches that part off. By default only the
    velocity is corrected: the measured velocity lags, the position's one-step error is mostly that lag."""
    torque_integral_gain: tuple[float, ...] = (0.0, 0.0, 60.0, 20.0)
    """K_i [N·m/(rad·s)] of the torque-offset integrator (not in the paper; 0 = off for that joint): a joint that
    rests outside ``torque_integral_deadband`` of its reference but inside ``integral_window``, slower than
    ``torque_integral_speed``, gets τ_d += K_i·(r − q)·Δt added to the command; τ_d = 0 at a new reference and
    while the joint moves; |τ_d| ≤ ``torque_integral_limit``. The model is not told about τ_d (controller.py): it
    is the estimate of an input disturbance — the static friction and current dead-band a resting joint must be
    pushed through, which the model, trained on the unloaded arm, sees as a dead zone where torque does nothing —
    so the MPC cannot cancel it."""
    torque_integral_deadband: float = 0.005
    """[rad] no integration closer than this to the reference: a joint resting there is where it should be, and
    pushing it on would make it break away and stick on the other side (stick-slip hunting)."""
    torque_integral_speed: float = 0.05
    """[rad/s] a joint moving faster than this has broken away: τ_d is reset to 0 (the offset is for a joint at
    rest, and kept it would carry the joint past its target)."""
    torque_integral_limit: tuple[float, ...] = (2.0, 2.0, 2.0, 0.4)
    """[N·m] per joint, |τ_d| ≤ this."""
    delay_steps: int = 1
    """Command delay in control periods that the controller compensates (controller.py). 1 = the driver's default
    ``command_sync: cycle``: the command computed from the state of cycle k is sent at the start of cycle k+1 and
    holds over [t_(k+1), t_(k+2)]; 0 = ``command_sync: immediate`` (applied on arrival, over roughly [t_k, t_(k+1)])."""
    delay_fraction: float = 0.0
    """α ∈ [0, 1): with ``delay_steps`` = 0, the part of a period by which the command lags the state it was computed
    from — the driver's ``command_sync: immediate`` sends it in the same cycle, once the solve is done. The
    controller plans from the state α into the current command's one-step prediction (controller.py).
    ``SAME_CYCLE_DELAY_FRACTION`` is the value measured through ROS (``bench/bench_latency.py``)."""
    warm_start_candidates: bool = True
    """Start the solver from the best of a few cheap candidates besides the shifted plan (controller.py)."""
    solver: str = "cobyla"
    max_evals: int = 110
    max_solve_ms: float = 18.0
    rhobeg: float = 1.5
    xtol: float = 1e-3
    cobyla_scaling: str = "hessian"
    """COBYLA's variables: ``"box"`` v = u/u_max, ``"hessian"`` v scaled by the Gauss-Newton curvature at the warm
    start (solvers.py); ``rhobeg`` and ``xtol`` are in those units."""
    slsqp_ftol: float = 1e-6
    slsqp_maxiter: int = 40
    sqp_maxiter: int = 6
    """Gauss-Newton SQP iterations at most (sqp.py)."""
    sqp_xtol: float = 1e-5
    """SQP: converged when the step's largest component (scaled units) is below this."""
    sqp_ftol: float = 1e-7
    """SQP: converged when a full step's predicted decrease is below this fraction of the cost."""
    constraint_tol: float = 1e-6
    """A point is feasible when every joint-limit margin is ≥ −constraint_tol [rad]."""

    def __post_init__(self) -> None:
        n = len(self.joints)
        if n < 1 or len(set(self.joints)) != n or not all(isinstance(j, str) and j for j in self.joints):
            raise MPCConfigError(f"joints must be distinct non-empty names, got {self.joints!r}")
        if not isinstance(self.horizon, int) or isinstance(self.horizon, bool) or not 1 <= self.horizon <= 50:
            raise MPCConfigError(f"horizon must be an integer in 1..50, got {self.horizon!r}")
        _positive("dt", self.dt)
        for name in ("q1", "q2", "r", "p", "u_min", "u_max", "q_min", "q_max", "torque_integral_gain",
                     "torque_integral_limit"):
            values = getattr(self, name)
            if isinstance(values, str | bytes) or not isinstance(values, Sequence):
                raise MPCConfigError(f"{name} must be a list of {n} numbers, got {values!r}")
            if len(values) != n:
                raise MPCConfigError(f"{name} has {len(values)} values for {n} joints {list(self.joints)}")
            for v in values:
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise MPCConfigError(f"{name} must hold finite numbers, got {values!r}")
            object.__setattr__(self, name, tuple(float(v) for v in values))
        for name in ("q1", "q2", "r", "p", "torque_integral_gain", "torque_integral_limit"):
            if any(v < 0 for v in getattr(self, name)):
                raise MPCConfigError(f"weights must be >= 0: {name} = {getattr(self, name)}")
        for j, (lo, hi) in enumerate(zip(self.u_min, self.u_max, strict=True)):
            if not lo < hi:
                raise MPCConfigError(f"u_min < u_max needed for {self.joints[j]}: {lo} .. {hi}")
        for j, (lo, hi) in enumerate(zip(self.q_min, self.q_max, strict=True)):
            if not lo + 2 * self.limit_margin < hi:
                raise MPCConfigError(f"q_min + 2·limit_margin < q_max needed for {self.joints[j]}: {lo} .. {hi}")
        _nonnegative("limit_margin", self.limit_margin)
        _positive("integral_limit", self.integral_limit)
        _positive("integral_window", self.integral_window)
        _nonnegative("torque_integral_deadband", self.torque_integral_deadband)
        _positive("torque_integral_speed", self.torque_integral_speed)
        if not (isinstance(self.model_correction, int | float) and 0.0 <= self.model_correction <= 1.0):
            raise MPCConfigError(f"model_correction must be in [0, 1], got {self.model_correction!r}")
        if len(self.correction_limit) != 2 or any(not (math.isfinite(c) and c >= 0) for c in self.correction_limit):
            raise MPCConfigError(f"correction_limit must be two numbers >= 0, got {self.correction_limit!r}")
        if isinstance(self.delay_steps, bool) or not isinstance(self.delay_steps, int) or \
                not 0 <= self.delay_steps <= 10:
            raise MPCConfigError(f"delay_steps must be an integer in 0..10, got {self.delay_steps!r}")
        if isinstance(self.delay_fraction, bool) or not isinstance(self.delay_fraction, int | float) or \
                not 0.0 <= self.delay_fraction < 1.0:
            raise MPCConfigError(f"delay_fraction must be a number in [0, 1), got {self.delay_fraction!r}")
        if self.delay_fraction > 0 and self.delay_steps > 0:
            raise MPCConfigError("delay_fraction > 0 needs delay_steps = 0 (a fractional lag is modelled for a "
                                 f"command sent in the same cycle), got delay_steps = {self.delay_steps}")
        if self.blocks is not None:
            blocks = self.blocks
            if isinstance(blocks, str | bytes) or not isinstance(blocks, Sequence) or not blocks or any(
                    isinstance(b, bool) or not isinstance(b, int) or b < 1 for b in blocks):
                raise MPCConfigError(f"blocks must be a list of positive integers, got {blocks!r}")
            if sum(blocks) != self.horizon:
                raise MPCConfigError(f"blocks {list(blocks)} sum to {sum(blocks)}, not the horizon {self.horizon}")
            object.__setattr__(self, "blocks", tuple(int(b) for b in blocks))
        if self.solver not in SOLVERS:
            raise MPCConfigError(f"unknown solver {self.solver!r}; choose one of {SOLVERS}")
        if not isinstance(self.max_evals, int) or isinstance(self.max_evals, bool) or self.max_evals < 1:
            raise MPCConfigError(f"max_evals must be a positive integer, got {self.max_evals!r}")
        if not isinstance(self.slsqp_maxiter, int) or self.slsqp_maxiter < 1:
            raise MPCConfigError(f"slsqp_maxiter must be a positive integer, got {self.slsqp_maxiter!r}")
        if not isinstance(self.sqp_maxiter, int) or isinstance(self.sqp_maxiter, bool) or self.sqp_maxiter < 1:
            raise MPCConfigError(f"sqp_maxiter must be a positive integer, got {self.sqp_maxiter!r}")
        _positive("sqp_xtol", self.sqp_xtol)
        _positive("sqp_ftol", self.sqp_ftol)
        _positive("max_solve_ms", self.max_solve_ms)
        _positive("rhobeg", self.rhobeg)
        if self.cobyla_scaling not in COBYLA_SCALINGS:
            raise MPCConfigError(f"cobyla_scaling must be one of {COBYLA_SCALINGS}, got {self.cobyla_scaling!r}")
        if self.cobyla_scaling == "box" and self.rhobeg > 2.0:
            raise MPCConfigError(f"rhobeg is in scaled units (v ∈ [-1, 1]); {self.rhobeg} > 2 makes no sense")
        _positive("xtol", self.xtol)
        _positive("slsqp_ftol", self.slsqp_ftol)
        _nonnegative("constraint_tol", self.constraint_tol)

    # --- derived arrays ------------------------------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def block_lengths(self) -> tuple[int, ...]:
        return self.blocks if self.blocks is not None else (1,) * self.horizon

    @property
    def n_vars(self) -> int:
        """Decision variables: one torque vector per block (N·n without move blocking)."""
        return len(self.block_lengths) * self.n_joints

    def array(self, name: str) -> FloatArray:
        """A per-joint field as a float64 array."""
        return np.asarray(getattr(self, name), dtype=np.float64)

    def replace(self, **changes: Any) -> MPCConfig:
        """A validated copy with some fields changed."""
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _positive(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (math.isfinite(value) and value > 0):
        raise MPCConfigError(f"{name} must be a positive number, got {value!r}")


def _nonnegative(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (math.isfinite(value) and value >= 0):
        raise MPCConfigError(f"{name} must be a number >= 0, got {value!r}")
