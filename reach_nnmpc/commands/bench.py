"""``reach-nnmpc bench``: benchmarks that print figures. ``bench mpc``: the NNMPC solvers along a closed loop;
``bench control``: the randomised control benchmark (``commands/bench_control.py``, docs/benchmarks.md).

``reach-nnmpc bench mpc [--solver NAME|all] [--steps N] [--json] [--model PATH] [--plot PNG]``

The solvers side by side on the same problems, then the converged reference solve: solve_ms p50/p95/p99/max,
rollouts p50, cost gap p50/p95/max to the converged polish of each answer, the gap p95 to the best cost any row
found, fallbacks (how they are measured:
:mod:`reach_nnmpc.loop.solver_bench`). ``--json`` prints one dict per solver (a list, the reference last, for
``--solver all``; the solver's dict alone for one solver) with the keys ``solver, solve_ms_p50, solve_ms_p95,
solve_ms_p99, solve_ms_max, nfev_p50, cost_gap_p50, cost_gap_p95, cost_gap_max, best_gap_p95, fallbacks`` (plus
the budget).
A PNG of the solve-time and cost-gap distributions is written to ``--plot``.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from reach_nnmpc.commands.bench_control import register_control
from reach_nnmpc.loop.solver_bench import SOLVER_NAMES, bench_solvers, plot, record_states


def register(subparsers: Any, name: str) -> None:
    parser = subparsers.add_parser(name, help="benchmarks (mpc: the NNMPC solvers; control: random cases)",
                                   description=__doc__.splitlines()[0] if __doc__ else None)
    sub = parser.add_subparsers(dest="bench", required=True, metavar="BENCH")
    mpc = sub.add_parser("mpc", help="solve time, evaluations and cost gap per solver along a closed loop",
                         description="NNMPC solvers along a simulated closed loop (MuJoCo arm, paper cases).")
    mpc.add_argument("--solver", default="all", choices=[*SOLVER_NAMES, "all"])
    mpc.add_argument("--steps", type=int, default=120, help="control periods recorded (split over the 2 cases)")
    mpc.add_argument("--model", default="", help="model file (default: the packaged default model)")
    mpc.add_argument("--plot", default="bench-mpc-solve-ms.png", help="PNG of the solve-time distribution ('' = none)")
    mpc.add_argument("--json", action="store_true", help="print JSON only")
    mpc.add_argument("--shaped", action="store_true",
                     help="record the closed loop with reference shaping (the controller's default) instead of steps")
    mpc.set_defaults(func=run)
    register_control(sub)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if getattr(args, "bench", None) != "mpc":
        print("reach-nnmpc bench: choose a benchmark: mpc, control", file=sys.stderr)
        return 2
    if args.steps < 2:
        raise ValueError("--steps must be >= 2")
    from reach_nnmpc.model.modelfile import load_model, packaged_model_path

    model = load_model(args.model or packaged_model_path()).fast
    names = list(SOLVER_NAMES) if args.solver == "all" else [args.solver]
    if not args.json:
        print(f"recording {args.steps} closed-loop problems (MuJoCo arm, wrench + weights cases"
              f"{', shaped reference' if args.shaped else ', step reference'}) ...", flush=True)
    recorded = record_states(model, args.steps, shaped=args.shaped)
    results = bench_solvers(model, names, recorded, None if args.json else lambda m: print(m, flush=True))
    if args.plot:
        plot(results, args.plot)
    public = [{k: v for k, v in r.items() if not k.startswith("_")} for r in results]
    if args.json:
        print(json.dumps(public if len(names) > 1 else public[0], indent=2))
        return 0
    print(f"{'solver':9s} {'ms p50':>7s} {'p95':>6s} {'p99':>6s} {'max':>7s} {'nfev':>5s} {'gap p50':>8s} "
          f"{'gap p95':>8s} {'gap max':>8s} {'best p95':>8s} {'fallbacks':>9s}")
    for r in public:
        print(f"{r['solver']:9s} {r['solve_ms_p50']:7.2f} {r['solve_ms_p95']:6.2f} {r['solve_ms_p99']:6.2f} "
              f"{r['solve_ms_max']:7.2f} {r['nfev_p50']:5.0f} {r['cost_gap_p50']:8.4f} {r['cost_gap_p95']:8.4f} "
              f"{r['cost_gap_max']:8.4f} {r['best_gap_p95']:8.4f} {r['fallbacks']:9d}")
    if args.plot:
        print(f"plot: {args.plot}")
    return 0
