"""The ``reach-nnmpc`` command: bench tools, simulator, data collection, training, evaluation, demo, replay.

Each sub-command lives in its own module under ``reach_nnmpc.commands`` with a ``register(subparsers)`` function, so
this file stays a table of contents and importing it stays cheap (torch, mujoco and rclpy load only when used).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence


class CommandError(Exception):
    """A command that could not finish for a reason outside the user's input (a child process failed, a wait ran
    out): printed as one line, exit 1."""


# (module under reach_nnmpc.commands, command name): one line per sub-command.
COMMANDS: tuple[tuple[str, str], ...] = (
    ("sim", "sim"),
    ("arm", "arm"),
    ("collect", "collect"),
    ("train", "train"),
    ("evaluate", "eval"),
    ("bench", "bench"),
    ("demo", "demo"),
    ("replay", "replay"),
    ("bag", "bag"),
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="reach-nnmpc", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module_name, command in COMMANDS:
        try:
            module = importlib.import_module(f"reach_nnmpc.commands.{module_name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"reach_nnmpc.commands.{module_name}":
                raise
            continue  # a command not built yet
        module.register(subparsers, command)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `reach-nnmpc arm watch --json | head`: the reader is done, so are we
        sys.stderr.close()
        return 0
    except (OSError, ValueError) as exc:  # clear one-line errors for the user's mistakes (bad port, bad file)
        print(f"reach-nnmpc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except CommandError as exc:  # something else failed (a child process): one line saying what and where to look
        print(f"reach-nnmpc {args.command}: failed: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    # `python -m reach_nnmpc.cli` runs this file as __main__, a second copy of the module: the commands raise
    # reach_nnmpc.cli.CommandError, so that module's main() must be the one that catches it.
    from reach_nnmpc.cli import main as package_main

    sys.exit(package_main())
