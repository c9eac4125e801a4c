"""``reach-nnmpc bag recover BAG``: finish a bag a logger left unfinished (killed, power cut, full disk)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(subparsers: Any, name: str) -> None:
    parser = subparsers.add_parser(name, help="bag tools: recover an unfinished bag")
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    recover = verbs.add_parser("recover", help="rewrite unfinished .mcap files with summary and footer, fix "
                               "metadata.yaml (rosbags, ros2 bag, Foxglove then open every recovered message)")
    recover.add_argument("bag", type=Path, nargs="+", help="bag directory (metadata.yaml and .mcap files)")
    recover.set_defaults(func=run_recover)


def run_recover(args: argparse.Namespace) -> int:
    from reach_nnmpc.recording.recover import recover_bag

    for bag in args.bag:
        report = recover_bag(bag)  # OSError / ValueError: one line and exit 2 (cli.main)
        for f in report.files:
            state = "rewritten" if f.rewritten else "finished already"
            print(f"{f.path}: {f.messages} messages, {state}")
        print(f"{bag}: metadata.yaml rewritten, {report.message_count} messages in {len(report.files)} file(s)")
    return 0
