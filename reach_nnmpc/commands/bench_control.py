"""``reach-nnmpc bench control``: the randomised control benchmark (docs/benchmarks.md).

``reach-nnmpc bench control --cases N --seed S [--controller nnmpc|pid|all] [--base-motion] [--workers K] [--json]
[--plot PNG]``: draws N feasible cases from seed S (``loop/bench_cases.py``), runs each controller on each in the
tier-2 closed loop with the ROS loop's timing (``loop/benchmark.py``) and reports per controller and payload class.
Training seeds are 1–999, validation seeds 1000–1999: tune on the first, report on the second.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

CONTROLLERS = ("nnmpc", "pid")


def register_control(sub: Any) -> None:
    p = sub.add_parser("control", help="randomised control benchmark: random payloads, plants, mounts, steps",
                       description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--cases", type=int, required=True, metavar="N", help="number of (feasible) cases to draw")
    p.add_argument("--seed", type=int, required=True, metavar="S",
                   help="case seed: 1-999 training, 1000-1999 validation (docs/benchmarks.md)")
    p.add_argument("--controller", default="all", choices=[*CONTROLLERS, "all"])
    p.add_argument("--base-motion", action="store_true", help="draw a vehicle motion per case (docs/physics.md §6.2)")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), metavar="K",
                   help="worker processes (default: 2 or the number of cores); results do not depend on it")
    p.add_argument("--duration", type=float, default=5.0, help="seconds per run (default 5)")
    p.add_argument("--model", default="", help="NNMPC model file for every case (default: the packaged default "
                   "model of each case's mount)")
    p.add_argument("--json", action="store_true", help="print one JSON object (every case, its draw and figures)")
    p.add_argument("--plot", default="", metavar="PNG", help="write success by class and the settling distribution")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_control)


def controller_specs(names: list[str], model_path: str) -> list[Any]:
    from reach_nnmpc.loop.benchmark import ControllerSpec
    from reach_nnmpc.mpc.config import MPCConfig
    from reach_nnmpc.mpc.pid import load_pid_config

    config = MPCConfig()
    specs = []
    for name in names:
        if name == "pid":
            gains, feedforward = load_pid_config(config)
            specs.append(ControllerSpec("pid", "pid", config, pid_gains=gains, gravity_feedforward=feedforward))
        else:
            specs.append(ControllerSpec(name, "nnmpc", config, model_path=model_path))
    return specs


def run_control(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from reach_nnmpc.loop.bench_cases import draw_cases, split_of
    from reach_nnmpc.loop.bench_report import format_table, plot, report_json, summarize
    from reach_nnmpc.loop.benchmark import run_tasks

    if args.cases < 1:
        raise ValueError("--cases must be >= 1")
    if args.workers < 1:
        raise ValueError("--workers must be >= 1")
    if not args.duration >= 3.5:
        raise ValueError("--duration must be >= 3.5 s (success is judged at 3 s, stalls over the last second)")
    if args.model and not os.path.isfile(args.model):
        raise ValueError(f"--model {args.model!r}: no such file")
    names = list(CONTROLLERS) if args.controller == "all" else [args.controller]
    specs = controller_specs(names, args.model)
    bound = specs[0].config
    split = split_of(args.seed)
    if not args.json or not args.no_progress:
        print(f"bench control: seed {args.seed} ({split} split), {args.cases} cases x {', '.join(names)}, "
              f"{'moving base' if args.base_motion else 'fixed base'}, {args.workers} worker(s)", file=sys.stderr)
    cases, stats = draw_cases(args.seed, args.cases, bound.u_min, bound.u_max, args.base_motion)
    results: dict[tuple[int, str], dict[str, Any]] = {}
    solve: dict[tuple[int, str], list[float]] = {}
    with tqdm(total=len(cases) * len(specs), unit="run", file=sys.stderr, disable=args.no_progress,
              mininterval=1.0, desc="bench control", dynamic_ncols=True) as bar:
        for index, name, metrics, solve_ms in run_tasks(cases, specs, args.duration, args.workers):
            results[(index, name)] = metrics
            solve[(index, name)] = solve_ms
            bar.update(1)
    summary = summarize(cases, results, solve, names)
    title = (f"bench control, seed {args.seed} ({split}), {len(cases)} cases, "
             f"{'moving base' if args.base_motion else 'fixed base'}")
    if args.plot:
        plot(summary, cases, results, args.plot, args.duration, title)
    report = report_json(cases, stats, results, summary, specs, seed=args.seed, cases_requested=args.cases,
                         duration=args.duration, base_motion=args.base_motion)
    if args.json:
        print(json.dumps(report, indent=1))
        return 0
    print(title)
    print(f"draws: {len(cases)} accepted, {stats.total} rejected ({stats.rejected['static_torque']} static torque "
          f"over 70 % of the delivered bound, {stats.rejected['lift']} beyond the 2 kg lift)")
    print(format_table(summary, args.duration))
    if args.plot:
        print(f"plot: {args.plot}")
    return 0
