"""A ROS-free closed loop (docs/design.md, testing tier 2): a ``Plant`` + a controller stepping at dt in one Python
loop.

Each period: read [q, q̇] of the controlled joints from the plant (device ids from ``reach_nnmpc.arm``), ask the
policy for a torque, convert N·m → mA with ``JointSpec.command_current_ma`` exactly as the driver does (clamped to
the current limit, rounded to float32 as on the wire), send CURRENT setpoints, advance the plant's clock by dt.
When the command takes effect (``latency``):

- None (default): the ROS loop's timing for the policy's configuration (:func:`loop_latency`): the driver mode its
  ``MPCConfig.delay_steps`` compensates — the package default, a command sent in the same cycle half a period
  after its state, for the PID and any other policy.
- ``"period"``: the ROS loop's timing with the driver's ``command_sync: cycle`` — the command computed from the
  state read at t_k is sent at the start of the next cycle and holds over [t_(k+1), t_(k+2)] (a fixed one-period
  delay, what ``MPCConfig.delay_steps`` = 1 compensates).
- a number of seconds in [0, dt]: applied that long after the state was read, over [t_k + latency,
  t_(k+1) + latency] (``command_sync: immediate``, the driver's default: the command goes out once the solve is
  done; ``delay_steps`` 0 with ``delay_fraction`` = latency / dt compensates it; 0: at once, an ideal link);
- ``"solve"``: after the measured solve time (capped at dt).

Until the first command takes effect the plant stays in its initial mode (the simulated arm starts in STANDBY,
holding), as the arm does before the driver's first command.

``ClosedLoopResult.u`` row k is the torque computed from the state at t_k (after the driver's mA conversion),
whenever it takes effect. It runs as fast as the solver allows, far faster than real time.

``run_closed_loop`` returns a ``ClosedLoopResult``: the trajectory (t, q, q̇, u, r, solve times, evaluations,
fallbacks, adaptation gains) and the step metrics per joint (``metrics.step_metrics``).
``mujoco_plant(payload, start)`` builds the MuJoCo arm at rest at a start pose (the demo's and tests' plant).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from reach_nnmpc.arm import CONTROLLED_JOINTS, JointSpec, joint_by_name
from reach_nnmpc.driver.protocol import Mode
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.controller import NNMPC
from reach_nnmpc.mpc.metrics import StepMetrics, percentiles, step_metrics
from reach_nnmpc.mpc.pid import JointPID
from reach_nnmpc.sim.plant import Plant

FloatArray = npt.NDArray[np.float64]


@dataclass
class StepInfo:
    solve_ms: float = 0.0
    nfev: int = 0
    cost: float = float("nan")
    max_violation: float = 0.0
    fallback: str | None = None
    gain: FloatArray | None = None


class Policy(Protocol):
    name: str

    def reset(self) -> None: ...

    def __call__(self, t: float, q: FloatArray, dq: FloatArray, r: FloatArray) -> tuple[FloatArray, StepInfo]: ...


class MPCPolicy:
    """The NNMPC as a closed-loop policy; with the configuration's ``reference_shaping`` the constant reference is
    shaped as nnmpc_node shapes it (``mpc/reference_shaping.py``)."""

    def __init__(self, controller: NNMPC, name: str = "nnmpc") -> None:
        self.controller = controller
        self.name = name
        self.shaper = controller.config.step_shaper()

    def reset(self) -> None:
        self.controller.reset()
        if self.shaper is not None:
            self.shaper.reset()

    def __call__(self, t: float, q: FloatArray, dq: FloatArray, r: FloatArray) -> tuple[FloatArray, StepInfo]:
        if self.shaper is not None:
            r_q, r_dq, started = self.shaper.reference_rows(t, q, r)
            res = self.controller.solve(q, dq, r_q, r_dq, now=t, reference_changed=started)
        else:
            res = self.controller.solve(q, dq, r, now=t)
        adaptation = self.controller.adaptation
        gain = adaptation.gain.copy() if adaptation is not None and adaptation.gain.size else None
        return res.u, StepInfo(res.solve_ms, res.nfev, res.cost, res.max_violation, res.fallback, gain)


class PIDPolicy:
    """The baseline PID as a closed-loop policy."""

    def __init__(self, pid: JointPID, dt: float, name: str = "pid") -> None:
        self.pid = pid
        self.dt = dt
        self.name = name

    def reset(self) -> None:
        self.pid.reset()

    def __call__(self, t: float, q: FloatArray, dq: FloatArray, r: FloatArray) -> tuple[FloatArray, StepInfo]:
        start = time.perf_counter()
        u = self.pid.step(q, dq, r, self.dt)
        return u, StepInfo(solve_ms=(time.perf_counter() - start) * 1000.0)


@dataclass
class ClosedLoopResult:
    policy: str
    joints: tuple[str, ...]
    t: FloatArray
    q: FloatArray
    dq: FloatArray
    u: FloatArray
    r: FloatArray
    solve_ms: FloatArray
    nfev: FloatArray
    cost: FloatArray
    fallbacks: list[str | None]
    gain: FloatArray | None
    metrics: StepMetrics
    limit_violation: float
    """max over the run and joints of how far the plant's q went outside [q_min, q_max] [rad] (0 = none)."""
    wall_s: float
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def fallback_count(self) -> int:
        return sum(1 for f in self.fallbacks if f is not None)

    def summary(self) -> dict[str, Any]:
        """The demo's JSON keys plus a few more."""
        solve = percentiles(self.solve_ms)
        out: dict[str, Any] = {"policy": self.policy, "joints": list(self.joints)}
        out.update(self.metrics.as_json())
        out.update({
            "solve_ms_p50": solve["p50"], "solve_ms_p95": solve["p95"], "solve_ms_p99": solve["p99"],
            "solve_ms_max": solve["max"], "nfev_p50": float(np.median(self.nfev)) if self.nfev.size else 0.0,
            "fallbacks": self.fallback_count, "limit_violation": self.limit_violation,
            "duration_s": float(self.t[-1] - self.t[0]) if self.t.size else 0.0, "wall_s": self.wall_s,
        })
        return out


def _specs(joints: Sequence[str]) -> list[JointSpec]:
    return [joint_by_name(name) for name in joints]


def read_state(plant: Plant, specs: Sequence[JointSpec]) -> tuple[FloatArray, FloatArray]:
    readings = [plant.read(spec.device_id) for spec in specs]
    return (np.array([r.position for r in readings], dtype=np.float64),
            np.array([r.velocity for r in readings], dtype=np.float64))


def apply_torque(plant: Plant, specs: Sequence[JointSpec], u: npt.ArrayLike) -> FloatArray:
    """Send CURRENT setpoints for torques u [N·m] as the driver does; returns the torque actually applied."""
    applied = np.zeros(len(specs))
    for j, (spec, tau) in enumerate(zip(specs, np.asarray(u, dtype=np.float64).reshape(-1), strict=True)):
        current = spec.command_current_ma(float(tau))
        plant.set_setpoint(spec.device_id, Mode.CURRENT, current)
        applied[j] = spec.current_ma_to_torque(current)
    return applied


def loop_latency(config: MPCConfig, dt: float | None = None) -> float | str:
    """The tier-2 loop's ``latency`` for the driver mode that ``config`` compensates: ``"period"`` for
    ``delay_steps`` 1 (``command_sync: cycle``), ``delay_fraction``·dt for 0 (``immediate``); dt the loop's period
    (default: the configuration's)."""
    if config.delay_steps == 1:
        return "period"
    if config.delay_steps == 0:
        return config.delay_fraction * (config.dt if dt is None else dt)
    raise ValueError(f"the tier-2 loop models a command delay of 0 or 1 period, got delay_steps {config.delay_steps}")


def run_closed_loop(plant: Plant, policy: Policy, reference: npt.ArrayLike, duration: float, dt: float = 0.05,
                    joints: Sequence[str] = CONTROLLED_JOINTS, latency: float | str | None = None,
                    reset_policy: bool = True) -> ClosedLoopResult:
    """Step ``policy`` against ``plant`` for ``duration`` s towards the constant ``reference`` (n,) [rad]."""
    if latency is None:
        # an NNMPC policy runs in the mode its configuration compensates; any other policy (the PID) in the
        # package default's mode, the driver's default
        controller = getattr(policy, "controller", None)
        latency = loop_latency(controller.config if isinstance(controller, NNMPC) else MPCConfig(), dt)
    specs = _specs(joints)
    n = len(specs)
    r = np.asarray(reference, dtype=np.float64).reshape(n)
    if not (np.isfinite(duration) and duration > 0 and np.isfinite(dt) and dt > 0):
        raise ValueError("duration and dt must be positive")
    if isinstance(latency, str) and latency not in ("solve", "period"):
        raise ValueError(f"latency must be a number of seconds, 'period' or 'solve', got {latency!r}")
    one_period = latency == "period"
    if reset_policy:
        policy.reset()
    pending: FloatArray | None = None
    steps = round(duration / dt)
    t0 = plant.time
    ts, qs, dqs, us, solve, nfev, cost, falls, gains = [], [], [], [], [], [], [], [], []
    q_min = np.array([s.position_min for s in specs])
    q_max = np.array([s.position_max for s in specs])
    violation = 0.0
    wall = time.perf_counter()
    for _ in range(steps + 1):
        q, dq = read_state(plant, specs)
        t = plant.time - t0
        violation = max(violation, float(np.max(np.maximum(q_min - q, 0.0))),
                        float(np.max(np.maximum(q - q_max, 0.0))))
        u, info = policy(t, q, dq, r)
        ts.append(t)
        qs.append(q)
        dqs.append(dq)
        solve.append(info.solve_ms)
        nfev.append(info.nfev)
        cost.append(info.cost)
        falls.append(info.fallback)
        if info.gain is not None:
            gains.append(info.gain)
        if one_period:
            if pending is not None:  # the previous period's command starts now, at t_k
                apply_torque(plant, specs, pending)
            pending = np.asarray(u, dtype=np.float64).copy()
            us.append(np.array([spec.applied_torque(float(tau)) for spec, tau in zip(specs, pending, strict=True)]))
            plant.advance(dt)
            continue
        delay = min(dt, info.solve_ms / 1000.0) if latency == "solve" else float(latency)
        delay = min(max(delay, 0.0), dt)
        if delay > 0:
            plant.advance(delay)
        applied = apply_torque(plant, specs, u)
        us.append(applied)
        plant.advance(dt - delay)
    t_arr = np.asarray(ts)
    q_arr = np.asarray(qs)
    metrics = step_metrics(t_arr, q_arr, r)
    return ClosedLoopResult(
        policy=policy.name, joints=tuple(joints), t=t_arr, q=q_arr, dq=np.asarray(dqs), u=np.asarray(us), r=r,
        solve_ms=np.asarray(solve), nfev=np.asarray(nfev, dtype=np.float64), cost=np.asarray(cost),
        fallbacks=falls, gain=np.asarray(gains) if gains else None, metrics=metrics, limit_violation=violation,
        wall_s=time.perf_counter() - wall)


def mujoco_plant(payload: str | None = None, start: Sequence[float] | None = None, seed: int = 0,
                 randomise: int | None = None, mount: str | None = None) -> Plant:
    """The MuJoCo arm (``reach_nnmpc.sim.mujoco_arm.MujocoArm``) carrying ``payload`` (``none``/``wrench``/
    ``weights``/YAML), at rest at ``start`` (E, D, C, B in rad). ``seed`` seeds the sensor noise; ``randomise``
    (a seed) draws the uncertain parameters (``ArmParams.randomised``) instead of the nominal ones."""
    from reach_nnmpc.sim.mujoco_arm import MujocoArm
    from reach_nnmpc.sim.params import ArmParams

    params = ArmParams.nominal() if randomise is None else ArmParams.randomised(randomise)
    arm = MujocoArm(params, None if payload in (None, "", "none") else payload, seed=seed,
                    mount=mount)  # type: ignore[arg-type]
    if start is not None:
        arm.set_joint_positions(np.asarray(start, dtype=np.float64))
    return arm


def unloaded_gravity(mount: str | None = None) -> Callable[[FloatArray], FloatArray]:
    """q → the unloaded arm's static holding torque (gravity − buoyancy) [N·m], for the gravity-compensated PID.
    It knows nothing of the payload, like the MPC."""
    from reach_nnmpc.sim.mujoco_arm import MujocoArm

    arm = MujocoArm(None, None, mount=mount)  # type: ignore[arg-type]

    def gravity(q: FloatArray) -> FloatArray:
        return np.asarray(arm.holding_torque(q), dtype=np.float64)

    return gravity
