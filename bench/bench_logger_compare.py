"""The logger's throughput before and after a change, measured in alternation on the same machine.

    nice -n 5 .venv/bin/python bench/bench_logger_compare.py --before 0af64b7 [--rounds 3]

The tree of ``--before`` (a commit) is exported to a temporary directory; each round runs ``bench/bench_logger.py``
(this tree's script, so both are measured the same way) once against that tree's package and once against this
one, so a change in the machine's load hits both alike. Reported per side: the logger_node's sustained rate under a
publishing burst (end to end: publisher process → DDS → logger_node → bag, counted in the bag), BagWriter alone,
and the messages lost at the stack's load; with the load average at each run. Results go to
bench/results/logger_before_after.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def _export(commit: str, into: Path) -> Path:
    archive = into / "before.tar"
    subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(archive), commit], check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(into / "tree", filter="data")
    return into / "tree"


def _run(tree: Path, output: Path) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    load = os.getloadavg()[0]
    subprocess.run([sys.executable, str(ROOT / "bench" / "bench_logger.py"), "--output", str(output)], cwd=tree,
                   env=env, check=True, capture_output=True, text=True)
    result = json.loads(output.read_text())
    node = result["logger_node"]
    return {"sustained_messages_per_s": node["sustained_messages_per_s"],
            "burst_publish_rate": node["burst_publish_rate"], "stack_lost": node["stack_lost"],
            "bag_writer_messages_per_s": result["bag_writer"]["messages_per_s"], "load_average_1min": round(load, 2)}


def _summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    rates = [r["sustained_messages_per_s"] for r in runs]
    return {"sustained_median": statistics.median(rates), "sustained_min": min(rates), "sustained_max": max(rates),
            "stack_lost_total": sum(r["stack_lost"] for r in runs), "runs": runs}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--before", required=True, help="the commit to compare with")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--output", type=Path, default=ROOT / "bench" / "results" / "logger_before_after.json")
    args = parser.parse_args()
    before: list[dict[str, Any]] = []
    after: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        tree = _export(args.before, tmp)
        for k in range(args.rounds):
            before.append(_run(tree, tmp / f"before_{k}.json"))
            after.append(_run(ROOT, tmp / f"after_{k}.json"))
            print(f"[round {k + 1}/{args.rounds}] before {before[-1]['sustained_messages_per_s']} msg/s, "
                  f"after {after[-1]['sustained_messages_per_s']} msg/s (load {after[-1]['load_average_1min']})",
                  file=sys.stderr)
    results = {"before_commit": args.before, "cpus": os.cpu_count(), "before": _summary(before),
               "after": _summary(after)}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps({side: {k: v for k, v in results[side].items() if k != "runs"} for side in ("before", "after")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
