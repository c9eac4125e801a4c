"""State rate and request→reply latency of the driver over the emulator's pty, beside the wire's theoretical limit.

    .venv/bin/python bench/bench_link.py [--duration 6] [--rates 20 50 100]

For each requested rate the driver's own cycle runs: ``ArmClient.poll_state`` (five REQUEST [POS, VEL, CUR] frames
in one write, then the 15 replies), paced to the rate; a cycle that overruns its period starts the next at once
(no catch-up burst). Latency is request write → last of the 15 replies, complete polls only.

Theory (docs/protocol.md §3.4, 115200 baud 8N1 = 11,520 B/s): per cycle 5 × 9 B of requests and 15 × 10 B of
replies. Full duplex the reply stream bounds the rate (150 B → 76.8 Hz); half duplex (RS-485) requests and replies
share the wire (195 B → 59.1 Hz). The shortest possible latency is the first request (9 B) plus all replies
(159 B → 13.8 ms), and since a poll waits for its replies before the next request, cycles do not overlap: at
most 72.5 Hz with this request-then-wait scheme, even full duplex.

Writes the figures to bench/results/link.json. Figures, not assertions: the machine is shared.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from reach_nnmpc.driver.client import ArmClient
from reach_nnmpc.driver.link import BAUD_RATE, BITS_PER_BYTE_8N1, SerialLink
from reach_nnmpc.driver.protocol import PacketID, encode_float_packet, encode_packet
from reach_nnmpc.sim.emulator import ArmEmulator
from reach_nnmpc.sim.simple_plant import SimplePlant

RESULTS = Path(__file__).resolve().parent / "results" / "link.json"
STATE_IDS = (PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT)
DEVICES = (0x05, 0x04, 0x03, 0x02, 0x01)


def theoretical_limit(baud: int = BAUD_RATE) -> dict[str, float]:
    bytes_per_s = baud / BITS_PER_BYTE_8N1
    request_frame = len(encode_packet(0x05, PacketID.REQUEST, STATE_IDS))
    reply_frame = len(encode_float_packet(0x05, PacketID.POSITION, 1.0))
    request_bytes = request_frame * len(DEVICES)
    reply_bytes = reply_frame * len(STATE_IDS) * len(DEVICES)
    return {
        "bytes_per_s": bytes_per_s,
        "request_bytes": request_bytes,
        "reply_bytes": reply_bytes,
        "max_rate_full_duplex_hz": bytes_per_s / max(request_bytes, reply_bytes),
        "max_rate_half_duplex_hz": bytes_per_s / (request_bytes + reply_bytes),
        "min_latency_ms": (request_frame + reply_bytes) / bytes_per_s * 1000,
        # poll_state waits for all replies before the next request, so cycles cannot overlap: 1 / min latency
        "max_rate_request_then_wait_hz": bytes_per_s / (request_frame + reply_bytes),
    }


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q / 100 * (len(ordered) - 1)))]


def run_rate(client: ArmClient, rate_hz: float, duration: float, timeout: float) -> dict[str, float]:
    period = 1.0 / rate_hz
    latencies: list[float] = []
    intervals: list[float] = []
    cycles = complete = empty = 0
    start = time.monotonic()
    next_tick = start
    last_fresh: float | None = None
    while time.monotonic() - start < duration:
        state = client.poll_state(timeout=timeout)
        cycles += 1
        now = time.monotonic()
        if state is None:
            empty += 1
        elif state.all_fresh and client.last_latency is not None:
            complete += 1
            latencies.append(client.last_latency)
            if last_fresh is not None:
                intervals.append(now - last_fresh)
            last_fresh = now
        next_tick += period
        if next_tick > now:
            time.sleep(next_tick - now)
        else:
            next_tick = now
    elapsed = time.monotonic() - start
    ms = [x * 1000 for x in latencies]
    return {
        "requested_hz": rate_hz,
        "duration_s": elapsed,
        "cycles": cycles,
        "cycle_rate_hz": cycles / elapsed,
        "fresh_state_rate_hz": complete / elapsed,
        "incomplete_cycles": cycles - complete,
        "empty_cycles": empty,
        "latency_median_ms": statistics.median(ms) if ms else float("nan"),
        "latency_p99_ms": percentile(ms, 99) if ms else float("nan"),
        "latency_max_ms": max(ms) if ms else float("nan"),
        "state_interval_median_ms": statistics.median(intervals) * 1000 if intervals else float("nan"),
        "state_interval_p99_ms": percentile(intervals, 99) * 1000 if intervals else float("nan"),
    }


_EMULATOR_PROCESS = """
import sys
from reach_nnmpc.sim.emulator import ArmEmulator
from reach_nnmpc.sim.simple_plant import SimplePlant
with ArmEmulator(SimplePlant(), clock="realtime") as emulator:
    print(emulator.device_path, flush=True)
    sys.stdin.read()  # run until the benchmark closes our stdin
"""


@contextmanager
def emulator_path(in_process: bool) -> Iterator[str]:
    """The emulator's device path; by default the emulator runs in its own process, as the arm is not in ours
    (in-process, its threads share our GIL and their 5 ms switch interval shows up in the latency tail)."""
    if in_process:
        with ArmEmulator(SimplePlant(), clock="realtime") as emulator:
            assert emulator.device_path is not None
            yield emulator.device_path
        return
    process = subprocess.Popen(
        [sys.executable, "-c", _EMULATOR_PROCESS], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert process.stdout is not None and process.stdin is not None
        yield process.stdout.readline().strip()
    finally:
        if process.stdin is not None:
            process.stdin.close()
        process.wait(timeout=10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=6.0, help="seconds per rate")
    parser.add_argument("--rates", type=float, nargs="+", default=[20.0, 50.0, 100.0])
    parser.add_argument("--timeout", type=float, default=0.04, help="poll_state timeout [s]")
    parser.add_argument("--output", type=Path, default=RESULTS)
    parser.add_argument("--in-process", action="store_true", help="run the emulator in this process")
    args = parser.parse_args()

    theory = theoretical_limit()
    rows = []
    with emulator_path(args.in_process) as path, SerialLink(path) as link:
        client = ArmClient(link)
        run_rate(client, 20.0, 0.5, args.timeout)  # warm-up: stale bytes, first-open effects
        for rate in args.rates:
            rows.append(run_rate(client, rate, args.duration, args.timeout))
        stats = client.stats

    print(
        f"wire: {theory['bytes_per_s']:.0f} B/s; per cycle {theory['request_bytes']:.0f} B requests + "
        f"{theory['reply_bytes']:.0f} B replies -> max {theory['max_rate_full_duplex_hz']:.1f} Hz full duplex, "
        f"{theory['max_rate_half_duplex_hz']:.1f} Hz half duplex; min latency {theory['min_latency_ms']:.1f} ms, "
        f"so at most {theory['max_rate_request_then_wait_hz']:.1f} Hz request-then-wait"
    )
    print(f"{'requested':>9} {'cycles/s':>9} {'fresh/s':>8} {'limit':>6} {'lat med':>8} {'lat p99':>8} {'incompl':>8}")
    for row in rows:
        limit = min(row["requested_hz"], theory["max_rate_request_then_wait_hz"])
        print(
            f"{row['requested_hz']:>7.0f}Hz {row['cycle_rate_hz']:>9.1f} {row['fresh_state_rate_hz']:>8.1f} "
            f"{limit:>6.1f} {row['latency_median_ms']:>6.1f}ms {row['latency_p99_ms']:>6.1f}ms "
            f"{row['incomplete_cycles']:>8.0f}"
        )
    errors = {k: v for k, v in stats.items() if k.endswith("errors") or k.startswith("timeouts_total")}
    print(f"decoder/link errors over the run: {errors}")

    args.output.parent.mkdir(parents=True, exist_ok=True)
    report = {
        "benchmark": "bench_link",
        "description": "ArmClient.poll_state over ArmEmulator(SimplePlant) pty, realtime clock",
        "emulator": "in-process" if args.in_process else "separate process",
        "stamp": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "poll_timeout_s": args.timeout,
        "theory": theory,
        "results": rows,
        "client_stats": stats,
    }
    args.output.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
