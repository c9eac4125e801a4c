"""``reach-nnmpc eval --model MODEL --data BAG...``: one-step and 7-step rollout RMSE per joint, beside baselines.

Bags written by ``reach-nnmpc collect`` carry the payload class they were recorded with (``collect_summary.json``
next to the bag); the report then also holds ``per_class``: the same figures for the bags of each class, and the
table adds one block per class (7-step RMSE of the model beside constant velocity).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any


def register(subparsers: Any, name: str) -> None:
    p = subparsers.add_parser(name, help="evaluate a model file on recorded bags",
                              description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--model", required=True, help="model file (.npz)")
    p.add_argument("--data", required=True, nargs="+", metavar="BAG", help="bag(s) to evaluate on")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--plot", metavar="PNG", help="write a plot")
    p.add_argument("--horizon", type=int, default=7, help="rollout length (default 7, the MPC horizon)")
    p.set_defaults(func=run)


def _json_safe(value: Any) -> Any:
    """NaN and inf are not JSON: null instead (a metric that could not be computed)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return _json_safe(value.tolist())
    return value


def run(args: argparse.Namespace) -> int:
    if args.horizon < 1:
        raise ValueError(f"--horizon must be at least 1 step, got {args.horizon}")
    from reach_nnmpc.model.bag_arrays import DatasetOptions
    from reach_nnmpc.model.dataset import TransitionDataset
    from reach_nnmpc.model.evaluate import evaluate, format_class_table, format_table, plot_report
    from reach_nnmpc.model.modelfile import load_model

    model = load_model(args.model).fast
    data = TransitionDataset.from_bags(args.data, joint_names=model.joint_names,
                                       options=DatasetOptions(dt=model.dt))
    report = evaluate(model, data, horizon=args.horizon)
    report["model"] = args.model
    report["data"] = list(args.data)
    classes: dict[str, list[str]] = {}
    for bag in args.data:
        classes.setdefault(bag_payload_class(bag), []).append(bag)
    if set(classes) != {"unknown"}:
        report["per_class"] = {
            cls: {**evaluate(model, TransitionDataset.from_bags(bags, joint_names=model.joint_names,
                                                                options=DatasetOptions(dt=model.dt)),
                             horizon=args.horizon), "data": bags}
            for cls, bags in sorted(classes.items())}
    if args.plot:
        plot_report(model, data, report, args.plot)
    if args.json:
        json.dump(_json_safe(report), sys.stdout, indent=1, allow_nan=False)
        print()
    else:
        print(format_table(report))
        if "per_class" in report:
            print(format_class_table(report["per_class"]))
        if args.plot:
            print(f"plot: {args.plot}")
    return 0


def bag_payload_class(bag: str) -> str:
    """The payload class ``collect`` recorded next to a bag (directory or .mcap inside it), else ``"unknown"``."""
    path = Path(bag)
    for candidate in (path / "collect_summary.json", path.parent / "collect_summary.json"):
        if candidate.is_file():
            try:
                summary = json.loads(candidate.read_text("utf-8"))
            except (OSError, ValueError):
                return "unknown"
            value = summary.get("payload_class") or summary.get("payload")
            return str(value) if value else "unknown"
    return "unknown"
