"""The ROS loop's dead time in both command modes, and what the same-cycle mode changes on the paper cases.

    .venv/bin/python bench/bench_latency.py [--runs 3] [--payloads wrench weights] [--solver cobyla]
                                            [--duration 6] [--out out/latency] [--delay-fraction A]
    .venv/bin/python bench/bench_latency.py --analyse BAG [BAG ...]     # only read recorded bags

Each run is one ``reach-nnmpc demo`` (emulator + driver_node with its serial capture + nnmpc_node + logger_node,
each its own process, through ROS), in the mode:

- ``cycle``: the driver's default ``command_sync: cycle``, the controller's ``delay_steps`` 1;
- ``same``: ``command_sync: immediate`` (the command is written as soon as it arrives, in the same cycle),
  ``delay_steps`` 0 and ``delay_fraction`` α (``--delay-fraction``; default ``SAME_CYCLE_DELAY_FRACTION``).

From each bag (``reach_nnmpc.replay.latency``, the driver's own clock): the state published → the CURRENT write
(``state_to_current``), and the state request → the last byte of the currents on the wire (``request_to_current``,
the dead time the controller must model; over dt its p50 is the α to configure). From each demo summary: the
slowest joint's 2 % settling time and the largest overshoot. Prints a table, writes ``bench/results/latency.json``
and a PNG of the latency distributions. Figures, not assertions: the machine is shared (say the load).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from reach_nnmpc.mpc.config import SAME_CYCLE_DELAY_FRACTION
from reach_nnmpc.replay.latency import CommandLatency, command_latency

RESULTS = Path(__file__).resolve().parent / "results" / "latency.json"
MODES = ("cycle", "same")


def run_demo(mode: str, payload: str, solver: str, duration: float, alpha: float, out: Path) -> dict[str, Any]:
    argv = [sys.executable, "-m", "reach_nnmpc.cli", "demo", "--payload", payload, "--solver", solver,
            "--duration", str(duration), "--command-sync", mode, "--out", str(out), "--json"]
    if mode == "same":
        argv += ["--controller-param", f"delay_fraction:={alpha!r}"]
    done = subprocess.run(argv, capture_output=True, text=True, env=dict(os.environ), check=False)
    if done.returncode != 0:
        raise RuntimeError(f"demo ({mode}, {payload}) failed with {done.returncode}:\n{done.stderr[-2000:]}")
    summary: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return summary


def case_figures(summary: dict[str, Any]) -> dict[str, Any]:
    settling = summary["settling_time_s"]
    return {"slowest_settling_s": None if any(s is None for s in settling) else max(settling),
            "max_overshoot_pct": max(summary["overshoot_pct"]), "solve_ms_p50": summary["solve_ms_p50"],
            "fallbacks": summary["fallbacks"]}


def pooled(latencies: list[CommandLatency]) -> dict[str, float]:
    to_current = np.concatenate([lat.state_to_current_ms for lat in latencies])
    from_request = np.concatenate([lat.request_to_current_ms for lat in latencies])
    dt = latencies[0].dt
    return {"commands": int(to_current.size),
            "state_to_current_ms_p50": float(np.percentile(to_current, 50)),
            "state_to_current_ms_p99": float(np.percentile(to_current, 99)),
            "request_to_current_ms_p50": float(np.percentile(from_request, 50)),
            "request_to_current_ms_p99": float(np.percentile(from_request, 99)),
            "dead_time_periods_p50": float(np.median(from_request) / 1000.0 / dt)}


def plot(latencies: dict[str, list[CommandLatency]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for ax, field, title in ((axes[0], "state_to_current_ms", "state published → current written"),
                             (axes[1], "request_to_current_ms", "state request → current on the wire")):
        for mode, lats in latencies.items():
            if lats:
                values = np.concatenate([getattr(lat, field) for lat in lats])
                ax.hist(values, bins=60, alpha=0.6, label=f"{mode}: p50 {np.percentile(values, 50):.1f}, "
                                                          f"p99 {np.percentile(values, 99):.1f} ms")
        ax.axvline(50.0, color="r", ls=":", lw=1, label="50 ms period")
        ax.set_xlabel("ms")
        ax.set_ylabel("commands")
        ax.set_title(title)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--runs", type=int, default=3, help="demo runs per mode and payload")
    parser.add_argument("--payloads", nargs="+", default=["wrench", "weights"])
    parser.add_argument("--solver", default="cobyla")
    parser.add_argument("--duration", type=float, default=6.0)
    parser.add_argument("--delay-fraction", type=float, default=SAME_CYCLE_DELAY_FRACTION)
    parser.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    parser.add_argument("--out", type=Path, default=Path("out") / time.strftime("latency_%Y%m%d_%H%M%S"))
    parser.add_argument("--results", type=Path, default=RESULTS, help="JSON written here ('' = none)")
    parser.add_argument("--analyse", nargs="+", type=Path, help="only read these bags (no demo runs)")
    args = parser.parse_args(argv)
    if args.analyse:
        for bag in args.analyse:
            print(json.dumps({"bag": str(bag), **command_latency(bag).summary()}))
        return 0
    load = os.getloadavg()
    latencies: dict[str, list[CommandLatency]] = {mode: [] for mode in args.modes}
    runs: list[dict[str, Any]] = []
    for i in range(args.runs):
        for payload in args.payloads:
            for mode in args.modes:
                out = args.out / f"{mode}_{payload}_{i}"
                summary = run_demo(mode, payload, args.solver, args.duration, args.delay_fraction, out)
                latency = command_latency(out / "bag")
                latencies[mode].append(latency)
                row = {"mode": mode, "payload": payload, "run": i, **case_figures(summary), **latency.summary()}
                runs.append(row)
                print(f"[latency] {mode:5s} {payload:7s} run {i}: state→current p50 "
                      f"{row['state_to_current_ms_p50']:.1f} ms, dead time {row['dead_time_periods_p50']:.2f} "
                      f"periods, slowest settling {row['slowest_settling_s']} s, overshoot "
                      f"{row['max_overshoot_pct']:.1f} %", file=sys.stderr, flush=True)
    result = {"load_average_at_start": load, "solver": args.solver, "delay_fraction": args.delay_fraction,
              "modes": {mode: pooled(lats) for mode, lats in latencies.items()}, "runs": runs}
    print(f"{'mode':6s} {'commands':>8s} {'state→cur p50':>14s} {'p99':>6s} {'req→wire p50':>13s} {'p99':>6s} "
          f"{'dead time':>9s}  settling (slowest joint, per run)")
    for mode, figures in result["modes"].items():
        settle = [r["slowest_settling_s"] for r in runs if r["mode"] == mode]
        print(f"{mode:6s} {figures['commands']:8d} {figures['state_to_current_ms_p50']:14.1f} "
              f"{figures['state_to_current_ms_p99']:6.1f} {figures['request_to_current_ms_p50']:13.1f} "
              f"{figures['request_to_current_ms_p99']:6.1f} {figures['dead_time_periods_p50']:9.2f}  "
              + ", ".join("never" if s is None else f"{s:.2f}" for s in settle))
    args.out.mkdir(parents=True, exist_ok=True)
    plot(latencies, args.out / "latency.png")
    print(f"plot: {args.out / 'latency.png'}")
    if str(args.results):
        args.results.parent.mkdir(parents=True, exist_ok=True)
        args.results.write_text(json.dumps(result, indent=2))
        print(f"results: {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
