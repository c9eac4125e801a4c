"""The states and commands of one bag as arrays, and the rules that pair them (``DatasetOptions``).

From a bag (:func:`read_bag`, used by ``TransitionDataset.from_bags``):
- states: ``/joint_states`` (``sensor_msgs/JointState``); x = [q, q̇] of the controlled joints picked **by name**
  (default ``axis_e, axis_d, axis_c, axis_b``; other joints such as the jaws are ignored);
- commands: ``/driver_node/applied_effort`` (what the arm got, preferred) else ``/effort_controller/commands``
  (``std_msgs/Float64MultiArray``, one N·m value per controlled joint, in the same order), held for each state by
  :func:`hold_commands` (see ``DatasetOptions.hold``); a command older than ``max_command_age`` (the driver was not
  in current mode) counts as none.

Times are the bag's log times (one clock for both streams; in a bag from the logger they are receive times).

Separate from :mod:`reach_nnmpc.model.dataset`, which turns these arrays into training samples (pairing, segments,
the train / validation split): this module is everything that knows about topics and messages.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from reach_nnmpc.arm import CONTROLLED_JOINTS
from reach_nnmpc.interfaces import (
    APPLIED_EFFORT_TOPIC,
    DIAGNOSTICS_TOPIC,
    DRIVER_STATUS_NAME,
    EFFORT_COMMANDS_TOPIC,
    JOINT_STATES_TOPIC,
)

FloatArray = npt.NDArray[np.float64]

COMMAND_TOPICS: tuple[str, ...] = (APPLIED_EFFORT_TOPIC, EFFORT_COMMANDS_TOPIC)  # in order of preference
DEFAULT_DT = 0.05

Hold = Literal["auto", "interval", "state"]


class DatasetError(ValueError):
    """A recording that cannot be turned into training pairs (gap, missing topic, other joints, bad command)."""


@dataclass(frozen=True)
class DatasetOptions:
    """How states and commands are paired (defaults for the 20 Hz driver)."""

    dt: float = DEFAULT_DT
    tolerance: float = 0.2 * DEFAULT_DT  # a pair needs t_{k+1} − t_k within dt ± tolerance
    max_gap: float = 1.0  # a larger hole in /joint_states rejects the bag [s]
    min_usable_fraction: float = 0.5  # samples / control periods spanned by the states
    max_command_age: float = 3 * DEFAULT_DT  # an older command means the arm was not under torque control [s]
    hold: Hold = "auto"
    """Which command a pair (t_k → t_{k+1}) gets: ``"interval"`` = the latest command logged before t_{k+1} (the
    one the driver sent after reading state k: right for ``command_sync: immediate``, which sends on arrival);
    ``"state"`` = the latest command logged at or before t_k (right for ``command_sync: cycle``, where the command
    for the interval t_k → t_{k+1} goes out at the start of cycle k, just before state k is read); ``"auto"`` =
    from the driver's ``command_sync`` in the bag's /diagnostics, ``"interval"`` when the bag has none (collect
    bags stamp state and command alike, so both rules agree there)."""


def read_bag(
    path: str | os.PathLike[str],
    *,
    joint_names: Sequence[str] = CONTROLLED_JOINTS,
    options: DatasetOptions | None = None,
    command_topic: str | None = None,
    joint_states_topic: str = JOINT_STATES_TOPIC,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(t (M,), q (M, n), dq (M, n), u (M, n)) from a bag: states by joint name, u = the held command for the
    interval starting at each state (NaN where there is none or it is stale)."""
    from reach_nnmpc.recording.reader import BagReader

    opts = options or DatasetOptions()
    p = Path(path)
    if not p.exists():
        raise DatasetError(f"bag {p} does not exist")
    try:
        reader = BagReader(p)
        topics = dict(reader.topics)
    except DatasetError:
        raise
    except Exception as exc:  # the reader's own errors: corrupt / not a bag
        raise DatasetError(f"{p}: cannot read the bag ({type(exc).__name__}: {exc})") from exc
    if joint_states_topic not in topics:
        raise DatasetError(f"{p}: no {joint_states_topic} topic (topics: {sorted(topics)})")
    if command_topic is None:
        command_topic = next((c for c in COMMAND_TOPICS if c in topics), None)
        if command_topic is None:
            raise DatasetError(f"{p}: no command topic (need one of {list(COMMAND_TOPICS)}; topics: "
                               f"{sorted(topics)})")
    elif command_topic not in topics:
        raise DatasetError(f"{p}: no {command_topic} topic (topics: {sorted(topics)})")
    names = list(joint_names)
    n = len(names)
    st_t: list[float] = []
    st_q: list[list[float]] = []
    st_dq: list[list[float]] = []
    cmd_t: list[float] = []
    cmd_u: list[list[float]] = []
    index_of: dict[tuple[str, ...], list[int]] = {}
    for msg in reader.messages(topics=[joint_states_topic, command_topic]):
        m: Any = reader.decode(msg)
        t = msg.log_time_ns * 1e-9
        if msg.topic == joint_states_topic:
            msg_names = tuple(m.name)
            sel = index_of.get(msg_names)
            if sel is None:
                missing = [j for j in names if j not in msg_names]
                if missing:
                    raise DatasetError(f"{p}: {joint_states_topic} has joints {list(msg_names)}, missing "
                                       f"{missing} (the model's joints are {names})")
                sel = index_of[msg_names] = [msg_names.index(j) for j in names]
            pos, vel = list(m.position), list(m.velocity)
            if len(pos) != len(msg_names) or len(vel) != len(msg_names):
                raise DatasetError(f"{p}: {joint_states_topic} message with {len(msg_names)} names, "
                                   f"{len(pos)} positions, {len(vel)} velocities (positions and velocities needed)")
            st_t.append(t)
            st_q.append([pos[i] for i in sel])
            st_dq.append([vel[i] for i in sel])
        else:
            data = list(m.data)
            if len(data) != n:
                raise DatasetError(f"{p}: {command_topic} message with {len(data)} values, expected {n} "
                                   f"(one N·m value per joint {names})")
            cmd_t.append(t)
            cmd_u.append(data)
    if len(st_t) < 2:
        raise DatasetError(f"{p}: {len(st_t)} {joint_states_topic} messages, need at least 2")
    if not cmd_t:
        raise DatasetError(f"{p}: no {command_topic} messages")
    ts = np.asarray(st_t)
    order = np.argsort(ts, kind="stable")
    ts = ts[order]
    q = np.asarray(st_q, dtype=np.float64)[order]
    dq = np.asarray(st_dq, dtype=np.float64)[order]
    ct = np.asarray(cmd_t)
    corder = np.argsort(ct, kind="stable")
    ct, cu = ct[corder], np.asarray(cmd_u, dtype=np.float64)[corder]
    if opts.hold == "auto":
        opts = replace(opts, hold="state" if _driver_command_sync(reader, topics) == "cycle" else "interval")
    u = hold_commands(ts, ct, cu, options=opts)
    return ts, q, dq, u


def _driver_command_sync(reader: Any, topics: dict[str, str]) -> str | None:
    """The driver's ``command_sync`` as its /diagnostics recorded it (None: not recorded)."""
    if DIAGNOSTICS_TOPIC not in topics:
        return None
    for msg in reader.messages(topics=[DIAGNOSTICS_TOPIC]):
        for status in reader.decode(msg).status:
            if status.name == DRIVER_STATUS_NAME:
                for kv in status.values:
                    if kv.key == "command_sync":
                        return str(kv.value)
    return None


def hold_commands(t_states: FloatArray, t_cmd: FloatArray, u_cmd: FloatArray,
                  options: DatasetOptions | None = None) -> FloatArray:
    """Sample-and-hold of the command stream for each state k (the interval t_k → t_{k+1}); NaN rows where no
    command is known or the command is older than ``max_command_age`` at the reference instant."""
    opts = options or DatasetOptions()
    m = len(t_states)
    if opts.hold in ("auto", "interval"):  # "auto" with no bag to ask: the documented fallback
        # the latest command before the next state (the last state: dt after it)
        ref = np.empty(m)
        ref[:-1] = t_states[1:]
        ref[-1] = t_states[-1] + opts.dt
        k = np.searchsorted(t_cmd, ref, side="left") - 1
        age_ref = ref - opts.dt
    else:
        ref = t_states
        k = np.searchsorted(t_cmd, ref, side="right") - 1
        age_ref = ref
    u = np.full((m, u_cmd.shape[1]), np.nan)
    have = k >= 0
    kk = np.clip(k, 0, None)
    fresh = have & (age_ref - t_cmd[kk] <= opts.max_command_age)
    fresh &= np.all(np.isfinite(u_cmd[kk]), axis=1)
    u[fresh] = u_cmd[kk[fresh]]
    return u
