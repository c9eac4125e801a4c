"""Several NNMPC configurations on the same benchmark cases (a quick comparison; training seeds for choices).

    MPLBACKEND=Agg nice -n 5 .venv/bin/python bench/compare_configs.py --seed 11 --cases 40 --workers 2 \\
        --variants '{"base": {}, "no estimate": {"disturbance_estimate": false}}' [--base-motion] [--out x.json]

Each variant is a JSON object of MPCConfig fields over the packaged defaults (``"adaptation": true`` turns the
weight adaptation on). Prints one summary line per variant (success, stalls, overshoot p50/p90, IAE, settle p90,
solve p50/p99) as each finishes; ``--out`` keeps the per-case figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from reach_nnmpc.loop.bench_cases import draw_cases
from reach_nnmpc.loop.bench_report import summarize_group
from reach_nnmpc.loop.benchmark import ControllerSpec, run_tasks
from reach_nnmpc.mpc.config import MPCConfig, fields_from_json


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0] if __doc__ else None)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--cases", type=int, default=40)
    ap.add_argument("--variants", required=True)
    ap.add_argument("--base-motion", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--bound-from", default="", help="variant whose torque bounds draw the cases (default: first)")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--plot", type=Path, default=None, help="bar charts per variant and payload class")
    ap.add_argument("--markdown", action="store_true", help="print a markdown table at the end")
    args = ap.parse_args(argv)
    text = Path(args.variants).read_text(encoding="utf-8") if args.variants.endswith(".json") else args.variants
    variants: dict[str, dict[str, Any]] = json.loads(text)
    specs = []
    for name, changes in variants.items():
        changes = dict(changes)
        adaptation = bool(changes.pop("adaptation", False))
        config = MPCConfig(**fields_from_json(changes))
        specs.append(ControllerSpec(name, "nnmpc", config, adaptation=adaptation))
    bound = next(s for s in specs if s.name == args.bound_from) if args.bound_from else specs[0]
    cases, stats = draw_cases(args.seed, args.cases, bound.config.u_min, bound.config.u_max, args.base_motion)
    out: dict[str, Any] = {"seed": args.seed, "cases": args.cases, "base_motion": args.base_motion,
                           "variants": variants, "rejected": stats.rejected, "results": {}}
    for spec in specs:
        start = time.perf_counter()
        runs: dict[int, dict[str, Any]] = {}
        solve: list[float] = []
        for index, _name, metrics, solve_ms in run_tasks(cases, [spec], args.duration, args.workers):
            runs[index] = metrics
            solve.extend(solve_ms)
        ordered = [runs[c.index] for c in cases]
        s = summarize_group(ordered, solve)
        per_class = {cls: summarize_group([r for r, c in zip(ordered, cases, strict=True) if c.payload_class == cls],
                                          []) for cls in sorted({c.payload_class for c in cases})}
        out["results"][spec.name] = {"summary": s, "per_class": per_class, "runs": ordered,
                                     "classes": [c.payload_class for c in cases]}
        print(f"{spec.name:28s} success {s['success']:3d}/{s['cases']} stalls {s['stalls']:3d} "
              f"overshoot p50/p90 {s['overshoot_pct_p50']:.1f}/{s['overshoot_pct_p90']:.1f} % "
              f"IAE {s['iae_mean']:.3f} settle p90 {s['settle_s_p90']} at bound {s['at_bound_fraction_mean']:.3f} "
              f"solve p50/p99 {s['solve_ms_p50']:.1f}/{s['solve_ms_p99']:.1f} ms fallbacks {s['fallbacks']} "
              f"({time.perf_counter() - start:.0f} s)", flush=True)
        if args.out is not None:
            args.out.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    if args.markdown:
        print(markdown(out["results"]))
    if args.plot is not None:
        plot(out["results"], args.plot, f"seed {args.seed}, {len(cases)} cases"
             f"{', moving base' if args.base_motion else ''}")
    return 0


def markdown(results: dict[str, Any]) -> str:
    lines = ["| variant | success | stalls | overshoot p50 / p90 | settle p50 / p90 [s] | IAE [rad·s] "
             "| solve p50 / p99 [ms] | fallbacks |", "|---|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        s = r["summary"]

        def f(v: float | None, spec: str = ".2f") -> str:
            return ">5" if v is None else format(v, spec)

        lines.append(f"| {name} | {s['success']}/{s['cases']} ({100 * s['success_rate']:.0f} %) | {s['stalls']} | "
                     f"{s['overshoot_pct_p50']:.1f} / {s['overshoot_pct_p90']:.1f} % | {f(s['settle_s_p50'])} / "
                     f"{f(s['settle_s_p90'])} | {s['iae_mean']:.3f} | {s['solve_ms_p50']:.1f} / "
                     f"{s['solve_ms_p99']:.1f} | {s['fallbacks']} |")
    return "\n".join(lines)


def plot(results: dict[str, Any], png: Path, title: str) -> None:
    import matplotlib.pyplot as plt
    import numpy as np

    names = list(results)
    classes = list(next(iter(results.values()))["per_class"])
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.2))
    width = 0.8 / max(1, len(names))
    x = np.arange(len(classes) + 1)
    for i, name in enumerate(names):
        groups = [results[name]["per_class"][c] for c in classes] + [results[name]["summary"]]
        for ax, key, scale in zip(axes, ("success_rate", "stalls", "overshoot_pct_p90", "iae_mean"),
                                  (100.0, 1.0, 1.0, 1.0), strict=True):
            ax.bar(x + i * width, [(g[key] or 0.0) * scale for g in groups], width, label=name)
    for ax, label in zip(axes, ("success [%]", "stalls", "overshoot p90 [%]", "IAE mean [rad·s]"), strict=True):
        ax.set_xticks(x + width * (len(names) - 1) / 2, [*classes, "all"])
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
