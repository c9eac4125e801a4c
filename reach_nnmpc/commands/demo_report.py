"""Read a demo's bag back and summarise the step response: what the README's main job prints and plots."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from reach_nnmpc.arm import CONTROLLED_JOINTS
from reach_nnmpc.interfaces import APPLIED_EFFORT_TOPIC, JOINT_STATES_TOPIC, STATUS_TOPIC
from reach_nnmpc.mpc.metrics import StepMetrics, settling_band, step_metrics
from reach_nnmpc.recording.reader import BagReader

FloatArray = npt.NDArray[np.float64]


@dataclass
class DemoReport:
    controller: str
    payload: str
    joints: tuple[str, ...]
    target: FloatArray
    t: FloatArray  # s since the first applied command
    q: FloatArray  # (T, 4) rad
    u_t: FloatArray  # times of applied commands [s since the first]
    u: FloatArray  # (K, 4) N·m actually applied
    solve_ms: list[float] = field(default_factory=list)
    fallbacks: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    metrics: StepMetrics = field(init=False)

    def __post_init__(self) -> None:
        self.metrics = step_metrics(self.t, self.q, self.target)

    @property
    def samples(self) -> int:
        return int(self.t.size)

    def summary(self) -> dict[str, Any]:
        solve = np.asarray(self.solve_ms, dtype=float)

        def pct(p: float) -> float | None:
            return float(np.percentile(solve, p)) if solve.size else None

        return {
            "controller": self.controller,
            "payload": self.payload,
            "joints": list(self.joints),
            "target": self.target.tolist(),
            **self.metrics.as_json(),
            "solve_ms_p50": pct(50),
            "solve_ms_p99": pct(99),
            "solve_ms_max": float(solve.max()) if solve.size else None,
            "solves": int(solve.size),
            "fallbacks": self.fallbacks,
            "samples": self.samples,
            "message_counts": self.counts,
        }


def _status_values(status: Any) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def analyse_bag(bag: Path, *, target: Any, duration: float, controller: str, payload: str,
                joints: tuple[str, ...] = CONTROLLED_JOINTS) -> DemoReport:
    """The step response from ``bag``: states from the first applied command for ``duration`` seconds."""
    reader = BagReader(bag)
    states: list[tuple[float, list[float]]] = []
    applied: list[tuple[float, list[float]]] = []
    solve_ms: list[float] = []
    fallbacks = 0
    for message in reader.messages([JOINT_STATES_TOPIC, APPLIED_EFFORT_TOPIC, STATUS_TOPIC]):
        decoded = reader.decode(message)
        t = message.log_time_ns * 1e-9
        if message.topic == JOINT_STATES_TOPIC:
            index = {n: i for i, n in enumerate(decoded.name)}
            states.append((t, [decoded.position[index[n]] for n in joints]))
        elif message.topic == APPLIED_EFFORT_TOPIC:
            applied.append((t, list(decoded.data)))
        else:
            values = _status_values(decoded)
            if "solve_ms" in values:
                solve_ms.append(float(values["solve_ms"]))
            fallbacks = max(fallbacks, int(float(values.get("fallbacks", 0))))
    if not applied:
        raise RuntimeError(f"{bag}: no command was applied to the arm ({APPLIED_EFFORT_TOPIC} is empty)")
    if not states:
        raise RuntimeError(f"{bag}: no joint states were recorded")
    t0 = applied[0][0]
    t_end = t0 + duration
    # The state just before the first command is the step's start.
    state_t = np.array([s[0] for s in states])
    first = max(int(np.searchsorted(state_t, t0)) - 1, 0)
    window = [(t, q) for t, q in states[first:] if t <= t_end]
    u_window = [(t, u) for t, u in applied if t <= t_end]
    return DemoReport(
        controller=controller,
        payload=payload,
        joints=joints,
        target=np.asarray(target, dtype=float),
        t=np.array([t - t0 for t, _ in window]),
        q=np.array([q for _, q in window]),
        u_t=np.array([t - t0 for t, _ in u_window]),
        u=np.array([u for _, u in u_window]),
        solve_ms=solve_ms,
        fallbacks=fallbacks,
        counts=reader.message_counts,
    )


def plot_report(report: DemoReport, path: Path) -> Path:
    """q and r (top row) and the applied torque u (bottom row) per joint."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(report.joints)
    fig, axes = plt.subplots(2, n, figsize=(4 * n, 6), sharex=True, squeeze=False)
    for j, name in enumerate(report.joints):
        ax = axes[0][j]
        ax.plot(report.t, report.q[:, j], label="q")
        ax.axhline(report.target[j], color="k", linestyle="--", linewidth=1, label="r")
        step = report.target[j] - report.q[0, j]
        band = float(settling_band(step))
        ax.axhspan(report.target[j] - band, report.target[j] + band, color="g", alpha=0.15, label="±2 %")
        settle = report.metrics.settling_time_s[j]
        ax.set_title(f"{name}: settle {'never' if settle is None else f'{settle:.2f} s'}")
        ax.set_ylabel("rad")
        ax.legend(loc="lower right", fontsize=7)
        axu = axes[1][j]
        if report.u.size:
            axu.step(report.u_t, report.u[:, j], where="post", color="tab:red")
        axu.set_ylabel("u [N·m]")
        axu.set_xlabel("t [s]")
    fig.suptitle(f"{report.controller} with payload '{report.payload}' (unknown to the controller)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
