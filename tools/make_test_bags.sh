#!/usr/bin/env bash
# Regenerate test/data/: the small recorded bags of the replay tests (test/test_replay.py, `reach-nnmpc replay`).
#
#   tools/make_test_bags.sh            # all three bags (about a minute)
#   DURATION=3 tools/make_test_bags.sh # seconds of closed loop after the first command (default 3)
#
# Each bag is one `reach-nnmpc demo` run on the simulated arm (MuJoCo plant behind a pty, driver_node with
# capture_serial on, nnmpc_node with its default configuration, logger_node): its bag/ directory (metadata.yaml +
# .mcap) is copied to test/data/<name>/, with run.json beside it (the demo's options and summary). The bag records
# the controller's configuration and model checksum (/nnmpc_node/config) and every solve's memory, inputs, plan and
# cost (/nnmpc_node/status), so the controller replay uses what the run used, also after a retune. The model the
# controller ran with is copied to test/data/recorded_model.npz (the recorded path), kept when the default model is
# retrained. (test/data/model.npz is another model: the previous default, named by older benchmark commands.)
#
#   unloaded  --payload none
#   wrench    --payload wrench
#   faults    --payload none --garbage 0.05 --corrupt 0.05   (serial faults injected by the emulator)
#
# Each bag must stay <= 2 MB; the script fails otherwise, and when a bag does not replay cleanly through the driver
# or the controller.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
DURATION=${DURATION:-3}
export FASTDDS_BUILTIN_TRANSPORTS=UDPv4 # Fast DDS's default SHM transport loses messages between processes here
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$((120 + RANDOM % 90))}
export MPLBACKEND=Agg
MODEL=${MODEL:-reach_nnmpc/data/default_model.npz}
work=$(mktemp -d /tmp/make_test_bags.XXXXXX)
trap 'rm -rf "$work"' EXIT
mkdir -p test/data
cp "$MODEL" test/data/recorded_model.npz

record() {
    local name=$1
    shift
    echo "[make_test_bags] $name: reach-nnmpc demo $* --duration $DURATION" >&2
    rm -rf "${work:?}/$name"
    "$PY" -m reach_nnmpc.cli demo --model test/data/recorded_model.npz --duration "$DURATION" --out "$work/$name" --json "$@" \
        >"$work/$name.summary.json"
    rm -rf "test/data/$name"
    mkdir -p "test/data/$name"
    cp "$work/$name"/bag/* "test/data/$name/"
    "$PY" - "$name" "$work/$name.summary.json" "$@" <<'EOF'
import json, sys
from reach_nnmpc.mpc.cases import PAPER_CASES as CASES
name, summary_path, *argv = sys.argv[1:]
summary = json.load(open(summary_path))
opts = dict(zip(argv[::2], argv[1::2]))
payload = opts.get("--payload", "wrench")
case = CASES[payload if payload in CASES else "none"]
run = {"name": name, "demo_args": argv, "payload": payload, "start": list(case[0]), "reference": list(case[1]),
       "controller": "nnmpc", "adaptation": opts.get("--adaptation", "off") == "on", "model": "test/data/recorded_model.npz", "summary": summary}
json.dump(run, open(f"test/data/{name}/run.json", "w"), indent=1)
EOF
}

# A bag is kept when both replays pass on it. The logger subscribes to the driver's topics a random moment after
# the driver starts, and a capture that begins in the middle of the driver's start-up does not always replay
# cleanly through the driver (test/data/README.md): such a run is recorded again, up to ATTEMPTS times.
check() {
    "$PY" - "$1" <<'EOF'
import sys
from pathlib import Path
from reach_nnmpc.replay.controller import replay_controller
from reach_nnmpc.replay.driver import replay_driver

bag = Path("test/data") / sys.argv[1]
reports = [replay_driver(bag)] + [replay_controller(bag, "test/data/recorded_model.npz", mode=m) for m in ("checked", "exact")]
size = sum(p.stat().st_size for p in bag.iterdir())
for report in reports:
    if not report.ok:
        print(report.format(8), file=sys.stderr)
if size > 2_000_000:
    print(f"{bag}: {size} bytes > 2 MB", file=sys.stderr)
sys.exit(0 if all(r.ok for r in reports) and size <= 2_000_000 else 1)
EOF
}

record_checked() {
    local name=$1 attempt
    for attempt in $(seq 1 "${ATTEMPTS:-4}"); do
        record "$@"
        if check "$name"; then
            return 0
        fi
        echo "[make_test_bags] $name: attempt $attempt does not replay cleanly; recording again" >&2
    done
    echo "[make_test_bags] $name: no clean recording in ${ATTEMPTS:-4} attempts" >&2
    return 1
}

record_checked unloaded --payload none
record_checked wrench --payload wrench
record_checked faults --payload none --garbage 0.05 --corrupt 0.05

DURATION=$DURATION "$PY" - <<'EOF'
import hashlib, json, os, subprocess
from pathlib import Path
from reach_nnmpc.recording.reader import BagReader
from reach_nnmpc.replay.driver import replay_driver

# every bag passed check() above (size, driver and both controller replays); the driver report gives the table's
# decoder counts
data = Path("test/data")
model_sha = hashlib.sha256((data / "recorded_model.npz").read_bytes()).hexdigest()
rows = []
for name in ("unloaded", "wrench", "faults"):
    bag = data / name
    size = sum(p.stat().st_size for p in bag.iterdir())
    rows.append((name, size, BagReader(bag).message_counts, replay_driver(bag),
                 json.loads((bag / "run.json").read_text())))
commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
lines = [
    "# test/data: recorded bags for the replay tests",
    "",
    "Generated by `tools/make_test_bags.sh` (do not edit by hand; rerun the script). Each directory is the `bag/`",
    "of one `reach-nnmpc demo` run on the simulated arm (emulator + driver_node with `capture_serial:=true` +",
    "nnmpc_node (its default configuration, adaptation off) + logger_node): a rosbag2 MCAP bag (`metadata.yaml` +",
    "`.mcap`), plus `run.json` (the demo options and summary). The bag records the controller's effective",
    "configuration and the model's sha256 (`/nnmpc_node/config`, latched) and each solve's memory, inputs, plan, cost",
    "and command (`/nnmpc_node/status`): the controller replay uses those, never today's defaults.",
    "",
    f"Model: `recorded_model.npz` (a copy of the model the runs used, sha256 `{model_sha}`). `model.npz` beside it is "
    "not theirs: it is the previous default model, which older benchmark commands in docs/benchmarks.md name.",
    f"Made at commit {commit or 'unknown'} (the code that recorded them) by `DURATION={os.environ.get('DURATION', '3')} "
    "tools/make_test_bags.sh` (seconds of closed loop after the first command).",
    "",
    "| bag | demo options | size | serial rx / tx | /joint_states | commands | decoder errors (replayed) |",
    "|---|---|---|---|---|---|---|",
]
for name, size, counts, report, run in rows:
    errors = report.decoder_totals
    err = ", ".join(f"{k} {v}" for k, v in errors.items() if v and k.endswith(("errors", "resyncs"))) or "none"
    lines.append(
        f"| `{name}` | `{' '.join(run['demo_args'])}` | {size / 1e6:.2f} MB | "
        f"{counts.get('/driver_node/serial/rx', 0)} / {counts.get('/driver_node/serial/tx', 0)} | "
        f"{counts.get('/joint_states', 0)} | {counts.get('/effort_controller/commands', 0)} | {err} |"
    )
lines += [
    "",
    "What each holds: `unloaded` — the step (1.2, 1.3, 1.1, 1.1) → (1.7, 1.8, 1.6, 1.6) rad without payload;",
    "`wrench` — the same step holding the wrench (unknown to the model); `faults` — unloaded, with the emulator",
    "adding 1–8 garbage bytes before 5 % of the replies and breaking the CRC of 5 %.",
    "",
    "Used by `test/test_replay.py` and `reach-nnmpc replay test/data/<bag> --check [--controller]`. The controller",
    "check is portable (each recorded plan's cost recomputed, to a relative 1e-6); `--exact` re-runs the solver and",
    "holds only on the machine and software that recorded the bags.",
]
(data / "README.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
EOF
