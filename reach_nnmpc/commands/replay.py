"""``reach-nnmpc replay BAG [--check] [--controller] [--json]``: a recorded bag through the real driver (and NNMPC).

The driver replay feeds the bag's serial capture to SerialLink + ArmClient + DriverLoop through the ``replay://``
port in lockstep and compares every write, state, applied torque and counter with the recording; the controller
replay (``--controller``) checks every recorded solve of the NNMPC against its recorded configuration, memory and
inputs (``reach_nnmpc.replay.driver`` and ``reach_nnmpc.replay.controller`` say how, and with what tolerance).
``--check``: exit 1 when the driver replay shows any difference or the controller replay is not within its
tolerance, or when the bag was cut short (a truncated file: only part of it could be compared) unless
``--allow-truncated``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def register(subparsers: Any, name: str) -> None:
    parser = subparsers.add_parser(name, help="replay a recorded bag through the driver (and the NNMPC); report "
                                   "every difference from the recording")
    parser.add_argument("bag", type=Path, help="bag directory (metadata.yaml + .mcap) or a .mcap file")
    parser.add_argument("--check", action="store_true", help="exit 1 on any difference or a truncated bag (CI)")
    parser.add_argument("--allow-truncated", action="store_true", help="with --check: a bag cut short passes if "
                        "what it holds replays without difference")
    parser.add_argument("--controller", action="store_true", help="also replay the NNMPC on the recorded states")
    parser.add_argument("--model", type=Path, help="model file of the controller replay (default: the recorded path, "
                        "else a file of that name beside the bag)")
    parser.add_argument("--exact", action="store_true", help="controller replay: re-run the solver on each recorded "
                        "problem and compare the commands to 1e-6 N·m (only on the machine that recorded the bag; "
                        "the default check holds on any machine)")
    parser.add_argument("--json", action="store_true", help="print the reports as JSON")
    parser.add_argument("--limit", type=int, default=20, help="differences listed per report (text output)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from reach_nnmpc.replay.controller import replay_controller
    from reach_nnmpc.replay.driver import replay_driver

    if not args.bag.exists():
        raise FileNotFoundError(f"no bag at {args.bag}")
    driver = replay_driver(args.bag)
    controller = None
    if args.controller:
        controller = replay_controller(args.bag, args.model, mode="exact" if args.exact else "checked")
    ok = driver.ok and (controller is None or controller.ok)
    if args.json:
        out: dict[str, Any] = {"ok": ok, "driver": driver.as_dict()}
        if controller is not None:
            out["controller"] = controller.as_dict()
        print(json.dumps(out, default=str))
    else:
        print(driver.format(args.limit))
        if controller is not None:
            print(controller.format(args.limit))
    if driver.truncated:
        print(f"reach-nnmpc replay: {args.bag}: {driver.truncated}", file=sys.stderr)
    if not ok and args.check:
        print(f"reach-nnmpc replay: {args.bag} differs from its recording", file=sys.stderr)
        return 1
    if driver.truncated and args.check and not args.allow_truncated:
        print(f"reach-nnmpc replay: {args.bag} is truncated ({driver.truncated}); --allow-truncated to accept",
              file=sys.stderr)
        return 1
    return 0
