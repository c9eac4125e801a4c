"""The distribution behind ``test/test_closed_loop.py``'s settling bound: the paper's two cases in the tier-2 loop.

    nice -n 5 .venv/bin/python bench/closed_loop_settling.py --seeds 12 --out bench/results/closed_loop_settling.json

Each of the paper's payload cases (wrench, weights; payload unknown to the controller) runs with the default
configuration (``MPCConfig()``, wall-clock cut-off lifted so the evaluation budget binds) on the nominal plant, once
per sensor-noise seed 0 … seeds−1, with the ROS loop's timing. Prints and writes each run's slowest-joint 2 %
settling time, the largest overshoot and the mean error over the last second, and the maximum settling time; the
test's bound is that maximum plus a margin (the test says which).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from reach_nnmpc.loop.closed_loop import MPCPolicy, mujoco_plant, run_closed_loop
from reach_nnmpc.model.modelfile import load_model, packaged_model_path
from reach_nnmpc.mpc.cases import PAPER_CASES
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.controller import NNMPC


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0] if __doc__ else None)
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    model = load_model(packaged_model_path()).fast
    config = MPCConfig(max_solve_ms=1000.0)
    runs = []
    for payload in ("wrench", "weights"):
        start, target = PAPER_CASES[payload]
        for seed in range(args.seeds):
            res = run_closed_loop(mujoco_plant(payload, start, seed=seed), MPCPolicy(NNMPC(model, config)), target,
                                  args.duration)
            tail = np.abs((res.r[None, :] - res.q)[res.t >= res.t[-1] - 1.0].mean(axis=0))
            run = {"case": payload, "seed": seed, "settle_s": res.metrics.max_settling_time(),
                   "settle_per_joint_s": res.metrics.settling_time_s,
                   "overshoot_pct": float(max(res.metrics.overshoot_pct)), "tail_error_rad": tail.tolist()}
            runs.append(run)
            print(f"{payload:8s} seed {seed:2d}: settle {run['settle_s']} s, overshoot {run['overshoot_pct']:.1f} %",
                  file=sys.stderr, flush=True)
    settle = [r["settle_s"] for r in runs]
    out = {"runs": runs, "duration_s": args.duration, "never_settled": sum(s is None for s in settle),
           "settle_s_max": max((s for s in settle if s is not None), default=None),
           "settle_s_median": float(np.median([s for s in settle if s is not None])) if any(settle) else None}
    print(json.dumps({k: v for k, v in out.items() if k != "runs"}, indent=1))
    if args.out is not None:
        args.out.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
