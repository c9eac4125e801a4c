"""``reach-nnmpc collect``: record random, safe excitation of the arm into a bag for training the model.

``reach-nnmpc collect --duration S --out DIR [--payload NAME|random|random-body] [--seed N] [--port P] [--rate 20]
[--mount upright|inverted|random] [--base-motion SPEC]``

Without ``--port`` a randomised MuJoCo arm is stepped in lockstep (deterministic for a seed); with it, a real or
emulated arm is driven in real time. What is recorded and how: :mod:`reach_nnmpc.loop.collect`. Exit 1 when the
run violated a joint limit.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from reach_nnmpc.loop.collect import CollectOptions, collect


def register(subparsers: Any, name: str) -> None:
    p = subparsers.add_parser(name, help="record random safe excitation of the (simulated) arm into a bag",
                              description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--duration", type=float, required=True, metavar="S", help="seconds to record")
    p.add_argument("--out", required=True, metavar="DIR", help="bag directory to create (must not exist or be empty)")
    p.add_argument("--payload", default="none", help="none, wrench, weights, a payload YAML, random (a class drawn "
                   "from --seed) or random-body (simulation only)")
    p.add_argument("--seed", type=int, default=0, help="seed of the excitation and of the randomised physics")
    p.add_argument("--port", default=None, help="drive this serial port (real or emulated arm) in real time")
    p.add_argument("--rate", type=float, default=20.0, help="control rate [Hz] (default 20: dt = 0.05 s)")
    p.add_argument("--nominal", action="store_true", help="simulate the nominal parameters, not randomised ones")
    p.add_argument("--mount", choices=("upright", "inverted", "random"), default="upright", help="simulated mount")
    p.add_argument("--base-motion", default="none", metavar="SPEC",
                   help="simulated vehicle motion: none, random, random:N, roll=DEG@HZ,pitch=DEG@HZ,heave=M@HZ")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-plot", action="store_true", help="skip the PNG plot")
    p.set_defaults(func=run)


def print_summary(summary: dict[str, Any]) -> None:
    print(f"collected {summary['duration_s']:.1f} s ({summary['samples']} periods) in {summary['wall_s']:.1f} s "
          f"wall: {summary['speedup']:.1f}x real time; limit violations: {summary['limit_violations']}")
    print(f"{'joint':8} {'limits [rad]':>16} {'visited [rad]':>16} {'coverage':>9} {'|dq|max':>8} "
          f"{'u rms':>7} {'guard':>6}")
    for name, j in summary["joints"].items():
        print(f"{name:8} {j['limits_rad'][0]:7.3f}–{j['limits_rad'][1]:<7.3f}  "
              f"{j['visited_rad'][0]:7.3f}–{j['visited_rad'][1]:<7.3f} {j['coverage'] * 100:8.0f}% "
              f"{j['max_abs_velocity']:8.3f} {j['rms_torque_nm']:7.3f} {j['guard_active_fraction'] * 100:5.1f}%")


def run(args: argparse.Namespace) -> int:
    summary = collect(CollectOptions(
        duration=args.duration, out=Path(args.out), payload=args.payload, seed=args.seed, port=args.port,
        rate=args.rate, nominal=args.nominal, mount=args.mount, base_motion=args.base_motion,
        progress=not args.no_progress,
        plot=not args.no_plot))
    print_summary(summary)
    return 0 if summary["limit_violations"] == 0 else 1
