"""The control benchmark's figures per controller and payload class, as a table, JSON and a plot."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from reach_nnmpc.loop.bench_cases import PAYLOAD_CLASSES, BenchCase, DrawStats, split_of
from reach_nnmpc.loop.closed_loop import loop_latency


def _pct(values: Sequence[float], q: float) -> float | None:
    """Percentile with never-settled runs as +inf; None when the percentile itself is infinite (or no data)."""
    if not values:
        return None
    value = float(np.percentile(np.asarray(values, dtype=float), q, method="inverted_cdf"))  # a sample value
    return value if math.isfinite(value) else None


def summarize_group(runs: Sequence[dict[str, Any]], solve_ms: Sequence[float]) -> dict[str, Any]:
    """The figures of one (controller, class) group of runs."""
    n = len(runs)
    settle = [math.inf if r["settle_s"] is None else float(r["settle_s"]) for r in runs]
    overshoot = [float(r["overshoot_pct"]) for r in runs]
    solve = np.asarray(solve_ms, dtype=float)
    return {
        "cases": n,
        "success": sum(r["success"] for r in runs),
        "success_rate": sum(r["success"] for r in runs) / n if n else None,
        "stalls": sum(r["stall"] for r in runs),
        "never_settled": sum(r["settle_s"] is None for r in runs),
        "settle_s_p50": _pct(settle, 50), "settle_s_p90": _pct(settle, 90),
        "overshoot_pct_p50": _pct(overshoot, 50), "overshoot_pct_p90": _pct(overshoot, 90),
        "iae_mean": float(np.mean([r["iae"] for r in runs])) if n else None,
        "at_bound_fraction_mean": float(np.mean([r["at_bound_fraction"] for r in runs])) if n else None,
        "limit_violations": sum(r["limit_violation"] > 0 for r in runs),
        "limit_violation_max": max((r["limit_violation"] for r in runs), default=0.0),
        "solve_ms_p50": float(np.percentile(solve, 50)) if solve.size else None,
        "solve_ms_p99": float(np.percentile(solve, 99)) if solve.size else None,
        "fallbacks": sum(r["fallbacks"] for r in runs),
    }


def summarize(cases: Sequence[BenchCase], results: Mapping[tuple[int, str], dict[str, Any]],
              solve_ms: Mapping[tuple[int, str], Sequence[float]], controllers: Sequence[str]) -> dict[str, Any]:
    """{controller: {payload class or "all": figures}}."""
    out: dict[str, Any] = {}
    for name in controllers:
        per_class: dict[str, Any] = {}
        for cls in (*PAYLOAD_CLASSES, "all"):
            members = [c for c in cases if cls in ("all", c.payload_class)]
            runs = [results[(c.index, name)] for c in members]
            solve = [v for c in members for v in solve_ms[(c.index, name)]]
            per_class[cls] = summarize_group(runs, solve)
        out[name] = per_class
    return out


def report_json(cases: Sequence[BenchCase], stats: DrawStats, results: Mapping[tuple[int, str], dict[str, Any]],
                summary: Mapping[str, Any], specs: Sequence[Any], seed: int, cases_requested: int, duration: float,
                base_motion: bool) -> dict[str, Any]:
    """The ``--json`` object: the run's settings, the draw counts, the summary and every case with its figures."""
    names = [s.name for s in specs]
    return {
        "benchmark": "control", "seed": seed, "split": split_of(seed), "cases_requested": cases_requested,
        "duration_s": duration, "base_motion": base_motion,
        "controllers": {s.name: {"kind": s.kind, "u_min": list(s.config.u_min), "u_max": list(s.config.u_max),
                                 "model": (s.model_path or "packaged default of the mount") if s.kind == "nnmpc"
                                 else None, "gravity_feedforward": s.gravity_feedforward,
                                 # the loop's timing: the driver mode the configuration compensates
                                 "delay_steps": s.config.delay_steps, "delay_fraction": s.config.delay_fraction,
                                 "latency": loop_latency(s.config)} for s in specs},
        "draws": {"accepted": len(cases), "rejected": stats.rejected, "rejected_by_class": stats.rejected_by_class},
        "summary": summary,
        "cases": [{**case.as_dict(), "results": {name: results[(case.index, name)] for name in names}}
                  for case in cases],
    }


def _fmt(value: Any, spec: str, none: str = "-") -> str:
    return none if value is None else format(value, spec)


def format_table(summary: Mapping[str, Any], duration: float) -> str:
    lines = [f"{'controller':10s} {'class':8s} {'cases':>5s} {'success':>9s} {'stalls':>6s} {'settle p50':>10s} "
             f"{'p90':>6s} {'overshoot p50':>13s} {'p90':>6s} {'IAE':>6s} {'at bound':>8s} {'limit':>5s} "
             f"{'solve p50':>9s} {'p99':>6s} {'fallbacks':>9s}"]
    never = f">{duration:g}"
    for name, per_class in summary.items():
        for cls, s in per_class.items():
            if not s["cases"]:
                continue
            lines.append(
                f"{name:10s} {cls:8s} {s['cases']:5d} {s['success']:4d} {100 * s['success_rate']:3.0f}% "
                f"{s['stalls']:6d} {_fmt(s['settle_s_p50'], '10.2f', never):>10s} "
                f"{_fmt(s['settle_s_p90'], '6.2f', never):>6s} {_fmt(s['overshoot_pct_p50'], '12.1f')}% "
                f"{_fmt(s['overshoot_pct_p90'], '5.1f')}% {s['iae_mean']:6.3f} "
                f"{100 * s['at_bound_fraction_mean']:7.1f}% "
                f"{s['limit_violations']:5d} {_fmt(s['solve_ms_p50'], '9.2f')} {_fmt(s['solve_ms_p99'], '6.2f')} "
                f"{s['fallbacks']:9d}")
    return "\n".join(lines)


def plot(summary: Mapping[str, Any], cases: Sequence[BenchCase], results: Mapping[tuple[int, str], dict[str, Any]],
         path: str, duration: float, title: str) -> None:
    """PNG: success (and stall) rate by payload class per controller; the slowest joint's settling-time CDF."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summary)
    classes = [*PAYLOAD_CLASSES, "all"]
    fig, (ax_bar, ax_cdf) = plt.subplots(1, 2, figsize=(13, 4.5))
    width = 0.8 / max(len(names), 1)
    xs = np.arange(len(classes))
    for k, name in enumerate(names):
        rates = [100 * (summary[name][c]["success_rate"] or 0.0) for c in classes]
        stalls = [100 * summary[name][c]["stalls"] / max(summary[name][c]["cases"], 1) for c in classes]
        offset = (k - (len(names) - 1) / 2) * width
        ax_bar.bar(xs + offset, rates, width, color=f"C{k}", label=f"{name}: success")
        ax_bar.bar(xs + offset, stalls, width * 0.4, color="k", alpha=0.45, label="stalls" if k == 0 else None)
    counts = [summary[names[0]][c]["cases"] for c in classes] if names else []
    ax_bar.set_xticks(xs, [f"{c}\n(n={n})" for c, n in zip(classes, counts, strict=True)])
    ax_bar.set_ylabel("% of cases")
    ax_bar.set_ylim(0, 105)
    ax_bar.set_title("success (all joints in 2 % band by 3 s) and stalls")
    ax_bar.legend(fontsize=8)
    for k, name in enumerate(names):
        settle = np.r_[0.0, np.sort([duration * 1.05 if results[(c.index, name)]["settle_s"] is None
                                     else results[(c.index, name)]["settle_s"] for c in cases])]
        frac = np.arange(settle.size) / max(settle.size - 1, 1)
        ax_cdf.step(settle, 100 * frac, where="post", color=f"C{k}", label=name)
    ax_cdf.axvline(3.0, color="k", ls="--", lw=1, label="3 s")
    ax_cdf.set_xlim(0, duration * 1.06)
    ax_cdf.set_xlabel(f"slowest joint's 2 % settling time [s] (never settled: plotted at {duration * 1.05:g} s)")
    ax_cdf.set_ylabel("% of cases settled")
    ax_cdf.set_title("settling-time distribution")
    ax_cdf.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
