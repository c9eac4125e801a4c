"""``reach-nnmpc arm info|watch``: the bench tools a user runs first on a real arm (or on ``sim serve``)."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict
from typing import Any

from reach_nnmpc.driver.client import ArmClient
from reach_nnmpc.driver.link import SerialLink


def register(subparsers: Any, name: str) -> None:
    parser = subparsers.add_parser(name, help="talk to an arm on a serial port (read-only bench tools)")
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    info = verbs.add_parser("info", help="serial numbers, firmware, limits, status flags")
    info.add_argument("--port", required=True, help="serial device (or pyserial URL)")
    info.add_argument("--json", action="store_true", help="one JSON object instead of a table")
    info.set_defaults(func=run_info)
    watch = verbs.add_parser("watch", help="print joint states")
    watch.add_argument("--port", required=True, help="serial device (or pyserial URL)")
    watch.add_argument("--rate", type=float, default=20.0, help="state requests per second")
    watch.add_argument("--duration", type=float, default=math.inf, help="stop after this many seconds")
    watch.add_argument("--json", action="store_true", help="one JSON object per line: t, name, position, ...")
    watch.set_defaults(func=run_watch)


def _open(port: str) -> tuple[SerialLink, ArmClient]:
    link = SerialLink(port)
    link.open()  # raises OSError with the port name when it is missing or busy
    return link, ArmClient(link)


def run_info(args: argparse.Namespace) -> int:
    link, client = _open(args.port)
    try:
        info = client.info()
    finally:
        link.close()
    devices = {}
    for device in info.devices:
        fields = asdict(device)
        fields["status_bytes"] = None if device.status_bytes is None else device.status_bytes.hex(" ")
        fields["software_version"] = (
            None if device.software_version is None else ".".join(map(str, device.software_version))
        )
        devices[f"0x{device.device_id:02X} {device.name}"] = fields
    if args.json:
        print(json.dumps({"port": args.port, "stamp": info.stamp, "devices": devices}))
        return 0
    for title, fields in devices.items():
        print(f"device {title}:")
        for key, value in fields.items():
            if key not in ("device_id", "name"):
                print(f"  {key:<20} {'no reply' if value is None else value}")
    return 0


def _json_values(values: tuple[float, ...]) -> list[float | None]:
    """Rounded values; null for a joint that never answered (NaN is not JSON)."""
    return [round(v, 6) if math.isfinite(v) else None for v in values]


def run_watch(args: argparse.Namespace) -> int:
    if not (args.rate > 0 and math.isfinite(args.rate)):  # NaN fails both comparisons: a clear error, not silence
        raise ValueError(f"--rate must be a positive number of requests per second, got {args.rate}")
    if not args.duration > 0:
        raise ValueError(f"--duration must be a positive number of seconds (or inf), got {args.duration}")
    link, client = _open(args.port)
    period = 1.0 / args.rate
    start = time.monotonic()
    end = start + args.duration
    next_tick = start
    try:
        while time.monotonic() < end:
            state = client.poll_state(timeout=min(0.9 * period, 0.05))
            if state is None:
                print("no reply from the arm", file=sys.stderr)
            elif args.json:
                print(
                    json.dumps(
                        {
                            "t": round(state.stamp, 6),
                            "name": list(state.names),
                            "position": _json_values(state.position),
                            "velocity": _json_values(state.velocity),
                            "effort": _json_values(state.effort),
                        }
                    ),
                    flush=True,
                )
            else:
                cells = "  ".join(
                    f"{n}={q:+.4f}" for n, q in zip(state.names, state.position, strict=True)
                )
                print(f"{state.stamp:.3f}  {cells}", flush=True)
            next_tick += period
            time.sleep(max(0.0, min(next_tick, end) - time.monotonic()))  # a slow --rate still ends on time
    except KeyboardInterrupt:
        pass
    finally:
        link.close()
    return 0
