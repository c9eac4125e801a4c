"""How the NNMPC's failed benchmark cases fail, joint by joint (docs/tuning.md, round 4).

    MPLBACKEND=Agg .venv/bin/python bench/failure_modes.py --seed 35 --cases 200 --workers 2 \\
        [--config '{"disturbance_gain_max": 10.0}']

Runs the fixed-base cases of a TRAINING seed as ``reach-nnmpc bench control`` does (same draw, same loop, same 2 %
band and 3 s criterion) and sorts every joint that misses the criterion into: "left its band after 3 s" (it was
inside before 3 s), "arrived late" (first inside after 3 s) or "never inside". Each is further split by how far it
is off over the last second (within 2 bands, 5 bands, more). Also prints the joint failure rate by the size of the
band in encoder counts (0.1° each). Progress: one dot per case on stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from reach_nnmpc.loop.bench_cases import TRAINING_SEEDS, BenchCase, draw_cases
from reach_nnmpc.loop.benchmark import SUCCESS_TIME_S, ControllerSpec, build_policy, run_case, worker_init
from reach_nnmpc.mpc.config import MPCConfig, fields_from_json
from reach_nnmpc.mpc.metrics import settling_band

COUNT_RAD = math.radians(0.1)
TAIL_S = 1.0


def joint_modes(case: BenchCase, config: MPCConfig) -> list[tuple[str, str] | None]:
    """Per joint: None if it met the criterion, else (mode, tail class)."""
    res = run_case(case, build_policy(case, ControllerSpec("nnmpc", "nnmpc", config)), config)
    t = res.t - res.t[0]
    band = settling_band(np.subtract(case.target, case.start))
    err = np.abs(np.asarray(case.target)[None, :] - res.q) / band[None, :]
    out: list[tuple[str, str] | None] = []
    for j in range(err.shape[1]):
        inside = err[:, j] <= 1.0
        outside = np.nonzero(~inside)[0]
        if outside.size == 0 or t[outside[-1]] < SUCCESS_TIME_S:
            out.append(None)
            continue
        if not inside.any():
            mode = "never inside"
        elif t[int(np.argmax(inside))] <= SUCCESS_TIME_S:
            mode = "left its band after 3 s"
        else:
            mode = "arrived late"
        tail = float(err[t >= t[-1] - TAIL_S, j].max())
        tail_class = "tail within 2 bands" if tail <= 2 else "within 5 bands" if tail <= 5 else "beyond 5 bands"
        out.append((mode, tail_class))
    return out


def _run(task: tuple[BenchCase, MPCConfig]) -> list[tuple[str, str] | None]:
    modes = joint_modes(*task)
    print(".", end="", file=sys.stderr, flush=True)
    return modes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0] if __doc__ else None)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--cases", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--config", default="{}", help="JSON object of MPCConfig fields over the packaged defaults")
    args = ap.parse_args(argv)
    if args.seed not in TRAINING_SEEDS:
        ap.error(f"--seed must be a training seed ({TRAINING_SEEDS.start}-{TRAINING_SEEDS.stop - 1})")
    config = MPCConfig(**fields_from_json(json.loads(args.config)))
    cases, _ = draw_cases(args.seed, args.cases, config.u_min, config.u_max, False)
    with ProcessPoolExecutor(args.workers, initializer=worker_init) as pool:
        results = list(pool.map(_run, [(c, config) for c in cases]))
    print(file=sys.stderr)
    modes: Counter[tuple[str, str]] = Counter()
    per_joint: Counter[tuple[str, str]] = Counter()
    bins = [(0.0, 2.5), (2.5, 3.5), (3.5, 5.0), (5.0, 7.0), (7.0, 100.0)]
    by_band = {b: [0, 0] for b in bins}
    succeeded = 0
    for case, joints in zip(cases, results, strict=True):
        succeeded += all(j is None for j in joints)
        counts = settling_band(np.subtract(case.target, case.start)) / COUNT_RAD
        for j, entry in enumerate(joints):
            b = next(b for b in bins if b[0] <= counts[j] < b[1])
            by_band[b][0] += 1
            if entry is None:
                continue
            by_band[b][1] += 1
            modes[entry] += 1
            per_joint[("EDCB"[j], entry[0])] += 1
    print(f"seed {args.seed}: {succeeded} of {len(cases)} cases succeeded; {sum(modes.values())} failing joints")
    for (mode, tail), n in sorted(modes.items(), key=lambda kv: -kv[1]):
        print(f"  {n:4d}  {mode}, {tail}")
    print("per joint:", ", ".join(f"{j} {m}: {n}" for (j, m), n in sorted(per_joint.items())))
    print("joint failure rate by band size [encoder counts]:")
    for (lo, hi), (n, failed) in by_band.items():
        if n:
            print(f"  {lo:4.1f}-{hi:<5.1f} {failed:4d} of {n:4d} ({failed / n:.0%})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
