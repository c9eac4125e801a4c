"""``MPCConfig``: the NNMPC's horizon, weights, bounds, estimator and solver budget, validated once at construction.

The tuned defaults are not written here: they are read from ``config/nnmpc.yaml`` (``TUNED_FIELDS``,
config_file.py), the file nnmpc_node loads too; ``docs/tuning.md`` says how they were chosen and on what.

- ``horizon`` N and ``dt``: the prediction horizon in control periods and the period [s] (the model's dt).
- Weights are diagonal, one value per joint (``problem.py`` has the exact cost): ``q1`` position error [1/rad²],
  ``q2`` velocity error [s²/rad²], ``r`` command change [1/(N·m)²], ``p`` the paper's integral-of-error term
  [1/(rad·s)²], whose running integral is clamped to ±``integral_limit`` [rad·s] and restarts with each reference.
- Torque bounds ``u_min`` / ``u_max`` [N·m, the driver's nominal map]: the command, not command + disturbance;
  keep them inside the driver's current clamp (``arm.py``) so that what the model is told is applied is what the
  arm gets (docs/tuning.md §Torque bound).
- Joint position limits ``q_min`` / ``q_max`` [rad]: ``arm.py``, tightened by ``limit_margin`` in the problem.
- Offset-free estimation (``disturbance_*``, mpc/disturbance.py): an input-disturbance torque per joint estimated
  by a Kalman filter on the model's one-step residual; its noise model (``disturbance_process_std``,
  ``disturbance_noise_q`` / ``_dq``, ``disturbance_initial_std``), its clamp (``disturbance_limit``) and the
  integral push (``disturbance_integral_gain``).
- Optional parts, off unless configured: ``model_correction`` (a filtered one-step velocity bias added to every
  predicted step) and the torque-offset integrator (``torque_integral_*``, controller.py).
- ``delay_steps``: the command delay in periods that the controller compensates (0: the driver's default
  ``command_sync: immediate``; 1: ``cycle``); ``delay_fraction``: a further part of a period.
- Solver: ``"sqp"`` (Gauss-Newton SQP, sqp.py), ``"cobyla"`` (NLopt LN_COBYLA, derivative-free, the paper's
  algorithm) or ``"slsqp"`` (scipy SLSQP with the exact gradients of the compiled kernel); budgets ``max_evals`` /
  ``slsqp_maxiter`` / ``sqp_maxiter`` (and ``sqp_restart_iters`` from zero torque) and ``max_solve_ms`` of wall
  time per solve (a guard: the solver stops there and the best feasible point seen is used). COBYLA searches in
  variables scaled by the Gauss-Newton curvature at the warm start (``cobyla_scaling`` = "hessian") or in
  v = u/u_max (``"box"``); ``rhobeg`` (initial trust radius) and ``xtol`` are in those units (docs/benchmarks.md
  §Solvers). Move blocking ``blocks`` (lengths of runs of equal commands, sum = N; None: every step free).
"""


from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from reach_nnmpc.arm import CONTROLLED_JOINTS, joint_by_name
from reach_nnmpc.mpc.config_file import (
    PACKAGED_CONFIG,
    ConfigFileError,
    controller_values,
    node_parameters,
    packaged_values,
)
from reach_nnmpc.mpc.disturbance import GAIN_MIN, DisturbanceSettings
from reach_nnmpc.mpc.reference_shaping import ShapingSettings, StepShaper

SOLVERS: tuple[str, ...] = ("cobyla", "slsqp", "sqp")
COBYLA_SCALINGS: tuple[str, ...] = ("box", "hessian")
SAME_CYCLE_DELAY_FRACTION = 0.5
"""``delay_fraction`` for a command sent in the same cycle (driver ``command_sync: immediate``, ``delay_steps`` 0):
the dead time from the state request to the current on the wire over the period, measured through ROS on the
simulated arm by ``bench/bench_latency.py`` (``docs/benchmarks.md`` §Solvers: median 0.46 periods; 0.40 after
round 10, where 0.5 was kept — a real lag shorter than the modelled one is the side docs/tuning.md round 10 shows
to be safe); the wire time of the replies (~14 ms of 50 at 115200 baud) is most of it, so it carries over to the real
arm's link."""
DISTURBANCE_FIELDS: tuple[str, ...] = ("disturbance_process_std", "disturbance_noise_q", "disturbance_noise_dq",
                                       "disturbance_noise_per_speed", "disturbance_noise_per_torque",
                                       "disturbance_initial_std", "disturbance_limit", "disturbance_integral_gain",
                                       "disturbance_gain_process_std", "disturbance_gain_initial_std",
                                       "disturbance_damping_process_std", "disturbance_damping_initial_std",
                                       "disturbance_damping_limit")

SHAPING_FIELDS: tuple[str, ...] = ("shaping_speed", "shaping_accel", "shaping_rate")

FloatArray = npt.NDArray[np.float64]


def _limits(attr: str) -> tuple[float, ...]:
    return tuple(float(getattr(joint_by_name(name), attr)) for name in CONTROLLED_JOINTS)


class MPCConfigError(ValueError):
    """A malformed MPC configuration; the message names the field."""


TUNED_FIELDS: tuple[str, ...] = (
    "horizon",
    "dt",
    "q1",
    "q2",
    "r",
    "p",
    "u_min",
    "u_max",
    "integral_limit",
    "blocks",
    "model_correction",
    "torque_integral_gain",
    "torque_integral_deadband",
    "torque_integral_speed",
    "torque_integral_limit",
    "disturbance_estimate",
    "disturbance_process_std",
    "disturbance_noise_q",
    "disturbance_noise_dq",
    "disturbance_noise_per_speed",
    "disturbance_noise_per_torque",
    "disturbance_initial_std",
    "disturbance_limit",
    "disturbance_integral_gain",
    "disturbance_gain_process_std",
    "disturbance_gain_initial_std",
    "disturbance_integral_speed",
    "disturbance_gain_max",
    "disturbance_damping_process_std",
    "disturbance_damping_initial_std",
    "disturbance_damping_limit",
    "reference_shaping",
    "shaping_speed",
    "shaping_accel",
    "shaping_rate",
    "delay_steps",
    "solver",
    "max_evals",
    "max_solve_ms",
    "rhobeg",
    "xtol",
    "cobyla_scaling",
    "delay_fraction",
    "sqp_maxiter",
    "sqp_restart_iters",
)
"""The fields whose defaults are the tuned values of ``config/nnmpc.yaml`` (config_file.py): no second copy here."""
_TUNED = packaged_values(set(TUNED_FIELDS))


def _tuned(name: str) -> Any:
    if name not in _TUNED:
        raise ConfigFileError(f"{PACKAGED_CONFIG}: no value for the tuned MPC field {name!r}")
    return _TUNED[name]


@dataclass(frozen=True)
class MPCConfig:
    """Everything the NNMPC needs besides the model. Per-joint fields are tuples in ``joints`` order."""

    joints: tuple[str, ...] = CONTROLLED_JOINTS
    horizon: int = _tuned("horizon")
    dt: float = _tuned("dt")
    q1: tuple[float, ...] = _tuned("q1")
    q2: tuple[float, ...] = _tuned("q2")
    r: tuple[float, ...] = _tuned("r")
    p: tuple[float, ...] = _tuned("p")
    u_min: tuple[float, ...] = _tuned("u_min")
    u_max: tuple[float, ...] = _tuned("u_max")
    q_min: tuple[float, ...] = field(default_factory=lambda: _limits("position_min"))
    q_max: tuple[float, ...] = field(default_factory=lambda: _limits("position_max"))
    limit_margin: float = 0.01
    integral_limit: float = _tuned("integral_limit")
    """|∫e dt| per joint is clamped here [rad·s] (anti-windup of the P term)."""
    reset_integral_on_new_reference: bool = True
    blocks: tuple[int, ...] | None = _tuned("blocks")
    """Move blocking: lengths of the horizon's blocks of equal commands (sum = horizon), e.g. (1, 2, 4): u_0 free,
    u_1 = u_2, u_3 = … = u_6, so 3·n variables instead of N·n. None = every step free (N blocks of 1)."""
    model_correction: float = _tuned("model_correction")
    """Offset-free correction (not in the paper; 0 = off): each period the one-step prediction error of the last
    period, filtered with this coefficient in (0, 1], is added to every predicted step (clamped to
    ``correction_limit`` = (rad, rad/s) per step). It removes the steady bias of a model that does not know the
    payload; the P term then only has to handle what is left."""
    correction_limit: tuple[float, float] = (0.0, 0.1)
    """Per-step limits of the correction on (q, q̇) [rad, rad/s]; 0 switches that part off. By default only the
    velocity is corrected: the measured velocity lags, the position's one-step error is mostly that lag."""
    torque_integral_gain: tuple[float, ...] = _tuned("torque_integral_gain")
    """K_i [N·m/(rad·s)] of the torque-offset integrator (not in the paper; 0 = off for that joint): a joint that
    rests outside ``torque_integral_deadband`` of its reference but inside ``torque_integral_window``, slower than
    ``torque_integral_speed``, gets τ_d += K_i·(r − q)·Δt added to the command; τ_d = 0 at a new reference and
    while the joint moves; |τ_d| ≤ ``torque_integral_limit``. The model is not told about τ_d (controller.py): it
    is the estimate of an input disturbance — the static friction and current dead-band a resting joint must be
    pushed through, which the model, trained on the unloaded arm, sees as a dead zone where torque does nothing —
    so the MPC cannot cancel it."""
    torque_integral_deadband: float = _tuned("torque_integral_deadband")
    """[rad] no integration closer than this to the reference: a joint resting there is where it should be, and
    pushing it on would make it break away and stick on the other side (stick-slip hunting)."""
    torque_integral_speed: float = _tuned("torque_integral_speed")
    """[rad/s] a joint moving faster than this has broken away: τ_d is reset to 0 (the offset is for a joint at
    rest, and kept it would carry the joint past its target)."""
    torque_integral_limit: tuple[float, ...] = _tuned("torque_integral_limit")
    """[N·m] per joint, |τ_d| ≤ this."""
    torque_integral_window: float = 0.1
    """[rad] the torque offset integrates only closer than this to the reference."""
    disturbance_estimate: bool = _tuned("disturbance_estimate")
    """Estimate an input-disturbance torque per joint and predict with it (mpc/disturbance.py): offset-free."""
    disturbance_process_std: tuple[float, ...] = _tuned("disturbance_process_std")
    """σ_w [N·m/√s] of the disturbance's random walk (the estimator's bandwidth)."""
    disturbance_noise_q: tuple[float, ...] = _tuned("disturbance_noise_q")
    """σ of the model's one-step residual in position [rad]."""
    disturbance_noise_dq: tuple[float, ...] = _tuned("disturbance_noise_dq")
    """σ of the model's one-step residual in velocity [rad/s]."""
    disturbance_noise_per_speed: tuple[float, ...] = _tuned("disturbance_noise_per_speed")
    """c_v [(rad/s)/(rad/s)]: the residual's σ grows by this per rad/s of the joint's speed."""
    disturbance_noise_per_torque: tuple[float, ...] = _tuned("disturbance_noise_per_torque")
    """c_u [(rad/s)/(N·m)]: ... and by this per N·m of change of the acting command."""
    disturbance_initial_std: tuple[float, ...] = _tuned("disturbance_initial_std")
    """σ of d before the first update [N·m] (also the cap of its variance)."""
    disturbance_limit: tuple[float, ...] = _tuned("disturbance_limit")
    """|d̂| ≤ this [N·m] per joint."""
    disturbance_gain_process_std: tuple[float, ...] = _tuned("disturbance_gain_process_std")
    """σ [1/√s] of the random walk of each joint's input gain g (x⁺ = f(x, g⊙u + d)); 0 with a zero
    ``disturbance_gain_initial_std``: g is not estimated and stays 1."""
    disturbance_gain_initial_std: tuple[float, ...] = _tuned("disturbance_gain_initial_std")
    """σ of g before the first update (how far from the driver's torque map the arm may be)."""
    disturbance_gain_max: float = _tuned("disturbance_gain_max")
    """ĝ ≤ this (and ≥ ``GAIN_MIN``, 0.3): how much more the arm may respond per N·m than the model predicts. A
    light wrist with little friction answers a torque several times faster than the model's average arm."""
    disturbance_damping_process_std: tuple[float, ...] = _tuned("disturbance_damping_process_std")
    """σ [N·m·s/rad/√s] of the random walk of the damping β the model lacks (model input g⊙u + d − β⊙q̇)."""
    disturbance_damping_initial_std: tuple[float, ...] = _tuned("disturbance_damping_initial_std")
    """prior σ of β [N·m·s/rad] (0 and 0 above, or a 0 limit: β is not estimated and stays 0)."""
    disturbance_damping_limit: tuple[float, ...] = _tuned("disturbance_damping_limit")
    """|β̂| ≤ this [N·m·s/rad], either sign (the arm may be damped less than the model's average arm)."""
    disturbance_integral_gain: tuple[float, ...] = _tuned("disturbance_integral_gain")
    """K_I [N·m/(rad·s)]: each period d̂ −= K_I·φ(q̇)·(r − q)·Δt before the filter's update, φ = 1/(1 + (q̇/v₀)²):
    a joint that rests off its reference where the data say nothing (static friction, the current dead-band) is
    believed to meet more resistance, and the MPC pushes harder until it moves; a moving joint is left to the
    filter, which sees what it does. At rest φ = 1 whatever the size of the error (no window)."""
    disturbance_integral_speed: float = _tuned("disturbance_integral_speed")
    """v₀ [rad/s] of the push's stillness weight φ (about the velocity measurement's resolution)."""
    reference_shaping: bool = _tuned("reference_shaping")
    """Shape a step of a constant position reference into an accelerate–cruise–exponential-approach motion that
    the controller tracks over its horizon (``reference_shaping.py``; the node and the closed-loop policy do it)."""
    shaping_speed: tuple[float, ...] = _tuned("shaping_speed")
    """The shaped move's cruise speed per joint [rad/s]."""
    shaping_accel: tuple[float, ...] = _tuned("shaping_accel")
    """... its acceleration from rest [rad/s²]."""
    shaping_rate: tuple[float, ...] = _tuned("shaping_rate")
    """... and the exponential rate of its approach to the target [1/s]."""
    delay_steps: int = _tuned("delay_steps")
    """Command delay in control periods that the controller compensates (controller.py). 0 = the driver's default
    ``command_sync: immediate`` (applied on arrival, over roughly [t_k + α·dt, t_(k+1) + α·dt], α =
    ``delay_fraction``); 1 = ``command_sync: cycle``: the command computed from the state of cycle k is sent at the
    start of cycle k+1 and holds over [t_(k+1), t_(k+2)]."""
    delay_fraction: float = _tuned("delay_fraction")
    """α ∈ [0, 1): with ``delay_steps`` = 0, the part of a period by which the command lags the state it was computed
    from — the driver's ``command_sync: immediate`` sends it in the same cycle, once the solve is done. The
    controller plans from the state α into the current command's one-step prediction (controller.py).
    ``SAME_CYCLE_DELAY_FRACTION`` is the value measured through ROS (``bench/bench_latency.py``)."""
    warm_start_candidates: bool = True
    """Start the solver from the best of a few cheap candidates besides the shifted plan (controller.py)."""
    solver: str = _tuned("solver")
    max_evals: int = _tuned("max_evals")
    max_solve_ms: float = _tuned("max_solve_ms")
    rhobeg: float = _tuned("rhobeg")
    xtol: float = _tuned("xtol")
    cobyla_scaling: str = _tuned("cobyla_scaling")
    """COBYLA's variables: ``"box"`` v = u/u_max, ``"hessian"`` v scaled by the Gauss-Newton curvature at the warm
    start (solvers.py); ``rhobeg`` and ``xtol`` are in those units."""
    slsqp_ftol: float = 1e-6
    slsqp_maxiter: int = 40
    sqp_maxiter: int = _tuned("sqp_maxiter")
    """Gauss-Newton SQP iterations at most (sqp.py)."""
    sqp_xtol: float = 1e-5
    """SQP: converged when the step's largest component (scaled units) is below this."""
    sqp_ftol: float = 1e-7
    """SQP: converged when a full step's predicted decrease is below this fraction of the cost."""
    sqp_restart_iters: int = _tuned("sqp_restart_iters")
    """SQP: iterations of a second run from zero torque after the warm-started one, the better answer kept (0 =
    none): a cheap escape from the warm start's basin (sqp.py)."""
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
                     "torque_integral_limit", *DISTURBANCE_FIELDS, *SHAPING_FIELDS):
            values = getattr(self, name)
            if isinstance(values, str | bytes) or not isinstance(values, Sequence):
                raise MPCConfigError(f"{name} must be a list of {n} numbers, got {values!r}")
            if len(values) != n:
                raise MPCConfigError(f"{name} has {len(values)} values for {n} joints {list(self.joints)}")
            for v in values:
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise MPCConfigError(f"{name} must hold finite numbers, got {values!r}")
            object.__setattr__(self, name, tuple(float(v) for v in values))
        for name in ("q1", "q2", "r", "p", "torque_integral_gain", "torque_integral_limit", *DISTURBANCE_FIELDS):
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
        _positive("torque_integral_window", self.torque_integral_window)
        _positive("disturbance_integral_speed", self.disturbance_integral_speed)
        _at_least("disturbance_gain_max", self.disturbance_gain_max, 1)
        for name in SHAPING_FIELDS:
            if any(v <= 0 for v in getattr(self, name)):
                raise MPCConfigError(f"{name} must be > 0: {getattr(self, name)}")
        if not isinstance(self.reference_shaping, bool):
            raise MPCConfigError(f"reference_shaping must be true or false, got {self.reference_shaping!r}")
        for name in ("disturbance_noise_q", "disturbance_noise_dq", "disturbance_initial_std", "disturbance_limit"):
            if any(v <= 0 for v in getattr(self, name)):
                raise MPCConfigError(f"{name} must be > 0: {getattr(self, name)}")
        if not isinstance(self.disturbance_estimate, bool):
            raise MPCConfigError(f"disturbance_estimate must be true or false, got {self.disturbance_estimate!r}")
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
                                 f"command sent in the same cycle), got delay_steps = {self.delay_steps}: for the "
                                 "driver's command_sync: cycle set delay_steps 1 and delay_fraction 0.0")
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
        if not isinstance(self.sqp_restart_iters, int) or isinstance(self.sqp_restart_iters, bool) or \
                self.sqp_restart_iters < 0:
            raise MPCConfigError(f"sqp_restart_iters must be an integer >= 0, got {self.sqp_restart_iters!r}")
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

    def disturbance_settings(self) -> DisturbanceSettings:
        """The estimator's noise model (mpc/disturbance.py)."""
        return DisturbanceSettings(self.disturbance_process_std, self.disturbance_noise_q, self.disturbance_noise_dq,
                                   self.disturbance_initial_std, self.disturbance_limit, self.dt,
                                   self.disturbance_noise_per_speed, self.disturbance_noise_per_torque,
                                   self.disturbance_gain_process_std, self.disturbance_gain_initial_std,
                                   (GAIN_MIN, float(self.disturbance_gain_max)),
                                   self.disturbance_damping_process_std, self.disturbance_damping_initial_std,
                                   self.disturbance_damping_limit)

    @property
    def reference_rows(self) -> int:
        """Rows of a reference over the horizon that ``NNMPC.solve`` takes: now, the delay steps, the plan's steps."""
        return 1 + self.delay_steps + self.horizon

    def step_shaper(self) -> StepShaper | None:
        """The reference shaping nnmpc_node and the closed-loop policy apply (``reference_shaping.py``), or None
        when ``reference_shaping`` is off."""
        if not self.reference_shaping:
            return None
        settings = ShapingSettings(self.shaping_speed, self.shaping_accel, self.shaping_rate)
        return StepShaper(settings, self.dt, self.reference_rows)

    def array(self, name: str) -> FloatArray:
        """A per-joint field as a float64 array."""
        return np.asarray(getattr(self, name), dtype=np.float64)

    def replace(self, **changes: Any) -> MPCConfig:
        """A validated copy with some fields changed."""
        return replace(self, **changes)

    @classmethod
    def from_yaml(cls, path: str | Path, **changes: Any) -> MPCConfig:
        """The configuration in an nnmpc_node parameter file (``config/nnmpc.yaml`` layout): its MPCConfig keys
        over the built-in defaults, then ``changes``. A malformed file or value raises ``ConfigFileError`` /
        ``MPCConfigError`` naming it."""
        values = controller_values(node_parameters(path), {f.name for f in fields(cls)})
        try:
            return cls(**{**values, **changes})
        except TypeError as exc:
            raise MPCConfigError(f"{path}: {exc}") from None

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _positive(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (math.isfinite(value) and value > 0):
        raise MPCConfigError(f"{name} must be a positive number, got {value!r}")


def fields_from_json(values: Mapping[str, Any]) -> dict[str, Any]:
    """MPCConfig fields decoded from JSON (lists, nested too) as keyword arguments (tuples): what a recording, a
    benchmark's ``--config`` or a variants file gives ``MPCConfig(**...)``."""
    return {name: _tuples(value) for name, value in values.items()}


def _tuples(value: Any) -> Any:
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def _at_least(name: str, value: object, lower: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (math.isfinite(value) and value >= lower):
        raise MPCConfigError(f"{name} must be a number >= {lower}, got {value!r}")


def _nonnegative(name: str, value: object) -> None:
    _at_least(name, value, 0)
