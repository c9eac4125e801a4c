"""Transition datasets for the delta-state MLP: (x_t, u_t) → x_{t+1} − x_t at the control period, from bags.

From a bag (``TransitionDataset.from_bags``):
- states: ``/joint_states`` (``sensor_msgs/JointState``); x = [q, q̇] of the controlled joints picked **by name**
  (default ``axis_e, axis_d, axis_c, axis_b``; other joints such as the jaws are ignored);
- commands: ``/driver_node/applied_effort`` (what the arm got, preferred) else ``/effort_controller/commands``
  (``std_msgs/Float64MultiArray``, one N·m value per controlled joint, in the same order);
- pairing: consecutive states k, k+1 form a sample when t_{k+1} − t_k = dt ± ``tolerance``; the sample's command is
  the sample-and-hold of the command stream (see ``hold``); samples without a command, or with one older than
  ``max_command_age`` (the driver was not in current mode), are dropped;
- a gap (t_{k+1} − t_k > dt + tolerance) up to ``max_gap`` splits the data into segments; a larger gap rejects the
  bag (``DatasetError``), so does a usable fraction (samples / control periods spanned) below
  ``min_usable_fraction``, a missing topic, other joint names, no velocities, or a command of the wrong length.

Times are the bag's log times (one clock for both streams; in a bag from the logger they are receive times).

``split`` makes the train / validation split by contiguous time blocks per source, with a guard gap dropped from
the training side of every block boundary, so no training sample lies within ``guard`` periods of a validation
sample (neighbouring samples share states and would leak).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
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
from reach_nnmpc.model.modelfile import fingerprint_arrays

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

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


@dataclass
class TransitionDataset:
    """S samples: x (S, 2n) = [q, q̇], u (S, n), target (S, 2n) = x_next − x, at times t (S,) [s].

    ``segment`` (S,) numbers the contiguous runs (globally unique across sources); ``position`` (S,) is the index
    within its segment, so samples i, j are consecutive iff same segment and position[j] = position[i] + 1.
    ``source`` (S,) indexes ``sources`` (bag paths or "arrays").
    """

    t: FloatArray
    x: FloatArray
    u: FloatArray
    target: FloatArray
    segment: IntArray
    position: IntArray
    source: IntArray
    joint_names: tuple[str, ...] = CONTROLLED_JOINTS
    dt: float = DEFAULT_DT
    sources: tuple[str, ...] = ()
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        s, n = len(self.t), len(self.joint_names)
        shapes = {"x": (s, 2 * n), "u": (s, n), "target": (s, 2 * n), "segment": (s,), "position": (s,),
                  "source": (s,)}
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                raise DatasetError(f"{name}: shape {getattr(self, name).shape}, expected {shape}")

    # --- views -------------------------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.t)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def inputs(self) -> FloatArray:
        """[q, q̇, u] (S, 3n): the network input."""
        return np.concatenate([self.x, self.u], axis=1)

    @property
    def x_next(self) -> FloatArray:
        return self.x + self.target

    def fingerprint(self) -> str:
        """sha256 of the dataset arrays (t, x, u, target, segment layout)."""
        return fingerprint_arrays([self.t, self.x, self.u, self.target, self.segment, self.position])

    def subset(self, index: npt.ArrayLike) -> TransitionDataset:
        idx = np.asarray(index)
        return TransitionDataset(self.t[idx], self.x[idx], self.u[idx], self.target[idx], self.segment[idx],
                                 self.position[idx], self.source[idx], self.joint_names, self.dt, self.sources,
                                 dict(self.info))

    def window_starts(self, horizon: int) -> IntArray:
        """Indices i such that samples i..i+horizon−1 are consecutive (an open-loop rollout of ``horizon``)."""
        s = len(self)
        if horizon < 1 or s < horizon:
            return np.zeros(0, dtype=np.int64)
        ok = np.ones(s - horizon + 1, dtype=bool)
        for k in range(1, horizon):
            ok &= (self.segment[k:s - horizon + 1 + k] == self.segment[:s - horizon + 1]) & (
                self.position[k:s - horizon + 1 + k] == self.position[:s - horizon + 1] + k)
        return np.flatnonzero(ok).astype(np.int64)

    # --- split -------------------------------------------------------------------------------------------------
    def split(self, n_blocks: int = 10, val_every: int = 5, guard: int = 10) -> tuple[IntArray, IntArray]:
        """(train_idx, val_idx): per source, time-ordered samples cut into ``n_blocks`` contiguous blocks; blocks
        val_every−1, 2·val_every−1, ... validate. Training samples within ``guard`` periods of a validation
        block are dropped."""
        if n_blocks < 2 or not 1 <= val_every <= n_blocks:
            raise ValueError(f"bad split: n_blocks={n_blocks}, val_every={val_every}")
        train: list[IntArray] = []
        val: list[IntArray] = []
        for src in np.unique(self.source):
            idx = np.flatnonzero(self.source == src)
            idx = idx[np.argsort(self.t[idx], kind="stable")]
            blocks = np.array_split(np.arange(len(idx)), n_blocks)
            is_val = np.zeros(len(idx), dtype=bool)
            for b, members in enumerate(blocks):
                if (b + 1) % val_every == 0:
                    is_val[members] = True
            if not is_val.any():
                continue
            t_val = self.t[idx[is_val]]
            t_src = self.t[idx]
            # distance in time from each sample to the nearest validation sample
            pos = np.searchsorted(t_val, t_src)
            left = np.abs(t_src - t_val[np.clip(pos - 1, 0, len(t_val) - 1)])
            right = np.abs(t_val[np.clip(pos, 0, len(t_val) - 1)] - t_src)
            near = np.minimum(left, right) <= (guard + 0.5) * self.dt
            train.append(idx[~is_val & ~near])
            val.append(idx[is_val])
        tr = np.sort(np.concatenate(train)) if train else np.zeros(0, dtype=np.int64)
        va = np.sort(np.concatenate(val)) if val else np.zeros(0, dtype=np.int64)
        return tr.astype(np.int64), va.astype(np.int64)

    # --- construction ------------------------------------------------------------------------------------------
    @classmethod
    def from_arrays(
        cls,
        t: npt.ArrayLike,
        q: npt.ArrayLike,
        dq: npt.ArrayLike,
        u: npt.ArrayLike,
        *,
        joint_names: Sequence[str] = CONTROLLED_JOINTS,
        options: DatasetOptions | None = None,
        source: str = "arrays",
    ) -> TransitionDataset:
        """States (t (M,), q (M, n), dq (M, n)) and u (M, n) = the command applied from t_k to t_{k+1}.

        Consecutive states dt ± tolerance apart form a sample; gaps split segments (rows of u with NaN are
        dropped: no command). Raises ``DatasetError`` like ``from_bags``.
        """
        opts = options or DatasetOptions()
        names = tuple(joint_names)
        n = len(names)
        t_a = np.asarray(t, dtype=np.float64).reshape(-1)
        arrays = {}
        for name, a in (("q", q), ("dq", dq), ("u", u)):
            arr = np.asarray(a, dtype=np.float64)
            if arr.ndim != 2 or arr.shape != (len(t_a), n):
                raise DatasetError(f"{source}: {name} has shape {arr.shape}, expected ({len(t_a)}, {n})")
            arrays[name] = arr
        return _build(t_a, arrays["q"], arrays["dq"], arrays["u"], names, opts, source, source_index=0,
                      segment_base=0)

    @classmethod
    def from_bags(
        cls,
        paths: Iterable[str | os.PathLike[str]],
        *,
        joint_names: Sequence[str] = CONTROLLED_JOINTS,
        options: DatasetOptions | None = None,
        command_topic: str | None = None,
        joint_states_topic: str = JOINT_STATES_TOPIC,
    ) -> TransitionDataset:
        """All bags as one dataset (each its own source). Raises ``DatasetError`` naming the bag and the reason."""
        opts = options or DatasetOptions()
        parts: list[TransitionDataset] = []
        seg_base = 0
        for i, p in enumerate(paths):
            t, q, dq, u = read_bag(p, joint_names=joint_names, options=opts, command_topic=command_topic,
                                   joint_states_topic=joint_states_topic)
            part = _build(t, q, dq, u, tuple(joint_names), opts, str(p), source_index=i, segment_base=seg_base)
            seg_base = int(part.segment.max()) + 1 if len(part) else seg_base
            parts.append(part)
        if not parts:
            raise DatasetError("no bags given")
        return concatenate(parts)


def concatenate(parts: Sequence[TransitionDataset]) -> TransitionDataset:
    """One dataset of several (sources renumbered, segments kept apart)."""
    if not parts:
        raise DatasetError("nothing to concatenate")
    names, dt = parts[0].joint_names, parts[0].dt
    sources: list[str] = []
    src_arrays, seg_arrays = [], []
    seg_base = 0
    for part in parts:
        if part.joint_names != names or abs(part.dt - dt) > 1e-12:
            raise DatasetError(f"cannot combine datasets with joints {part.joint_names} / dt {part.dt} and "
                               f"{names} / {dt}")
        src_arrays.append(part.source + len(sources))
        sources.extend(part.sources)
        seg = part.segment - (part.segment.min() if len(part) else 0) + seg_base
        seg_arrays.append(seg)
        seg_base = int(seg.max()) + 1 if len(part) else seg_base
    info = {"parts": [p.info for p in parts]}
    return TransitionDataset(
        np.concatenate([p.t for p in parts]), np.concatenate([p.x for p in parts]),
        np.concatenate([p.u for p in parts]), np.concatenate([p.target for p in parts]),
        np.concatenate(seg_arrays).astype(np.int64), np.concatenate([p.position for p in parts]).astype(np.int64),
        np.concatenate(src_arrays).astype(np.int64), names, dt, tuple(sources), info)


def _build(t: FloatArray, q: FloatArray, dq: FloatArray, u: FloatArray, names: tuple[str, ...],
           opts: DatasetOptions, source: str, *, source_index: int, segment_base: int) -> TransitionDataset:
    if len(t) < 2:
        raise DatasetError(f"{source}: {len(t)} joint states, need at least 2")
    order = np.argsort(t, kind="stable")
    t, q, dq, u = t[order], q[order], dq[order], u[order]
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
        raise DatasetError(f"{source}: non-finite joint states or times")
    step = np.diff(t)
    biggest = int(np.argmax(step))
    if step[biggest] > opts.max_gap:
        raise DatasetError(f"{source}: gap of {step[biggest]:.3f} s in the joint states at t = "
                           f"{t[biggest] - t[0]:.2f} s into the recording (more than max_gap = {opts.max_gap} s)")
    pair_ok = np.abs(step - opts.dt) <= opts.tolerance
    pair_ok &= np.all(np.isfinite(u[:-1]), axis=1)
    x = np.concatenate([q, dq], axis=1)
    idx = np.flatnonzero(pair_ok)
    # segments: runs of consecutive usable pairs
    new_seg = np.ones(len(idx), dtype=bool)
    if len(idx) > 1:
        new_seg[1:] = np.diff(idx) != 1
    seg_local = np.cumsum(new_seg) - 1
    starts = np.flatnonzero(new_seg)
    position = np.arange(len(idx)) - starts[seg_local] if len(idx) else np.zeros(0, dtype=np.int64)
    periods = max(1.0, (t[-1] - t[0]) / opts.dt)
    usable = len(idx) / periods
    if usable < opts.min_usable_fraction:
        raise DatasetError(f"{source}: only {100 * usable:.0f}% of the recording gives usable pairs "
                           f"({len(idx)} of ~{periods:.0f} control periods; need "
                           f"{100 * opts.min_usable_fraction:.0f}%): irregular state timing (dt {opts.dt} ± "
                           f"{opts.tolerance} s), gaps or missing commands")
    info = {"source": source, "states": len(t), "samples": len(idx), "segments": len(starts),
            "usable_fraction": float(usable), "duration_s": float(t[-1] - t[0]),
            "median_state_dt": float(np.median(step))}
    return TransitionDataset(
        t=t[idx].copy(), x=x[idx].copy(), u=u[idx].copy(), target=(x[idx + 1] - x[idx]).copy(),
        segment=(seg_local + segment_base).astype(np.int64), position=position.astype(np.int64),
        source=np.full(len(idx), source_index, dtype=np.int64), joint_names=names, dt=opts.dt,
        sources=(source,), info=info)


# --- bags -------------------------------------------------------------------------------------------------------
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
