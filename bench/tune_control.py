"""Random search of the NNMPC's defaults on the control benchmark's TRAINING seeds (docs/tuning.md).

    MPLBACKEND=Agg nice -n 5 .venv/bin/python bench/tune_control.py --candidates 30 --cases 40 --seed 11 \\
        --workers 2 --out bench/results/tune_control.json --plot bench/results/tune_control.png

Each candidate is a base configuration (``--base``: a JSON object of MPCConfig fields over the packaged defaults)
with the searched fields (``SEARCH``) multiplied by log-uniform factors — one factor per field, or per joint for
the per-joint fields listed in ``PER_JOINT`` — drawn from ``--search-seed``; candidate 0 is the base itself. Every
candidate runs on the same ``--cases`` cases of the training seed ``--seed`` (1–999 only: validation seeds are for
reporting, never for choosing) in the tier-2 loop with the ROS loop's timing (``loop/benchmark.py``). Score
(lower is better), per candidate, over the ``--cases`` fixed-base and ``--motion-cases`` moving-base cases:

    stalls + (cases − successes) + overshoot p90 / 10 % + IAE mean / IAE mean of the base

(a stall or a failed case weighs as much as 10 % of overshoot p90; IAE relative to the base). The JSON holds every
candidate's fields, figures and per-case results; ``--plot`` shows success and stalls against the score. Progress
goes to stderr, one line per candidate. ``--confirm K`` re-runs the K best on ``--confirm-seed`` (another training
seed, ``--confirm-cases`` cases) so that the winner is not a lucky draw of one case set.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from reach_nnmpc.loop.bench_cases import TRAINING_SEEDS, BenchCase, draw_cases
from reach_nnmpc.loop.bench_report import summarize_group
from reach_nnmpc.loop.benchmark import ControllerSpec, run_tasks
from reach_nnmpc.mpc.config import MPCConfig, fields_from_json

SEARCH: dict[str, float] = {
    "q1": 3.0, "q2": 3.0, "r": 3.0, "p": 3.0,
    "disturbance_process_std": 4.0, "disturbance_integral_gain": 4.0,
}
"""Field → the largest factor (×/÷) a candidate may apply."""
PER_JOINT = ("q1", "q2", "r", "disturbance_integral_gain", "shaping_rate")
"""Fields searched with one factor per joint; the others with one factor for all joints."""


def candidate(base: MPCConfig, rng: np.random.Generator, search: dict[str, float]) -> dict[str, Any]:
    changes: dict[str, Any] = {}
    for name, span in search.items():
        value = np.asarray(getattr(base, name), dtype=float)
        k = value.size if name in PER_JOINT else 1
        factor = np.exp(rng.uniform(-np.log(span), np.log(span), k))
        scaled = value * factor
        if value.ndim == 0:  # a scalar field
            changes[name] = float(f"{float(scaled[0]):.4g}")
        else:
            changes[name] = tuple(float(f"{v:.4g}") for v in np.broadcast_to(scaled, value.shape))
    return changes


def evaluate(cases: list[BenchCase], config: MPCConfig, workers: int, duration: float,
             adaptation: bool = False) -> dict[str, Any]:
    spec = ControllerSpec("nnmpc", "nnmpc", config, adaptation=adaptation)
    runs: dict[int, dict[str, Any]] = {}
    solve: list[float] = []
    for index, _name, metrics, solve_ms in run_tasks(cases, [spec], duration, workers):
        runs[index] = metrics
        solve.extend(solve_ms)
    ordered = [runs[c.index] for c in cases]
    summary = summarize_group(ordered, solve)
    return {"summary": summary, "runs": ordered}


def score(summary: dict[str, Any], iae_base: float) -> float:
    overshoot = summary["overshoot_pct_p90"] if summary["overshoot_pct_p90"] is not None else 1e3
    return float(summary["stalls"] + (summary["cases"] - summary["success"]) + overshoot / 10.0
                 + summary["iae_mean"] / iae_base)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0] if __doc__ else None)
    ap.add_argument("--candidates", type=int, default=30)
    ap.add_argument("--cases", type=int, default=40)
    ap.add_argument("--motion-cases", type=int, default=0, help="extra cases of the same seed with a moving base")
    ap.add_argument("--seed", type=int, default=11, help="training seed of the cases (1-999)")
    ap.add_argument("--search-seed", type=int, default=0)
    ap.add_argument("--base", default="{}", help="JSON object of MPCConfig fields over the packaged defaults")
    ap.add_argument("--search", default="", help="JSON object field -> span, replacing SEARCH")
    ap.add_argument("--climb", action="store_true",
                    help="perturb the best candidate so far (a hill climb) instead of the base every time")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--confirm", type=int, default=0, metavar="K")
    ap.add_argument("--confirm-seed", type=int, default=12)
    ap.add_argument("--confirm-cases", type=int, default=80)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--plot", type=Path, default=None)
    args = ap.parse_args(argv)
    for seed in (args.seed, args.confirm_seed):
        if seed not in TRAINING_SEEDS:
            raise SystemExit(f"seed {seed} is not a training seed (1-999): validation seeds are never tuned on")
    names = {f.name for f in fields(MPCConfig)}
    base_changes = json.loads(args.base)
    unknown = set(base_changes) - names
    if unknown:
        raise SystemExit(f"--base: unknown MPCConfig fields {sorted(unknown)}")
    base = MPCConfig(**fields_from_json(base_changes))
    search = json.loads(args.search) if args.search else SEARCH
    cases, _ = draw_cases(args.seed, args.cases, base.u_min, base.u_max)
    if args.motion_cases:
        moving, _ = draw_cases(args.seed, args.motion_cases, base.u_min, base.u_max, base_motion=True)
        cases += [replace(c, index=args.cases + c.index) for c in moving]  # distinct indices for the runner
    rng = np.random.default_rng(args.search_seed)
    results: list[dict[str, Any]] = []
    iae_base = 1.0
    for i in range(args.candidates):
        if i == 0:
            changes: dict[str, Any] = {}
        elif args.climb:
            best = min(results, key=lambda e: e["score"])
            changes = {**best["changes"], **candidate(base.replace(**best["changes"]), rng, search)}
        else:
            changes = candidate(base, rng, search)
        config = base.replace(**changes)
        figures = evaluate(cases, config, args.workers, args.duration)
        s = figures["summary"]
        if i == 0:
            iae_base = s["iae_mean"]
        entry = {"candidate": i, "changes": changes, "score": score(s, iae_base), "summary": s,
                 "runs": figures["runs"]}
        results.append(entry)
        print(f"[{i + 1}/{args.candidates}] score {entry['score']:.2f} success {s['success']}/{s['cases']} "
              f"stalls {s['stalls']} overshoot p90 {s['overshoot_pct_p90']} IAE {s['iae_mean']:.3f} "
              f"{json.dumps(changes)}", file=sys.stderr, flush=True)
        _write(args.out, args, base_changes, results, [])
    ranked = sorted(results, key=lambda e: e["score"])
    confirmed: list[dict[str, Any]] = []
    if args.confirm:
        more, _ = draw_cases(args.confirm_seed, args.confirm_cases, base.u_min, base.u_max)
        if args.motion_cases:
            moving, _ = draw_cases(args.confirm_seed, args.confirm_cases // 2, base.u_min, base.u_max, True)
            more += [replace(c, index=args.confirm_cases + c.index) for c in moving]
        for entry in ranked[: args.confirm]:
            figures = evaluate(more, base.replace(**entry["changes"]), args.workers, args.duration)
            s = figures["summary"]
            confirmed.append({"candidate": entry["candidate"], "changes": entry["changes"],
                              "score": score(s, iae_base), "summary": s})
            print(f"confirm #{entry['candidate']}: success {s['success']}/{s['cases']} stalls {s['stalls']} "
                  f"overshoot p90 {s['overshoot_pct_p90']} IAE {s['iae_mean']:.3f}", file=sys.stderr, flush=True)
            _write(args.out, args, base_changes, results, confirmed)
    if args.plot is not None:
        _plot(results, args.plot)
    best = min(confirmed, key=lambda e: e["score"]) if confirmed else ranked[0]
    print(json.dumps({"best": best["candidate"], "changes": best["changes"], "summary": best["summary"]}, indent=1))
    return 0


def _write(path: Path, args: argparse.Namespace, base: dict[str, Any], results: list[dict[str, Any]],
           confirmed: list[dict[str, Any]]) -> None:
    out = {"seed": args.seed, "cases": args.cases, "search_seed": args.search_seed, "base": base,
           "search": json.loads(args.search) if args.search else SEARCH, "duration_s": args.duration,
           "candidates": results, "confirm_seed": args.confirm_seed, "confirmed": confirmed}
    path.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")


def _plot(results: list[dict[str, Any]], png: Path) -> None:
    import matplotlib.pyplot as plt

    scores = [e["score"] for e in results]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for ax, key, label in zip(axes, ("success", "stalls", "overshoot_pct_p90"),
                              ("successes", "stalls", "overshoot p90 [%]"), strict=True):
        ax.scatter(scores, [e["summary"][key] or 0 for e in results], s=14)
        ax.scatter(scores[:1], [results[0]["summary"][key] or 0], color="red", label="base")
        ax.set_xlabel("score (lower is better)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(f"NNMPC random search, {len(results)} candidates, {results[0]['summary']['cases']} training cases")
    fig.tight_layout()
    fig.savefig(png, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
