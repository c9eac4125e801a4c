"""Tuning of the PID baseline on the control benchmark's training seeds (docs/benchmarks.md, docs/tuning.md).

    MPLBACKEND=Agg nice -n 5 .venv/bin/python bench/tune_pid.py --seed 1 --cases 80 --candidates 100 \
        --out bench/results/tune_pid.json
    MPLBACKEND=Agg nice -n 5 .venv/bin/python bench/tune_pid.py --seed 1 --cases 80 --candidates 60 \
        --sigma 0.25 0.08 --search-seed 1 --start bench/results/tune_pid.json --out bench/results/tune_pid_2.json \
        --write

Cases are drawn from a training seed (1-999; validation seeds are refused) exactly as ``reach-nnmpc bench control``
draws them, and every candidate runs on the same cases. The search: candidate 0 is the current
``reach_nnmpc/data/pid.yaml`` (or, with ``--start``, the best of an earlier round); then, per candidate, the best so
far with every gain multiplied by a log-normal factor (σ shrinking over the search, ``--sigma``) and, with
probability 0.2 each, the anti-windup scheme and the unloaded-gravity feed-forward switched. Score (higher is
better), in the benchmark's figures: success rate − stall rate − (IAE mean)/10 − max(0, overshoot p90 − 10 %)/100.
``--write`` stores the best candidate in ``reach_nnmpc/data/pid.yaml`` (with the command it was chosen by and its
score). Progress: one line per candidate on stderr; the JSON holds every candidate and its figures.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import time
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from reach_nnmpc.loop.bench_cases import draw_cases, split_of
from reach_nnmpc.loop.bench_report import summarize_group
from reach_nnmpc.loop.benchmark import ControllerSpec, run_task, worker_init
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.pid import PID_FILE, PIDConfig, load_pid_config, pid_config_from_dict

DURATION_S = 5.0


def score(figures: dict[str, Any]) -> float:
    n = max(figures["cases"], 1)
    overshoot = figures["overshoot_pct_p90"] if figures["overshoot_pct_p90"] is not None else 100.0
    return (figures["success"] / n - figures["stalls"] / n - figures["iae_mean"] / 10.0
            - max(0.0, overshoot - 10.0) / 100.0)


def perturb(best: PIDConfig, rng: np.random.Generator, sigma: float) -> PIDConfig:
    def gains(values: tuple[float, ...]) -> tuple[float, ...]:
        return tuple(float(v * np.exp(rng.normal(0.0, sigma))) for v in values)

    anti_windup = best.anti_windup
    if rng.random() < 0.2:
        anti_windup = "back_calculation" if anti_windup == "clamp" else "clamp"
    feedforward = (not best.gravity_feedforward) if rng.random() < 0.2 else best.gravity_feedforward
    tracking = float(np.clip(best.tracking_time * np.exp(rng.normal(0.0, sigma)), 0.02, 2.0))
    return replace(best, kp=gains(best.kp), ki=gains(best.ki), kd=gains(best.kd), anti_windup=anti_windup,
                   tracking_time=tracking, gravity_feedforward=feedforward)


def evaluate(pool: Any, cases: list[Any], candidate: PIDConfig, config: MPCConfig) -> dict[str, Any]:
    spec = ControllerSpec("pid", "pid", config, pid_gains=candidate.gains(config),
                          gravity_feedforward=candidate.gravity_feedforward)
    runs = [metrics for _, _, metrics, _ in pool.map(run_task, [(case, spec, DURATION_S) for case in cases])]
    return summarize_group(runs, [])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1, help="training seed (1-999)")
    parser.add_argument("--cases", type=int, default=80)
    parser.add_argument("--candidates", type=int, default=120)
    parser.add_argument("--search-seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="bench/results/tune_pid.json")
    parser.add_argument("--sigma", type=float, nargs=2, default=(0.5, 0.15), metavar=("FIRST", "LAST"),
                        help="log-normal σ of the gain perturbations, shrinking from FIRST to LAST")
    parser.add_argument("--start", default="", help="start from the best of an earlier --out JSON (a second round)")
    parser.add_argument("--write", action="store_true", help=f"store the best in reach_nnmpc/data/{PID_FILE}")
    args = parser.parse_args()
    if split_of(args.seed) != "training":
        print(f"tune_pid: seed {args.seed} is not a training seed (1-999): refusing to tune on it", file=sys.stderr)
        return 2
    config = MPCConfig()
    cases, stats = draw_cases(args.seed, args.cases, config.u_min, config.u_max)
    rng = np.random.default_rng(args.search_seed)
    history: list[dict[str, Any]] = []
    best = load_pid_config()
    if args.start:
        best = pid_config_from_dict(json.loads(Path(args.start).read_text("utf-8"))["best"], args.start)
    best_score = -np.inf
    started = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(args.workers, initializer=worker_init) as pool:
        for k in range(args.candidates):
            first, last = args.sigma
            sigma = first + (last - first) * k / max(args.candidates - 1, 1)
            candidate = best if k == 0 else perturb(best, rng, sigma)
            figures = evaluate(pool, cases, candidate, config)
            value = score(figures)
            history.append({"candidate": k, "score": value, "config": candidate.as_dict(), "figures": figures})
            if value > best_score:
                best, best_score = candidate, value
            print(f"[{k + 1}/{args.candidates}] score {value:+.3f} (best {best_score:+.3f}) success "
                  f"{figures['success']}/{figures['cases']} stalls {figures['stalls']} IAE {figures['iae_mean']:.3f} "
                  f"overshoot p90 {figures['overshoot_pct_p90']} {candidate.anti_windup} "
                  f"ff={candidate.gravity_feedforward} ({time.perf_counter() - started:.0f} s)",
                  file=sys.stderr, flush=True)
    result = {"seed": args.seed, "split": "training", "cases": args.cases, "rejected": stats.rejected,
              "candidates": args.candidates, "search_seed": args.search_seed, "sigma": list(args.sigma),
              "start": args.start or f"reach_nnmpc/data/{PID_FILE}", "best": best.as_dict(),
              "best_score": best_score, "history": history}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    print(json.dumps({"best": best.as_dict(), "best_score": best_score}, indent=1))
    if args.write:
        target = Path(str(resources.files("reach_nnmpc").joinpath("data", PID_FILE)))
        data = {**best.as_dict(), "tuning": f"bench/tune_pid.py --seed {args.seed} --cases {args.cases} "
                f"--candidates {args.candidates} --search-seed {args.search_seed} --sigma {args.sigma[0]} "
                f"{args.sigma[1]}{' --start ' + args.start if args.start else ''}: score {best_score:.3f}"}
        target.write_text(HEADER + yaml.safe_dump(data, sort_keys=False, width=118, default_flow_style=None),
                          encoding="utf-8")
        print(f"wrote {target}", file=sys.stderr)
    return 0


HEADER = """\
# The PID baseline (reach_nnmpc/mpc/pid.py), as the nnmpc_node (controller: pid) and the control benchmark run it.
# Written by bench/tune_pid.py on the benchmark's training seeds; reported on validation seeds (docs/benchmarks.md).
# kp [N·m/rad], ki [N·m/(rad·s)], kd [N·m·s/rad] per joint E, D, C, B; anti_windup: clamp | back_calculation;
# tracking_time [s] (back-calculation only); gravity_feedforward: add the unloaded nominal arm's static torque.
"""


if __name__ == "__main__":
    sys.exit(main())
