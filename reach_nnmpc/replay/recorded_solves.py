"""The NNMPC's solves as nnmpc_node records them: its configuration (``~/config``) and one record per solve
(``~/status``), read back from a bag.

A solve record holds everything the solve was a function of — the ``ControllerMemory`` it started from, the state
and reference it was given, its clock — and what it produced: the plan, its cost and the command, all at full
precision (JSON; Python's float repr round-trips). With the configuration and the model file the replay poses the
same problem again (``replay/controller.py``).
"""

from __future__ import annotations

import bisect
import json
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from reach_nnmpc.interfaces import CONFIG_TOPIC, EFFORT_COMMANDS_TOPIC, JOINT_STATES_TOPIC, STATUS_TOPIC
from reach_nnmpc.mpc.memory import ControllerMemory
from reach_nnmpc.recording.reader import BagReader
from reach_nnmpc.replay.recorded import RecordedMessage, floats, key_values, read_messages

FloatArray = npt.NDArray[np.float64]

SOLVE_KEYS = ("memory", "inputs", "now", "plan", "cost_exact", "command")
"""The ``~/status`` keys a solve record needs (nnmpc_node ``solve_record`` and ``inputs``)."""


class NotReplayableError(ValueError):
    """The bag lacks what a controller replay needs (recorded by an older nnmpc_node, or not by nnmpc_node)."""


@dataclass(frozen=True)
class RecordedSolve:
    index: int
    t_ns: int
    """The status message's publish time."""
    memory: ControllerMemory
    """The memory the solve started from."""
    q: FloatArray
    dq: FloatArray
    r_q: FloatArray
    r_dq: FloatArray | None
    """The reference as the solve got it: (n,) or one row per period ((1 + d + N) × n, a trajectory)."""
    reference_changed: bool | None
    now: float
    plan: FloatArray
    """The plan (N × n) in command units [N·m]."""
    cost: float
    command: FloatArray
    """The command the solve returned (the status' copy)."""
    fallback: str | None
    status: str
    evals: int
    published: FloatArray | None
    """The /effort_controller/commands message published for this solve (None: not found in the bag)."""


@dataclass(frozen=True)
class RecordedRun:
    controller: str
    config: dict[str, Any]
    """``MPCConfig.as_dict()`` as recorded."""
    model_path: str
    model_sha256: str | None
    adaptation: dict[str, Any] | None
    """The adaptation law's config (None: adaptation off)."""
    solves: list[RecordedSolve]
    joint_positions: set[tuple[float, ...]]
    """Every recorded /joint_states position vector (the controlled joints, in config order)."""


def read_run(bag: str | Path) -> RecordedRun:
    """The recorded configuration and solves of ``bag``; ``NotReplayableError`` when it has none to replay."""
    reader = BagReader(Path(bag))
    msgs = read_messages(reader, (CONFIG_TOPIC, STATUS_TOPIC, EFFORT_COMMANDS_TOPIC, JOINT_STATES_TOPIC))
    if not msgs[CONFIG_TOPIC]:
        raise NotReplayableError(f"{bag}: no {CONFIG_TOPIC}: the controller's configuration is not recorded (a bag "
                                 "from an nnmpc_node before the configuration was recorded cannot be replayed)")
    recorded = json.loads(msgs[CONFIG_TOPIC][0].value.data)
    config = recorded["config"]
    joints = tuple(config["joints"])
    commands = msgs[EFFORT_COMMANDS_TOPIC]
    times = [m.t for m in commands]  # sorted by publish time (read_messages)
    solves: list[RecordedSolve] = []
    for msg in msgs[STATUS_TOPIC]:
        values = key_values(msg.value.values)
        if not all(k in values for k in SOLVE_KEYS):
            continue
        solves.append(_solve(len(solves), msg, values, commands, times))
    if not solves:
        raise NotReplayableError(f"{bag}: no solve records in {STATUS_TOPIC} (keys {', '.join(SOLVE_KEYS)})")
    positions: set[tuple[float, ...]] = set()
    for msg in msgs[JOINT_STATES_TOPIC]:
        index = {name: i for i, name in enumerate(msg.value.name)}
        if all(j in index for j in joints):
            positions.add(tuple(float(msg.value.position[index[j]]) for j in joints))
    return RecordedRun(str(recorded.get("controller", "nnmpc")), config, str(recorded.get("model_path", "")),
                       recorded.get("model_sha256"), recorded.get("adaptation"), solves, positions)


OFF_WHEN_MISSING: tuple[str, ...] = ("disturbance_damping_process_std", "disturbance_damping_initial_std",
                                     "disturbance_damping_limit")
"""Per-joint config fields added after recordings exist whose all-zero value is the code before them (the damping
estimate): a recording without them is replayed with them off, not with today's defaults."""

AS_RECORDED_WHEN_MISSING: dict[str, Any] = {"delay_steps": 1, "delay_fraction": 0.0}
"""Config fields whose default changed after recordings exist (the command mode, docs/tuning.md round 10): a
recording without them ran with these values."""


def config_fields(recorded: dict[str, Any], known: set[str]) -> tuple[dict[str, Any], list[str]]:
    """The recorded config as ``MPCConfig`` keyword arguments (lists back to tuples) and notes on the fields this
    version does not know or the recording lacks."""
    notes: list[str] = []
    unknown = sorted(set(recorded) - known)
    if unknown:
        notes.append(f"recorded config fields this version does not have (ignored): {unknown}")
    from reach_nnmpc.mpc.config import fields_from_json

    kwargs = fields_from_json({k: v for k, v in recorded.items() if k in known})
    # a field added later that the recording lacks: the code that recorded it did without, so the feature is off
    predating = sorted((set(OFF_WHEN_MISSING) & known) - set(recorded))
    n = len(recorded.get("joints", ())) or 4
    for name in predating:
        kwargs[name] = (0.0,) * n
    if predating:
        notes.append(f"config fields added after the recording, off as it ran: {predating}")
    old_defaults = sorted((set(AS_RECORDED_WHEN_MISSING) & known) - set(recorded))
    for name in old_defaults:
        kwargs[name] = AS_RECORDED_WHEN_MISSING[name]
    if old_defaults:
        notes.append(f"config fields the recording lacks, as they were when it ran: {old_defaults}")
    missing = sorted(known - set(recorded) - set(predating) - set(old_defaults))
    if missing:
        notes.append(f"config fields the recording lacks (today's defaults used): {missing}")
    return kwargs, notes


def mpc_config_fields() -> set[str]:
    from reach_nnmpc.mpc.config import MPCConfig

    return {f.name for f in fields(MPCConfig)}


def _solve(index: int, msg: RecordedMessage, values: dict[str, str], commands: list[RecordedMessage],
           times: list[int]) -> RecordedSolve:
    inputs = json.loads(values["inputs"])
    command = np.asarray(json.loads(values["command"]), dtype=np.float64)
    return RecordedSolve(
        index=index, t_ns=msg.t, memory=ControllerMemory.from_dict(json.loads(values["memory"])),
        q=np.asarray(inputs["q"], dtype=np.float64), dq=np.asarray(inputs["dq"], dtype=np.float64),
        r_q=np.asarray(inputs["r_q"], dtype=np.float64),
        r_dq=None if inputs.get("r_dq") is None else np.asarray(inputs["r_dq"], dtype=np.float64),
        reference_changed=inputs.get("reference_changed"),
        now=float(values["now"]), plan=np.asarray(json.loads(values["plan"]), dtype=np.float64),
        cost=float(values["cost_exact"]), command=command, fallback=values.get("fallback") or None,
        status=values.get("status", ""), evals=int(values.get("evals", "0")),
        published=_published(msg.t, command, commands, times))


def _published(t_ns: int, command: FloatArray, commands: list[RecordedMessage], times: list[int],
               ) -> FloatArray | None:
    """The command message published just before this status (the node publishes the command, then the status):
    the nearest within 50 ms, preferring one equal to the status' copy."""
    lo, hi = bisect.bisect_left(times, t_ns - 50_000_000), bisect.bisect_right(times, t_ns + 50_000_000)
    near = commands[lo:hi]
    if not near:
        return None
    for m in near:
        data = np.asarray(floats(m.value.data), dtype=np.float64)
        if data.shape == command.shape and np.array_equal(data, command):
            return data
    nearest = min(near, key=lambda m: abs(m.t - t_ns))
    return np.asarray(floats(nearest.value.data), dtype=np.float64)
