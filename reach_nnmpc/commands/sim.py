"""``reach-nnmpc sim serve``: the simulated arm behind a pseudo-terminal that speaks the real protocol."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from typing import Any

from reach_nnmpc.sim.faults import FaultConfig


def register(subparsers: Any, name: str) -> None:
    parser = subparsers.add_parser(name, help="the simulated arm (emulator on a pty)")
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    serve = verbs.add_parser("serve", help="start the emulator, print its device path, run until Ctrl-C")
    add_plant_arguments(serve)
    serve.add_argument("--link", help="stable device path to create (a symlink to the pty); default: a temp path")
    serve.add_argument("--garbage", type=float, default=0.0, help="fault: probability of garbage before a reply")
    serve.add_argument("--drop", type=float, default=0.0, help="fault: probability a reply is dropped")
    serve.add_argument("--corrupt", type=float, default=0.0, help="fault: probability a reply's CRC is broken")
    serve.add_argument("--latency", type=float, default=0.0, help="fault: added reply latency [s]")
    serve.set_defaults(func=run_serve)


def add_plant_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plant", choices=("mujoco", "simple"), default="mujoco", help="physics behind the pty")
    parser.add_argument("--payload", default="none", help="none, wrench, weights or a payload YAML (mujoco only)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the randomised physics (0 = nominal)")
    parser.add_argument("--start", type=float, nargs=4, metavar="Q", help="start pose [rad] of axis_e d c b")
    parser.add_argument("--mount", choices=("upright", "inverted"), default="upright",
                        help="upright, or inverted (base roll π, hanging under the vehicle; docs/physics.md §6.1)")
    parser.add_argument("--base-motion", default="none", metavar="SPEC",
                        help="vehicle motion under the arm (mujoco only): none, random (from --seed), random:N, or "
                             "roll=DEG@HZ,pitch=DEG@HZ,heave=M@HZ (docs/physics.md §6.2)")


def make_plant(args: argparse.Namespace) -> Any:
    """The plant the arguments ask for, at rest at ``--start``."""
    if args.plant == "simple":
        if args.base_motion.strip().lower() not in ("", "none"):
            raise ValueError("--base-motion needs --plant mujoco")
        from reach_nnmpc.sim.simple_plant import SimplePlant

        plant: Any = SimplePlant()
        if args.start:
            plant.set_joint_positions(args.start)
        return plant
    from reach_nnmpc.sim.base_motion import parse_base_motion
    from reach_nnmpc.sim.mujoco_arm import MujocoArm
    from reach_nnmpc.sim.params import ArmParams
    from reach_nnmpc.sim.payloads import load_payload

    motion = parse_base_motion(args.base_motion, args.seed)
    params = ArmParams.nominal() if args.seed == 0 else ArmParams.randomised(args.seed)
    if args.mount != "upright":
        params = params.with_mount(args.mount)
    arm = MujocoArm(params=params, payload=load_payload(args.payload), seed=args.seed, base_motion=motion)
    if args.start:
        arm.set_joint_positions(args.start)
    return arm


def run_serve(args: argparse.Namespace) -> int:
    from reach_nnmpc.sim.emulator import ArmEmulator

    faults = FaultConfig(
        garbage_rate=args.garbage, drop_rate=args.drop, corrupt_rate=args.corrupt, latency_s=args.latency
    )
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with ArmEmulator(make_plant(args), faults=faults, link_path=args.link) as emulator:
        path = emulator.start()
        print(path, flush=True)
        plant = emulator.plant
        motion = getattr(plant, "base_motion", None)
        print(f"[sim] simulated Reach Alpha 5 ({args.plant}, payload {args.payload}, mount {args.mount}, "
              f"{'fixed base' if motion is None else motion.describe()}) on {path}", file=sys.stderr)
        try:
            while not stop.wait(0.5):
                pass
        except KeyboardInterrupt:
            pass
    return 0
