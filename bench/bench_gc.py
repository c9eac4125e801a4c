"""Python's garbage collections during `reach-nnmpc bench mpc`, with the start-up heap frozen and without.

    .venv/bin/python bench/bench_gc.py [--runs 3] [--steps 120]

Why: a full (generation-2) collection scans every tracked object, and start-up (torch, numpy, mujoco, the compiled
kernel) leaves ~3·10^5 of them; such a collection landing inside a solve costs the control period its margin.
``nodes/runner.py`` therefore calls ``gc.freeze()`` before a node spins. Each run is a fresh process (the freeze
is process-wide): ``gc.callbacks`` times every collection per generation while the COBYLA bench solves along the
paper's cases. Per mode and run: collections, their max and total ms per generation, and the bench's solve-time
p99 / max. Results also go to bench/results/gc.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results" / "gc.json"

_CHILD = r"""
import contextlib, gc, io, json, sys, time
freeze, steps = sys.argv[1] == "freeze", sys.argv[2]
from reach_nnmpc.cli import main
import mujoco, nlopt, numba, torch  # noqa: F401  (what a node has loaded when it starts spinning)
import reach_nnmpc.commands.bench, reach_nnmpc.mpc.kernel  # noqa: F401
if freeze:
    gc.collect()
    gc.freeze()
frozen = gc.get_freeze_count()
durations = {0: [], 1: [], 2: []}
started = {}
def on_collection(phase, info):
    if phase == "start":
        started[info["generation"]] = time.perf_counter()
    else:
        durations[info["generation"]].append((time.perf_counter() - started[info["generation"]]) * 1e3)
gc.callbacks.append(on_collection)
out = io.StringIO()
with contextlib.redirect_stdout(out):
    main(["bench", "mpc", "--solver", "cobyla", "--steps", steps, "--json", "--plot", ""])
gc.callbacks.remove(on_collection)
row = json.loads(out.getvalue())  # one solver: one JSON object
print(json.dumps({"frozen_objects": frozen, "solve_ms_p99": row["solve_ms_p99"], "solve_ms_max": row["solve_ms_max"],
                  "generations": {str(g): {"collections": len(d), "max_ms": max(d, default=0.0), "total_ms": sum(d)}
                                  for g, d in durations.items()}}))
"""


def run_once(mode: str, steps: int) -> dict[str, Any]:
    done = subprocess.run([sys.executable, "-c", _CHILD, mode, str(steps)], capture_output=True, text=True, check=True)
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--steps", type=int, default=120)
    args = parser.parse_args()
    results: dict[str, list[dict[str, Any]]] = {"not frozen": [], "frozen": []}
    for run in range(args.runs):  # interleaved, so a noisy stretch of the shared machine hits both modes
        for mode, key in (("on", "not frozen"), ("freeze", "frozen")):
            row = run_once(mode, args.steps)
            results[key].append(row)
            gen2 = row["generations"]["2"]
            print(f"run {run + 1}/{args.runs} {key:>10}: frozen objects {row['frozen_objects']:>7}, "
                  f"gen-2 collections {gen2['collections']} (max {gen2['max_ms']:.1f} ms), "
                  f"gen-1 max {row['generations']['1']['max_ms']:.2f} ms, "
                  f"solve p99 {row['solve_ms_p99']:.1f} ms, max {row['solve_ms_max']:.1f} ms", flush=True)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"machine": platform.platform(), "python": platform.python_version(),
                                   "steps": args.steps, "runs": results}, indent=2) + "\n")
    print(f"results: {RESULTS}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
