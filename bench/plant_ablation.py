"""The same benchmark cases with one plant parameter replaced: which part of the plant makes a case fail
(docs/tuning.md, round 8).

    .venv/bin/python bench/plant_ablation.py --seed 35 --cases 37,74,79,87,179 \\
        [--set '{"viscous_friction": 0.36}' --joint B] [--set '{"supply_voltage": 200}'] \\
        [--config '{"delay_steps": 1, "delay_fraction": 0.0}']

Runs each listed case of a TRAINING seed's draw as ``reach-nnmpc bench control`` does (same draw, controller, loop
and timing), on its own plant or on that plant with the ``--set`` fields replaced: a per-joint field (friction,
armature, dead-band, …) for ``--joint`` alone, a scalar field (supply voltage, water density) as it is. Prints per
case the settling time of each joint (None: not settled), the largest |q̇| over the last second and whether the
case succeeded and stalled, the benchmark's own criteria.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from typing import Any

import numpy as np

from reach_nnmpc.loop.bench_cases import TRAINING_SEEDS, BenchCase, draw_cases
from reach_nnmpc.loop.benchmark import STALL_WINDOW_S, ControllerSpec, build_policy, case_metrics, run_case
from reach_nnmpc.mpc.config import MPCConfig, fields_from_json
from reach_nnmpc.sim.params import ArmParams

JOINTS = "EDCB"


def modified_params(params: ArmParams, fields: dict[str, Any], joint: str | None) -> ArmParams:
    """``params`` with ``fields`` replaced: per-joint (4-tuple) fields only at ``joint``, scalars as given."""
    changes: dict[str, Any] = {}
    for name, value in fields.items():
        current = getattr(params, name)  # AttributeError names an unknown field
        if isinstance(current, tuple) and len(current) == len(JOINTS):
            if joint is None:
                raise ValueError(f"{name} is per joint: say which with --joint")
            values = list(current)
            values[JOINTS.index(joint)] = float(value)
            changes[name] = tuple(values)
        else:
            changes[name] = float(value)
    return replace(params, **changes)


def run_modified(case: BenchCase, params: ArmParams, config: MPCConfig) -> dict[str, Any]:
    res = run_case(case, build_policy(case, ControllerSpec("nnmpc", "nnmpc", config)), config, params=params)
    metrics = case_metrics(res, config.u_min, config.u_max)
    t = res.t - res.t[0]
    tail = t >= t[-1] - STALL_WINDOW_S
    return {"settle_per_joint_s": metrics["settle_per_joint_s"], "success": metrics["success"],
            "stall": metrics["stall"], "tail_peak_speed": np.abs(res.dq[tail]).max(axis=0).round(3).tolist()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0] if __doc__ else None)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--cases", required=True, help="comma-separated indices in the seed's draw")
    ap.add_argument("--set", default="{}", help="JSON object of ArmParams fields to replace")
    ap.add_argument("--joint", choices=list(JOINTS), default=None, help="the joint a per-joint field is set for")
    ap.add_argument("--config", default="{}", help="JSON object of MPCConfig fields over the packaged defaults")
    args = ap.parse_args(argv)
    if args.seed not in TRAINING_SEEDS:
        ap.error(f"--seed must be a training seed ({TRAINING_SEEDS.start}-{TRAINING_SEEDS.stop - 1})")
    indices = [int(i) for i in args.cases.split(",")]
    fields = json.loads(args.set)
    config = MPCConfig(**fields_from_json(json.loads(args.config)))
    cases, _ = draw_cases(args.seed, max(indices) + 1, config.u_min, config.u_max, False)
    for i in indices:
        case = cases[i]
        out = run_modified(case, modified_params(case.params(), fields, args.joint), config)
        settle = " ".join("None" if s is None else f"{s:.2f}" for s in out["settle_per_joint_s"])
        print(f"case {i} ({case.payload_class}): settling [s] {settle}; tail peak |q̇| [rad/s] "
              f"{out['tail_peak_speed']}; success {out['success']}, stall {out['stall']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
