"""Random search of NNMPC settings in the tier-2 closed loop (MuJoCo arm + the shipped model, no ROS).

How the defaults in ``reach_nnmpc/mpc/config.py`` were found, and how to re-tune them after the model changes:

    .venv/bin/python bench/tune_mpc.py --candidates 30 --seeds 6 --out bench/results/tune_mpc.json

Each candidate is the base configuration (``--base`` JSON of MPCConfig fields; default: the current defaults) with
the searched fields multiplied by log-uniform factors (``SEARCH``); candidate 0 is the base itself. It is run on
the paper's two payload cases and the unloaded step (the wrench case's start and target), once per sensor-noise
seed, with the ROS loop's one-period command delay. The wall-time budget is disabled (``max_solve_ms`` = 1000) so
that a run is deterministic: on a shared machine a solve cut by the clock changes the trajectory, and the search
would be ranking noise. Score (lower is better): runs whose slowest joint is not within 2 % by 3 s, then the mean
of the slowest joints' settling times (a run that never settles counts as the run's duration). Progress goes to
stderr, one line per candidate; the JSON holds every candidate's fields and per-run settling times.

The loop is sensitive (see config.py): check a winner through ROS (``reach-nnmpc demo``) before adopting it.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from reach_nnmpc.loop.closed_loop import MPCPolicy, mujoco_plant, run_closed_loop
from reach_nnmpc.model.modelfile import load_model, packaged_model_path
from reach_nnmpc.mpc.cases import PAPER_CASES
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.controller import NNMPC

CASES: dict[str, tuple[str, tuple[float, ...], tuple[float, ...]]] = {
    "unloaded" if payload == "none" else payload: (payload, start, target)
    for payload, (start, target) in PAPER_CASES.items()}
SEARCH: dict[str, float] = {
    # field: the largest factor of the log-uniform perturbation (a factor in [1/f, f])
    "torque_integral_gain": 2.5,
    "torque_integral_deadband": 1.5,
    "torque_integral_speed": 2.0,
    "q1": 1.5,
    "r": 1.5,
}
TARGET_S = 3.0


def _as_field(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def evaluate(model: Any, config: MPCConfig, seeds: int, duration: float) -> list[dict[str, Any]]:
    """One run per case and seed: the slowest joint's settling time and the per-joint figures."""
    runs = []
    for case, (payload, start, target) in CASES.items():
        for seed in range(seeds):
            result = run_closed_loop(mujoco_plant(payload, start, seed=seed), MPCPolicy(NNMPC(model, config)),
                                     target, duration)
            m = result.metrics
            slowest = m.max_settling_time()
            runs.append({"case": case, "seed": seed, "slowest_s": slowest, "settling_s": m.settling_time_s,
                         "overshoot_pct": m.overshoot_pct, "limit_violation": result.limit_violation})
    return runs


def score(runs: list[dict[str, Any]], duration: float) -> tuple[int, float]:
    slowest = [duration if r["slowest_s"] is None else r["slowest_s"] for r in runs]
    return sum(s > TARGET_S for s in slowest), float(np.mean(slowest))


def perturb(base: MPCConfig, rng: np.random.Generator) -> MPCConfig:
    changes: dict[str, Any] = {}
    for name, spread in SEARCH.items():
        value = getattr(base, name)
        log_f = math.log(spread)
        if isinstance(value, tuple):
            changes[name] = tuple(float(v * math.exp(rng.uniform(-log_f, log_f))) for v in value)
        else:
            changes[name] = float(value * math.exp(rng.uniform(-log_f, log_f)))
    return base.replace(**changes)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--candidates", type=int, default=20)
    parser.add_argument("--seeds", type=int, default=6, help="sensor-noise seeds per case")
    parser.add_argument("--duration", type=float, default=6.0)
    parser.add_argument("--base", default="{}", help="JSON of MPCConfig fields for the base (default: defaults)")
    parser.add_argument("--rng", type=int, default=0)
    parser.add_argument("--model", default="", help="model file ('' = the packaged default model)")
    parser.add_argument("--out", default="", help="JSON of every candidate ('' = none)")
    args = parser.parse_args(argv)
    model = load_model(args.model or packaged_model_path()).fast
    base = MPCConfig(**{k: _as_field(v) for k, v in json.loads(args.base).items()}).replace(max_solve_ms=1000.0)
    rng = np.random.default_rng(args.rng)
    results = []
    best: tuple[tuple[int, float], int] | None = None
    for i in range(args.candidates):
        config = base if i == 0 else perturb(base, rng)
        start = time.perf_counter()
        runs = evaluate(model, config, args.seeds, args.duration)
        s = score(runs, args.duration)
        fields = {name: getattr(config, name) for name in SEARCH}
        results.append({"candidate": i, "score": s, "fields": fields, "runs": runs})
        if best is None or s < best[0]:
            best = (s, i)
        print(f"candidate {i}: {s[0]} of {len(runs)} runs over {TARGET_S:.0f} s, mean slowest {s[1]:.2f} s "
              f"({time.perf_counter() - start:.0f} s){'  <- best' if best[1] == i else ''}", file=sys.stderr,
              flush=True)
    assert best is not None
    print(json.dumps({"best": best[1], **results[best[1]]["fields"]}, default=list))
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=1, default=list) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
