"""The paper's two payload cases through ROS, several runs per controller: the distribution behind the README's row.

    .venv/bin/python bench/bench_demo.py --runs 6 --out bench/results/demo_runs.json \
        --plot bench/results/demo_settling.png

Each run is one ``reach-nnmpc demo`` (emulator + MuJoCo arm on a pty, driver_node, nnmpc_node, logger_node, separate
processes) of 6 s; the payload is unknown to the controller. Variants: the NNMPC (defaults), the PID baseline and
the NNMPC with the online weight adaptation. Per run it keeps the demo's JSON summary; per variant and case it
prints the slowest joint's 2 % settling time of every run (None = some joint never settled), how many runs settled
every joint within 3 s, the largest overshoot and the solve-time percentiles. The runs share the 2-core machine
with nothing else: do not run it beside the test suite. Progress goes to stderr, one line per run.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

CASES = ("wrench", "weights")
VARIANTS: dict[str, list[str]] = {
    "nnmpc": [],
    "pid": ["--controller", "pid"],
    "nnmpc+adaptation": ["--adaptation", "on"],
}
TARGET_S = 3.0


def run_demo(case: str, extra: list[str], out: Path) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "reach_nnmpc.cli", "demo", "--payload", case, "--out", str(out), "--json", *extra]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    summary: dict[str, Any] = json.loads(done.stdout)
    return summary


def slowest(summary: dict[str, Any]) -> float | None:
    times = summary["settling_time_s"]
    return None if any(t is None for t in times) else float(max(times))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=6, help="runs per variant and case")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--out", default="", help="JSON of every run ('' = none)")
    parser.add_argument("--plot", default="", help="PNG of the settling times ('' = none)")
    args = parser.parse_args(argv)
    results: dict[str, dict[str, list[dict[str, Any]]]] = {v: {c: [] for c in CASES} for v in args.variants}
    with tempfile.TemporaryDirectory(prefix="bench_demo_") as tmp:
        for variant in args.variants:
            for case in CASES:
                for i in range(args.runs):
                    start = time.perf_counter()
                    summary = run_demo(case, VARIANTS[variant], Path(tmp) / f"{variant}_{case}_{i}")
                    keep = {k: summary.get(k) for k in ("settling_time_s", "overshoot_pct", "steady_state_error",
                                                        "rise_time_s", "solve_ms_p50", "solve_ms_p99",
                                                        "solve_ms_max", "fallbacks")}
                    results[variant][case].append(keep)
                    print(f"{variant} {case} run {i + 1}/{args.runs}: slowest joint {slowest(summary)} s "
                          f"({time.perf_counter() - start:.0f} s)", file=sys.stderr, flush=True)
    report = {variant: {case: summarise(runs) for case, runs in by_case.items()}
              for variant, by_case in results.items()}
    print(json.dumps(report, indent=1))
    if args.out:
        Path(args.out).write_text(json.dumps({"summary": report, "runs": results}, indent=1) + "\n")
    if args.plot:
        plot(results, args.plot)
    return 0


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    times = [slowest(r) for r in runs]
    p50 = [r["solve_ms_p50"] for r in runs if r.get("solve_ms_p50") is not None]
    p99 = [r["solve_ms_p99"] for r in runs if r.get("solve_ms_p99") is not None]
    return {
        "runs": len(runs),
        "slowest_settling_s": times,
        "within_3s": sum(t is not None and t <= TARGET_S for t in times),
        "max_overshoot_pct": max((o for r in runs for o in (r.get("overshoot_pct") or []) if o is not None),
                                 default=None),
        "solve_ms_p50_range": [min(p50), max(p50)] if p50 else None,
        "solve_ms_p99_range": [min(p99), max(p99)] if p99 else None,
        "fallbacks": sum(int(r.get("fallbacks") or 0) for r in runs),
    }


def plot(results: dict[str, dict[str, list[dict[str, Any]]]], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(CASES), figsize=(6 * len(CASES), 4), sharey=True, squeeze=False)
    for ax, case in zip(axes[0], CASES, strict=True):
        for x, variant in enumerate(results):
            times = [slowest(r) for r in results[variant][case]]
            settled = [t for t in times if t is not None]
            never = len(times) - len(settled)
            ax.scatter([x] * len(settled), settled, alpha=0.7)
            if never:
                ax.scatter([x] * never, [6.2] * never, marker="x", color="red")
                ax.annotate(f"{never} never", (x, 6.2), textcoords="offset points", xytext=(6, -3), fontsize=8)
        ax.axhline(TARGET_S, ls="--", color="gray", lw=1)
        ax.set_xticks(range(len(results)), list(results))
        ax.set_title(f"{case}: slowest joint's 2 % settling time")
        ax.set_ylabel("s")
        ax.set_ylim(0, 6.6)
    fig.suptitle("reach-nnmpc demo through ROS, payload unknown to the controller (x = a joint never settled)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    raise SystemExit(main())
