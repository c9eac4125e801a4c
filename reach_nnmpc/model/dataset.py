"""Transition datasets for the delta-state MLP: (x_t, u_t) → x_{t+1} − x_t at the control period, from bags.

What is read from a bag (topics, joints by name, the held command) is :mod:`reach_nnmpc.model.bag_arrays`; from its
arrays (``TransitionDataset.from_bags``, or ``from_arrays``):
- pairing: consecutive states k, k+1 form a sample when t_{k+1} − t_k = dt ± ``tolerance``; the sample's command is
  the sample-and-hold of the command stream (see ``hold``); samples without a command, or with one older than
  ``max_command_age`` (the driver was not in current mode), are dropped;
- a gap (t_{k+1} − t_k > dt + tolerance) up to ``max_gap`` splits the data into segments; a larger gap rejects the
  bag (``DatasetError``), so does a usable fraction (samples / control periods spanned) below
  ``min_usable_fraction``, a missing topic, other joint names, no velocities, or a command of the wrong length.

``split`` makes the train / validation split by contiguous time blocks per source, with a guard gap dropped from
the training side of every block boundary, so no training sample lies within ``guard`` periods of a validation
sample (neighbouring samples share states and would leak).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from reach_nnmpc.arm import CONTROLLED_JOINTS
from reach_nnmpc.interfaces import JOINT_STATES_TOPIC
from reach_nnmpc.model.bag_arrays import DEFAULT_DT, DatasetError, DatasetOptions, read_bag
from reach_nnmpc.model.modelfile import fingerprint_arrays

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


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


