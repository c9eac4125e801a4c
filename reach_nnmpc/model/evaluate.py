"""Evaluation of a model on recorded data: one-step and open-loop rollout RMSE per joint, beside two baselines.

- one step: x̂_{k+1} = model.step(x_k, u_k) against the recorded x_{k+1}, over every sample;
- rollout (default 7 steps = the MPC horizon): from each recorded x_k, feed the recorded u_k..u_{k+6} open loop
  and compare x̂_{k+7} with the recorded x_{k+7} (the error at the end of the horizon), over every start k whose
  seven samples are consecutive;
- baselines on the same samples: zero change (x̂ = x_k) and constant velocity (q̂ = q_k + h·dt·q̇_k, q̇̂ = q̇_k).

Keys (lists per joint, rad and rad/s): ``one_step_rmse_q``, ``one_step_rmse_dq``, ``rollout7_rmse_q``,
``rollout7_rmse_dq``, ``samples``, ``rollout_windows``, ``joint_names``, and ``baselines`` {``zero_change``,
``constant_velocity``} with the same RMSE keys.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from reach_nnmpc.model.dataset import TransitionDataset
from reach_nnmpc.model.fast import FastMLP

FloatArray = npt.NDArray[np.float64]
StepFn = Callable[[FloatArray, FloatArray], FloatArray]
HORIZON = 7


def _rmse(err: FloatArray) -> list[float]:
    if len(err) == 0:
        return [float("nan")] * err.shape[-1]
    return [float(v) for v in np.sqrt(np.mean(err * err, axis=0))]


def zero_change_step(x: FloatArray, u: FloatArray) -> FloatArray:
    return x.copy()


def constant_velocity_step_fn(dt: float, n: int) -> StepFn:
    def step(x: FloatArray, u: FloatArray) -> FloatArray:
        out = x.copy()
        out[..., :n] += dt * x[..., n:]
        return out

    return step


def rollout_predictions(step: StepFn, data: TransitionDataset, starts: npt.NDArray[np.int64],
                        horizon: int) -> FloatArray:
    """Predicted states (W, horizon+1, 2n) from each start, fed with the recorded commands."""
    x = data.x[starts].copy()
    out = np.empty((len(starts), horizon + 1, data.x.shape[1]))
    out[:, 0] = x
    for k in range(horizon):
        x = step(x, data.u[starts + k])
        out[:, k + 1] = x
    return out


def _scores(step: StepFn, data: TransitionDataset, starts: npt.NDArray[np.int64], horizon: int) -> dict[str, Any]:
    n = data.n_joints
    one = step(data.x, data.u) - data.x_next
    res: dict[str, Any] = {"one_step_rmse_q": _rmse(one[:, :n]), "one_step_rmse_dq": _rmse(one[:, n:])}
    if len(starts):
        pred = rollout_predictions(step, data, starts, horizon)[:, -1]
        truth = data.x_next[starts + horizon - 1]
        err = pred - truth
    else:
        err = np.zeros((0, 2 * n))
    res[f"rollout{horizon}_rmse_q"] = _rmse(err[:, :n])
    res[f"rollout{horizon}_rmse_dq"] = _rmse(err[:, n:])
    return res


def evaluate(model: FastMLP, data: TransitionDataset, horizon: int = HORIZON) -> dict[str, Any]:
    """The report dict (see the module docstring)."""
    if tuple(model.joint_names) != data.joint_names:
        raise ValueError(f"model joints {list(model.joint_names)} differ from the data's {list(data.joint_names)}")
    if abs(model.dt - data.dt) > 1e-9:
        raise ValueError(f"model dt {model.dt} differs from the data's {data.dt}")
    starts = data.window_starts(horizon)
    report: dict[str, Any] = {"joint_names": list(data.joint_names), "dt": data.dt, "horizon": horizon,
                              "samples": len(data), "rollout_windows": len(starts)}
    report.update(_scores(model.step, data, starts, horizon))
    report["baselines"] = {
        "zero_change": _scores(zero_change_step, data, starts, horizon),
        "constant_velocity": _scores(constant_velocity_step_fn(data.dt, data.n_joints), data, starts, horizon),
    }
    return report


def format_table(report: dict[str, Any]) -> str:
    """A plain-text table: per joint, the model beside the baselines (one step and rollout)."""
    h = report["horizon"]
    rows = [("one-step q [rad]", "one_step_rmse_q"), ("one-step dq [rad/s]", "one_step_rmse_dq"),
            (f"{h}-step q [rad]", f"rollout{h}_rmse_q"), (f"{h}-step dq [rad/s]", f"rollout{h}_rmse_dq")]
    names = report["joint_names"]
    lines = [f"samples {report['samples']}, {h}-step windows {report['rollout_windows']}",
             f"{'RMSE':<22}{'predictor':<19}" + "".join(f"{j:>11}" for j in names)]
    for label, key in rows:
        for who, src in (("MLP", report), ("zero change", report["baselines"]["zero_change"]),
                         ("constant velocity", report["baselines"]["constant_velocity"])):
            lines.append(f"{label:<22}{who:<19}" + "".join(f"{v:>11.5f}" for v in src[key]))
    return "\n".join(lines)


def format_class_table(per_class: dict[str, dict[str, Any]]) -> str:
    """Per payload class: the model's h-step RMSE per joint beside constant velocity's, and which joints it beats."""
    lines = []
    for cls, report in per_class.items():
        h = report["horizon"]
        names = report["joint_names"]
        base = report["baselines"]["constant_velocity"]
        lines.append(f"class {cls}: {report['samples']} samples, {report['rollout_windows']} {h}-step windows")
        lines.append(f"  {h}-step RMSE         " + "".join(f"{j:>18}" for j in names))
        for key, unit in ((f"rollout{h}_rmse_q", "q [rad]"), (f"rollout{h}_rmse_dq", "dq [rad/s]")):
            cells = "".join(f"{m:>9.4f} /{b:>7.4f}" + ("" if m < b else "!") for m, b in
                            zip(report[key], base[key], strict=True))
            lines.append(f"  {unit:<12} MLP / cv{cells}")
    lines.append("  (MLP / constant velocity; '!' marks a joint where the MLP does not beat constant velocity)")
    return "\n".join(lines)


def plot_report(model: FastMLP, data: TransitionDataset, report: dict[str, Any], path: str,
                seconds: float = 10.0) -> None:
    """PNG: rollout RMSE bars per joint (MLP vs baselines) and a stretch of q with the h-step-ahead predictions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = report["horizon"]
    names = report["joint_names"]
    n = len(names)
    fig = plt.figure(figsize=(12, 3.2 + 2.2 * n))
    grid = fig.add_gridspec(n + 1, 2)
    width = 0.27
    xs = np.arange(n)
    for col, (key, unit) in enumerate(((f"rollout{h}_rmse_q", "rad"), (f"rollout{h}_rmse_dq", "rad/s"))):
        ax = fig.add_subplot(grid[0, col])
        for i, (who, src) in enumerate((("MLP", report), ("zero change", report["baselines"]["zero_change"]),
                                        ("const. velocity", report["baselines"]["constant_velocity"]))):
            ax.bar(xs + (i - 1) * width, src[key], width, label=who)
        ax.set_xticks(xs, names)
        ax.set_ylabel(f"RMSE [{unit}]")
        ax.set_title(f"{h}-step open-loop RMSE ({'q' if col == 0 else 'dq'})")
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    starts = data.window_starts(h)
    if len(starts):
        seg = data.segment[starts[0]]
        in_seg = starts[data.segment[starts] == seg]
        in_seg = in_seg[data.t[in_seg] <= data.t[in_seg[0]] + seconds]
        pred = rollout_predictions(model.step, data, in_seg, h)[:, -1]
        t_end = data.t[in_seg + h - 1] + data.dt - data.t[in_seg[0]]
        truth = data.x_next[in_seg + h - 1]
        for j in range(n):
            for col, (off, unit) in enumerate(((0, "rad"), (n, "rad/s"))):
                ax = fig.add_subplot(grid[j + 1, col])
                ax.plot(t_end, truth[:, off + j], "k-", lw=1.2, label="recorded")
                ax.plot(t_end, pred[:, off + j], "C0--", lw=1.0, label=f"MLP {h}-step ahead")
                ax.set_ylabel(f"{names[j]} {'q' if col == 0 else 'dq'} [{unit}]")
                if j == 0 and col == 0:
                    ax.legend(fontsize=8)
                if j == n - 1:
                    ax.set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
