"""What a hard kill of the logger loses under the demo's load, and whether ``bag recover`` gives a readable bag.

    nice -n 5 .venv/bin/python bench/bench_logger_kill.py [--kills 10] [--seed 1]

Runs the demo's stack (``sim serve`` with the MuJoCo arm and the wrench, ``driver_node`` with serial capture,
``nnmpc_node`` stepping to the paper's wrench target) and two loggers with the demo's settings: a *reference* that
records throughout and is stopped cleanly (SIGTERM) at the end, and a *victim* started ``--kills`` times, each time
in a new folder, and killed with SIGKILL at a random moment 3-8 s after it subscribed. Each victim bag is finished
with ``reach-nnmpc bag recover`` and opened with rosbags. A message is *lost* if the reference has it (same topic,
source timestamp and bytes), it was sent after the victim had subscribed to its topic and before the kill, and the
recovered bag does not have it; the loss in seconds is the kill time minus the reference log time of the earliest
lost message. Results go to bench/results/logger_kill.json.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from reach_nnmpc.mpc.cases import PAPER_CASES

ROOT = Path(__file__).resolve().parents[1]
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
START, TARGET = PAPER_CASES["wrench"]  # the demo's default case



def _node(module: str, *params: str) -> list[str]:
    args = [sys.executable, "-m", f"reach_nnmpc.nodes.{module}", "--ros-args"]
    for p in params:
        args += ["-p", p]
    return args


def _messages(bag: Path) -> list[tuple[str, int, int, bytes]]:
    """(topic, log time, publish time, CDR bytes) of every message. rosbags must open the bag and decode every
    message; the mcap reader gives the publish times (the DDS source timestamps) the matching needs, since
    identical bytes recur (the serial request frames are the same every cycle)."""
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        count = 0
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            count += 1
    out = []
    for path in sorted(bag.glob("*.mcap")):
        with path.open("rb") as stream:
            for _, channel, message in make_reader(stream).iter_messages():
                out.append((channel.topic, message.log_time, message.publish_time, bytes(message.data)))
    if len(out) != count:
        raise RuntimeError(f"rosbags read {count} messages, the mcap reader {len(out)}")
    return out


def _losses(reference: list[tuple[str, int, int, bytes]], victim: list[tuple[str, int, int, bytes]],
            kill_ns: int) -> dict[str, Any]:
    """The crash's loss is the tail: every reference message after the last one the recovered bag holds, up to
    the kill. Messages missing before that point were never delivered to the victim (DDS between processes on a
    loaded machine, and the first moments after a subscription matches), which a crash cannot cause; they are
    counted apart, with how long after the victim's first message they were."""
    have = {(topic, publish_time, data) for topic, _, publish_time, data in victim}
    first: dict[str, int] = {}  # each topic from the victim's first message of it (subscriptions match one by one)
    for topic, log_time, _, _ in victim:
        first[topic] = min(first.get(topic, log_time), log_time)
    start = min(first.values(), default=kill_ns)
    window = sorted((log_time, topic, (topic, publish_time, data) in have)
                    for topic, log_time, publish_time, data in reference
                    if topic in first and first[topic] <= log_time <= kill_ns)
    last_kept = max((i for i, (_, _, kept) in enumerate(window) if kept), default=-1)
    tail = window[last_kept + 1:]
    missing_before = [(t, topic) for t, topic, kept in window[: last_kept + 1] if not kept]
    return {
        "reference_messages_in_window": len(window),
        "recovered_messages": len(victim),
        "tail_lost_messages": len(tail),
        "lost_seconds": round((kill_ns - window[last_kept][0]) / 1e9, 3) if last_kept >= 0 else None,
        "tail_lost_by_topic": {t: sum(1 for _, x, _ in tail if x == t) for t in sorted({x for _, x, _ in tail})},
        "not_delivered_before_tail": len(missing_before),
        "not_delivered_s_after_start": sorted({round((t - start) / 1e9, 1) for t, _ in missing_before}),
        "not_delivered_by_topic": {t: sum(1 for _, x in missing_before if x == t)
                                   for t in sorted({x for _, x in missing_before})},
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--kills", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--keep", type=Path, help="copy the bags and logs here (for a closer look)")
    parser.add_argument("--output", type=Path, default=ROOT / "bench" / "results" / "logger_kill.json")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    env = {**os.environ, "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    env.setdefault("ROS_DOMAIN_ID", str(rng.randint(120, 220)))
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        port = tmp / "ttyALPHA5"
        logs = tmp / "logs"
        logs.mkdir()
        procs: list[subprocess.Popen[bytes]] = []

        def start(name: str, argv: list[str]) -> subprocess.Popen[bytes]:
            log = (logs / f"{name}.log").open("ab")
            proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env)
            procs.append(proc)
            return proc

        rounds: list[dict[str, Any]] = []
        try:
            start("sim", [sys.executable, "-m", "reach_nnmpc.cli", "sim", "serve", "--plant", "mujoco", "--payload",
                          "wrench", "--link", str(port), "--start", *map(str, START)])
            deadline = time.monotonic() + 60
            while not port.exists():
                if time.monotonic() > deadline:
                    raise RuntimeError("the emulator did not start")
                time.sleep(0.1)
            reference = start("reference", _node("logger_node", f"output_dir:={tmp / 'reference'}",
                                                 "discovery_period_s:=0.1"))
            start("driver", _node("driver_node", f"port:={port}", "capture_serial:=true"))
            time.sleep(2.0)
            start("controller", _node("nnmpc_node", f"reference:={list(TARGET)}"))
            time.sleep(3.0)
            kills: list[tuple[Path, int]] = []
            for k in range(args.kills):
                bag = tmp / f"victim_{k}"
                victim = start(f"victim_{k}", _node("logger_node", f"output_dir:={bag}", "discovery_period_s:=0.1"))
                while not (bag / "metadata.yaml").exists():
                    time.sleep(0.05)
                time.sleep(1.0 + rng.uniform(3.0, 8.0))  # ~1 s to discover every topic, then a random moment
                kill_ns = time.time_ns()
                victim.send_signal(signal.SIGKILL)
                victim.wait(10)
                kills.append((bag, kill_ns))
                print(f"[kill {k + 1}/{args.kills}] after {(kill_ns / 1e9) % 1000:.1f}", file=sys.stderr)
            reference.send_signal(signal.SIGTERM)
            reference.wait(30)
        finally:
            for proc in reversed(procs):
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)
                    with contextlib.suppress(subprocess.TimeoutExpired):
                        proc.wait(15)
                if proc.poll() is None:
                    proc.kill()
        ref_messages = _messages(tmp / "reference")
        for k, (bag, kill_ns) in enumerate(kills):
            result = subprocess.run([sys.executable, "-m", "reach_nnmpc.cli", "bag", "recover", str(bag)],
                                    capture_output=True, text=True, env=env, timeout=120)
            entry: dict[str, Any] = {"kill": k + 1, "recover_exit": result.returncode}
            if result.returncode != 0:
                entry["recover_error"] = result.stderr.strip()
            else:
                try:
                    entry.update(_losses(ref_messages, _messages(bag), kill_ns))
                    entry["rosbags_opens"] = True
                except Exception as exc:  # the point of the bench: report it rather than stop
                    entry.update({"rosbags_opens": False, "error": f"{type(exc).__name__}: {exc}"})
            rounds.append(entry)
            print(json.dumps(entry), file=sys.stderr)
        if args.keep is not None:
            shutil.copytree(tmp, args.keep, dirs_exist_ok=True, ignore=shutil.ignore_patterns("ttyALPHA5"))
    losses = [r["lost_seconds"] for r in rounds if "lost_seconds" in r]
    results = {
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform(),
                    "load_average_before": [round(x, 2) for x in load_before],
                    "load_average_after": [round(x, 2) for x in os.getloadavg()]},
        "kills": rounds,
        "reference_messages": len(ref_messages),
        "lost_seconds": losses,
        "lost_seconds_max": max(losses, default=None),
        "all_opened_by_rosbags": all(r.get("rosbags_opens") for r in rounds),
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(results, indent=2) + "\n")
    print(f"lost seconds per kill: {losses}; written {args.output}")
    return 0 if results["all_opened_by_rosbags"] else 1


if __name__ == "__main__":
    sys.exit(main())
