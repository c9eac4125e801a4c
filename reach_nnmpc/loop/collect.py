"""Data collection: random, safe excitation of the arm recorded into a bag for training the model (no ROS nodes).

``collect(CollectOptions(duration=S, out=DIR, payload=..., seed=..., port=..., rate=20))``; the CLI
``reach-nnmpc collect`` (:mod:`reach_nnmpc.commands.collect`) is this with its arguments.

* Default (no ``port``): **lockstep, in process**. A :class:`~reach_nnmpc.sim.mujoco_arm.MujocoArm` with
  parameters randomised from ``seed`` (``nominal`` for the reference set) is stepped at dt = 1/rate with the
  command held over the period, exactly as the driver would do it: read every device (position, velocity, current),
  compute the excitation from the measured state, convert N·m → mA with ``JointSpec.command_current_ma``
  (``reach_nnmpc.arm``: clamped, float32 as on the wire), send CURRENT setpoints, advance. Stamps are simulated
  time from a fixed epoch, so the bag is deterministic for a seed.
* Payload, mount and vehicle motion (:mod:`reach_nnmpc.sim.scenario`): ``payload="random"`` draws one of the
  benchmark's classes (none, wrench, weights, a random rigid body) from ``seed``, ``"random-body"`` a random rigid
  body; ``mount="random"`` draws the mount; ``base_motion`` moves the vehicle. What was drawn goes into
  ``collect_summary.json`` (``payload_class``, ``payload_spec``, ``mount``, ``base_motion``), which ``eval`` reads
  to report per payload class.
* The excitation (:mod:`reach_nnmpc.sim.excitation`) rides on the nominal unloaded static torque g(q) − b(q) of the
  (drawn) mount, the knowledge a controller has; the payload stays unknown to it.
* ``port``: the same excitation drives a real or emulated arm through
  :class:`~reach_nnmpc.driver.client.ArmClient` in real time (stamps = wall clock); the arm is put back into the
  driver's safe hold (VELOCITY 0) at the end or on Ctrl-C.

``DIR`` becomes a rosbag2 bag directory (``metadata.yaml`` + MCAP, via :mod:`reach_nnmpc.recording.writer`) with
``/joint_states`` (all five joints: rad, jaws m; effort N·m from the measured current), ``/effort_controller/commands``
(the requested N·m) and ``/driver_node/applied_effort`` (the N·m actually sent after clamping). After the bag is
closed, ``collect_summary.json`` (speed-up, per-joint coverage of the range, limit violations) and
``collect_plot.png`` (q, q̇, u per joint) are written next to it; bag readers ignore them.
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from reach_nnmpc.arm import ALPHA5_JOINTS, CONTROLLED_JOINTS, JointSpec, joint_by_name
from reach_nnmpc.driver.protocol import Mode
from reach_nnmpc.interfaces import APPLIED_EFFORT_TOPIC, EFFORT_COMMANDS_TOPIC, JOINT_STATES_TOPIC

EPOCH_NS = 1_700_000_000 * 1_000_000_000  # fixed start of simulated time (2023-11-14T22:13:20Z): deterministic bags
SUMMARY_FILE = "collect_summary.json"
PLOT_FILE = "collect_plot.png"
COVERAGE_BINS = 100  # coverage = share of 1%-of-range bins visited


@dataclass(frozen=True)
class CollectOptions:
    """What to collect (the CLI's arguments)."""

    duration: float  # seconds to record
    out: Path  # bag directory to create (must not exist or be empty)
    payload: str = "none"  # none, wrench, weights, a payload YAML, random or random-body (simulation only)
    seed: int = 0  # seed of the excitation and of the randomised physics
    port: str | None = None  # drive this serial port (real or emulated arm) in real time; None: lockstep simulation
    rate: float = 20.0  # control rate [Hz]
    nominal: bool = False  # simulate the nominal parameters, not randomised ones
    mount: Literal["upright", "inverted", "random"] = "upright"  # the simulated mount
    base_motion: str = "none"  # simulated vehicle motion (sim/base_motion.parse_base_motion)
    progress: bool = True  # a progress bar on stderr
    plot: bool = True  # write collect_plot.png


# --- recording ----------------------------------------------------------------------------------------------------
class _Recorder:
    """The three topics, serialized with rclpy (no init needed) into a BagWriter."""

    def __init__(self, directory: Path) -> None:
        from rclpy.serialization import serialize_message
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from reach_nnmpc.recording.writer import BagWriter, qos_profiles_yaml

        self._serialize = serialize_message
        self._joint_state = JointState
        self._array = Float64MultiArray
        self.bag = BagWriter(directory)
        reliable = qos_profiles_yaml([{"reliability": "reliable", "depth": 10}])
        self.bag.add_topic(JOINT_STATES_TOPIC, "sensor_msgs/msg/JointState", reliable)
        self.bag.add_topic(EFFORT_COMMANDS_TOPIC, "std_msgs/msg/Float64MultiArray", reliable)
        self.bag.add_topic(APPLIED_EFFORT_TOPIC, "std_msgs/msg/Float64MultiArray", reliable)

    def joint_state(self, stamp_ns: int, names: Sequence[str], position: Sequence[float],
                    velocity: Sequence[float], effort: Sequence[float]) -> None:
        msg = self._joint_state()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        msg.name = list(names)
        msg.position = [float(v) for v in position]
        msg.velocity = [float(v) for v in velocity]
        msg.effort = [float(v) for v in effort]
        self.bag.write(JOINT_STATES_TOPIC, self._serialize(msg), stamp_ns)

    def commands(self, stamp_ns: int, requested: Sequence[float] | np.ndarray, applied: Sequence[float]) -> None:
        for topic, values in ((EFFORT_COMMANDS_TOPIC, requested), (APPLIED_EFFORT_TOPIC, applied)):
            msg = self._array()
            msg.data = [float(v) for v in values]
            self.bag.write(topic, self._serialize(msg), stamp_ns)

    def close(self) -> None:
        self.bag.close()


@dataclass
class _Trace:
    """What the summary and the plot need, one row per control period."""

    t: list[float] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)  # measured
    dq: list[np.ndarray] = field(default_factory=list)
    u: list[np.ndarray] = field(default_factory=list)  # applied N·m
    q_true: list[np.ndarray] = field(default_factory=list)  # lockstep only
    guard: list[np.ndarray] = field(default_factory=list)
    missed: int = 0  # port mode: periods without a complete state


def _specs() -> list[JointSpec]:
    return [joint_by_name(name) for name in CONTROLLED_JOINTS]


def _nominal_gravity(mount: str) -> Any:
    """q → the nominal, unloaded arm's static torque g(q) − b(q) [N·m] (the excitation's feed-forward)."""
    from reach_nnmpc.sim.mujoco_arm import MujocoArm
    from reach_nnmpc.sim.params import ArmParams

    model = MujocoArm(ArmParams.nominal(), None, mount="inverted" if mount == "inverted" else "upright")
    return model.holding_torque


def _progress(total: int, disable: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="period", disable=disable, mininterval=0.5, file=sys.stderr,
                desc="collect", dynamic_ncols=True)


# --- lockstep -------------------------------------------------------------------------------------------------------
def collect_lockstep(options: CollectOptions, recorder: _Recorder, trace: _Trace) -> dict[str, Any]:
    from reach_nnmpc.sim.excitation import RandomExcitation
    from reach_nnmpc.sim.mujoco_arm import CONTROLLED_DEVICE_IDS, MujocoArm
    from reach_nnmpc.sim.params import ArmParams
    from reach_nnmpc.sim.scenario import resolve_scenario

    scenario = resolve_scenario(options.payload, options.mount, options.base_motion, options.seed)
    params = ArmParams.nominal() if options.nominal else ArmParams.randomised(options.seed)
    arm = MujocoArm(params=params, payload=scenario.payload, seed=options.seed, mount=scenario.mount,
                    base_motion=scenario.base_motion)
    dt = 1.0 / options.rate
    excitation = RandomExcitation(options.seed, dt=dt, gravity=_nominal_gravity(scenario.mount))
    specs = _specs()
    all_specs = list(ALPHA5_JOINTS)
    names = [j.name for j in all_specs]
    periods = round(options.duration * options.rate)
    start_time = arm.time
    with _progress(periods, not options.progress) as bar:
        for k in range(periods):
            t = start_time + k * dt
            stamp = EPOCH_NS + round((t - start_time) * 1e9)
            readings = [arm.read(j.device_id) for j in all_specs]
            position = [r.position / 1000.0 if j.prismatic else r.position for j, r in zip(all_specs, readings,
                                                                                              strict=True)]
            velocity = [r.velocity / 1000.0 if j.prismatic else r.velocity for j, r in zip(all_specs, readings,
                                                                                              strict=True)]
            effort = [j.current_ma_to_torque(r.current_ma) for j, r in zip(all_specs, readings, strict=True)]
            recorder.joint_state(stamp, names, position, velocity, effort)
            q, dq = np.array(position[:4]), np.array(velocity[:4])
            requested = excitation.command(t - start_time, q, dq)
            currents = [s.command_current_ma(float(u)) for s, u in zip(specs, requested, strict=True)]
            for dev, current in zip(CONTROLLED_DEVICE_IDS, currents, strict=True):
                arm.set_setpoint(dev, Mode.CURRENT, current)
            applied = [s.current_ma_to_torque(c) for s, c in zip(specs, currents, strict=True)]
            recorder.commands(stamp, requested, applied)
            trace.t.append(t - start_time)
            trace.q.append(q)
            trace.dq.append(dq)
            trace.u.append(np.array(applied))
            trace.q_true.append(arm.joint_positions())
            trace.guard.append(excitation.guard_active.copy())
            arm.advance(dt)
            bar.update(1)
    return {
        "mode": "lockstep",
        "params": "nominal" if options.nominal else f"randomised(seed={options.seed})",
        "payload": options.payload,
        **scenario.as_dict(),
        "physics_timestep_s": arm.timestep,
    }


# --- real time over a port ------------------------------------------------------------------------------------------
MAX_MISSED_PERIODS = 5
"""Periods without a fresh state after which ``collect --port`` holds the arm until the state is fresh again."""


def collect_port(options: CollectOptions, recorder: _Recorder, trace: _Trace) -> dict[str, Any]:
    from reach_nnmpc.driver.client import ArmClient
    from reach_nnmpc.driver.link import SerialLink
    from reach_nnmpc.sim.excitation import RandomExcitation

    dt = 1.0 / options.rate
    excitation = RandomExcitation(options.seed, dt=dt, gravity=_nominal_gravity(options.mount))
    specs = _specs()
    if options.port is None:
        raise ValueError("collect_port needs a port")
    link = SerialLink(options.port)
    link.open()
    client = ArmClient(link)
    periods = round(options.duration * options.rate)
    index = [client.names.index(name) for name in CONTROLLED_JOINTS]
    start = time.monotonic()
    missed_in_a_row = 0
    holding = False
    try:
        with _progress(periods, not options.progress) as bar:
            for k in range(periods):
                state = client.poll_state(timeout=min(0.04, 0.8 * dt))
                if state is None or not all(state.fresh[i] for i in index):
                    # Never act on a stale state. One miss keeps the last command (a period is short); a run of
                    # misses holds the arm, as driver_node's watchdog does: the joint-limit guard is blind then.
                    trace.missed += 1
                    missed_in_a_row += 1
                    if missed_in_a_row >= MAX_MISSED_PERIODS and not holding:
                        with contextlib.suppress(OSError):
                            client.hold_position()
                        holding = True
                else:
                    missed_in_a_row = 0
                    holding = False
                    stamp = int(state.stamp * 1e9)
                    recorder.joint_state(stamp, state.names, state.position, state.velocity, state.effort)
                    q = np.array([state.position[i] for i in index])
                    dq = np.array([state.velocity[i] for i in index])
                    t = time.monotonic() - start
                    requested = excitation.command(t, q, dq)
                    currents = client.send_torques(CONTROLLED_JOINTS, [float(u) for u in requested])
                    applied = [s.current_ma_to_torque(c) for s, c in zip(specs, currents, strict=True)]
                    recorder.commands(time.time_ns(), requested, applied)
                    trace.t.append(t)
                    trace.q.append(q)
                    trace.dq.append(dq)
                    trace.u.append(np.array(applied))
                    trace.guard.append(excitation.guard_active.copy())
                bar.update(1)
                delay = start + (k + 1) * dt - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
    finally:
        try:
            client.hold_position()  # the driver's safe action
        finally:
            link.close()
    return {"mode": "port", "port": options.port, "missed_periods": trace.missed}


# --- summary and plot -----------------------------------------------------------------------------------------------
def summarize(trace: _Trace, duration: float, wall: float) -> dict[str, Any]:
    """Speed-up, per-joint coverage of the position range and limit violations."""
    q = np.array(trace.q).reshape(-1, 4)
    dq = np.array(trace.dq).reshape(-1, 4)
    u = np.array(trace.u).reshape(-1, 4)
    truth = np.array(trace.q_true).reshape(-1, 4) if trace.q_true else q
    guard = np.array(trace.guard).reshape(-1, 4)
    joints: dict[str, Any] = {}
    total_violations = 0
    for j, spec in enumerate(_specs()):
        lo, hi = spec.position_min, spec.position_max
        bins = np.floor((q[:, j] - lo) / (hi - lo) * COVERAGE_BINS).astype(int)
        visited = np.unique(bins[(bins >= 0) & (bins < COVERAGE_BINS)])
        violations = int(np.count_nonzero((truth[:, j] < lo) | (truth[:, j] > hi) | (q[:, j] < lo) | (q[:, j] > hi)))
        total_violations += violations
        joints[spec.name] = {
            "limits_rad": [lo, hi],
            "visited_rad": [float(q[:, j].min()), float(q[:, j].max())] if len(q) else [math.nan, math.nan],
            "coverage": len(visited) / COVERAGE_BINS,
            "limit_violations": violations,
            "max_abs_velocity": float(np.abs(dq[:, j]).max()) if len(dq) else math.nan,
            "rms_torque_nm": float(np.sqrt(np.mean(u[:, j] ** 2))) if len(u) else math.nan,
            "max_abs_torque_nm": float(np.abs(u[:, j]).max()) if len(u) else math.nan,
            "torque_limit_nm": spec.torque_limit,
            "guard_active_fraction": float(guard[:, j].mean()) if len(guard) else math.nan,
        }
    return {
        "duration_s": duration,
        "samples": len(trace.t),
        "wall_s": wall,
        "speedup": duration / wall if wall > 0 else math.inf,
        "limit_violations": total_violations,
        "joints": joints,
    }


def plot(trace: _Trace, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array(trace.t)
    q, dq, u = (np.array(v).reshape(-1, 4) for v in (trace.q, trace.dq, trace.u))
    fig, axes = plt.subplots(3, 4, figsize=(18, 9), sharex=True, squeeze=False)
    for j, spec in enumerate(_specs()):
        for row, (values, label) in enumerate(((q, "q [rad]"), (dq, "q̇ [rad/s]"), (u, "u [N·m]"))):
            ax = axes[row][j]
            ax.plot(t, values[:, j], lw=0.5)
            ax.grid(True, lw=0.3)
            if row == 0:
                ax.set_title(spec.name)
                for bound in (spec.position_min, spec.position_max):
                    ax.axhline(bound, color="r", lw=0.8, ls="--")
            if row == 2:
                for bound in (-spec.torque_limit, spec.torque_limit):
                    ax.axhline(bound, color="r", lw=0.8, ls="--")
                ax.set_xlabel("t [s]")
            if j == 0:
                ax.set_ylabel(label)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def collect(options: CollectOptions) -> dict[str, Any]:
    """Record ``options.duration`` s of excitation into the bag ``options.out``, then write the summary (returned)
    and the plot beside it. Raises ValueError on bad options before anything is created."""
    if not (options.duration > 0 and math.isfinite(options.duration)):
        raise ValueError("--duration must be a positive number of seconds")
    if not (options.rate > 0 and math.isfinite(options.rate)):
        raise ValueError("--rate must be positive")
    if options.port is None:
        from reach_nnmpc.sim.scenario import resolve_scenario

        resolve_scenario(options.payload, options.mount, options.base_motion, options.seed)  # fail before the bag
    elif options.mount == "random" or options.base_motion.strip().lower() not in ("", "none"):
        raise ValueError("--mount random and --base-motion are for the simulated arm, not --port")
    out = Path(options.out)
    recorder = _Recorder(out)
    trace = _Trace()
    started = time.perf_counter()
    try:
        info = (collect_port(options, recorder, trace) if options.port
                else collect_lockstep(options, recorder, trace))
    finally:
        recorder.close()
    wall = time.perf_counter() - started
    simulated = len(trace.t) / options.rate if options.port is None else options.duration
    summary = {**summarize(trace, simulated, wall), **info, "seed": options.seed, "rate_hz": options.rate,
               "bag": str(out), "message_counts": recorder.bag.message_counts}
    (out / SUMMARY_FILE).write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    if options.plot and trace.t:
        plot(trace, out / PLOT_FILE)
    return summary
