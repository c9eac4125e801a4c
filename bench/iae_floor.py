"""How low the control benchmark's IAE can go, beside a result file's controllers (docs/benchmarks.md §Rounds 12–19).

    MPLBACKEND=Agg .venv/bin/python bench/iae_floor.py --results bench/results/control_validation.json \\
        [--out bench/results/iae_floor.json]

For each case of a ``reach-nnmpc bench control --json`` result, the IAE of a race at the packaged configuration's
torque bound that stops dead at the target (``reach_nnmpc/loop/iae_floor.py``: a floor no controller with that
bound reaches, an estimate rather than a strict bound). Prints the floor's mean over the cases beside each
controller's mean IAE in the result file and the share of cases where the IAE target (``--target`` × the PID's IAE)
lies below the floor.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from reach_nnmpc.loop.bench_cases import draw_cases
from reach_nnmpc.loop.iae_floor import race_iae
from reach_nnmpc.mpc.config import MPCConfig


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0] if __doc__ else None)
    ap.add_argument("--results", type=Path, required=True, help="JSON of reach-nnmpc bench control --json")
    ap.add_argument("--target", type=float, default=0.7, help="IAE target as a fraction of the PID's")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    result = json.loads(args.results.read_text(encoding="utf-8"))
    config = MPCConfig()
    u_bound = np.minimum(np.abs(config.u_min), np.abs(config.u_max))
    cases, _ = draw_cases(result["seed"], result["cases_requested"], config.u_min, config.u_max,
                          bool(result["base_motion"]))
    recorded = {c["index"]: c for c in result["cases"]}
    rows: list[dict[str, Any]] = []
    for case in cases:
        entry = recorded[case.index]
        if list(case.target) != entry["target"]:
            raise SystemExit(f"case {case.index} differs from the result file's: another code version drew it")
        iae = {name: r["iae"] for name, r in entry["results"].items()}
        rows.append({"index": case.index, "payload_class": case.payload_class, "floor": race_iae(case, u_bound),
                     "iae": iae})
        print(".", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    floor = np.array([r["floor"] for r in rows])
    print(f"{len(rows)} cases of seed {result['seed']}{' (moving base)' if result['base_motion'] else ''}: "
          f"race floor mean {floor.mean():.3f} rad·s (median {np.median(floor):.3f})")
    summary: dict[str, Any] = {"cases": len(rows), "floor_mean": float(floor.mean())}
    for name in rows[0]["iae"]:
        iae = np.array([r["iae"][name] for r in rows])
        ratio = iae / floor
        summary[name] = {"iae_mean": float(iae.mean()), "ratio_to_floor_p50": float(np.median(ratio))}
        print(f"  {name:6s} IAE mean {iae.mean():.3f}; IAE / floor median {np.median(ratio):.2f} "
              f"(p10 {np.percentile(ratio, 10):.2f}, p90 {np.percentile(ratio, 90):.2f})")
    if "pid" in rows[0]["iae"]:
        goal = args.target * np.array([r["iae"]["pid"] for r in rows])
        below = int((goal < floor).sum())
        summary["target_below_floor"] = below
        print(f"  {args.target} × the PID's IAE: mean {goal.mean():.3f}; below the floor in {below} of {len(rows)} "
              f"cases; the floor is {floor.mean() / goal.mean():.0%} of the target's mean")
    if args.out is not None:
        args.out.write_text(json.dumps({"source": str(args.results), "summary": summary, "cases": rows}, indent=1)
                            + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
