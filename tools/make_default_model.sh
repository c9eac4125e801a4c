#!/usr/bin/env bash
# Reproduce the packaged default models in one command:
#
#     tools/make_default_model.sh [WORKDIR]          (default WORKDIR: build/default_model; ~5 min on 2 idle cores)
#
# reach_nnmpc/data/default_model.npz is the model for the upright mount (the default of the node, the demo and
# `sim serve`); reach_nnmpc/data/default_model_inverted.npz the one for the inverted mount (base roll π). The mount
# is known where the arm is installed, and a model is trained on data recorded on the arm as installed; a model
# without a mount input trained on both mounts has to average gravity of both signs (on held-out data of one mount
# its shoulder error was up to 1.7x that of a model trained on that mount alone).
#
# Per mount:
# 1. collect (lockstep MuJoCo, `reach-nnmpc collect`, JOBS=2 at a time): TRAIN_BAGS (24) bags of TRAIN_SECONDS
#    (50 s) of random safe excitation, 20 simulated minutes. The payload classes of the control benchmark take turns
#    (none, wrench, weights, a random rigid body: docs/benchmarks.md), so the model learns the arm's dynamics over the
#    loads it will carry, none of which the controller is told about. Every bag has its own randomised plant, but a
#    quarter run on the nominal plant (the benchmark's share). No vehicle motion: the model has no input for the
#    vehicle's attitude, so motion would only add variance it cannot explain.
# 2. train (`reach-nnmpc train`, seed 0: 12-25-25-8 ReLU/tanh, MSE, Adam lr 0.001, early stopping on a time-block
#    validation split).
# 3. evaluate (`reach-nnmpc eval`) on held-out bags never trained on: per payload class six bags of 20 s, each with
#    its own plant (and random body), from other seeds, so that a class's figure is not that of one or two plant
#    draws (two held-out plants with E's friction near the top of its range once decided a class). The check: in
#    every class the model's 7-step RMSE (q and dq) beats constant velocity on every joint, and over all held-out
#    bags it beats zero change too; otherwise the script fails and keeps the old models. MOUNTS="upright" (or
#    "inverted") rebuilds one. Reports: WORKDIR/<mount>/eval.{txt,json,png}.
# 4. B-matrix check (information, WORKDIR/<mount>/b_check.txt): the model's ∂Δq̇/∂u per step (diagonal of
#    FastMLP.step_jacobian) against central finite differences of the true nominal plant's *measured* velocity after
#    one held period, at 30 random states near the paper's poses.
# The excitation (sim/excitation.py) includes fast random torque steps (held 1-10 periods over the MPC's torque
# range): without them the model under-predicted the effect of torque on E/D and B badly.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
WORK=${1:-build/default_model}
DATA=${DATA:-reach_nnmpc/data}
TRAIN_BAGS=${TRAIN_BAGS:-24}
TRAIN_SECONDS=${TRAIN_SECONDS:-50}
JOBS=${JOBS:-2}
export MPLBACKEND=Agg PY
cli() { "$PY" -m reach_nnmpc.cli "$@"; }
MOUNTS=${MOUNTS:-upright inverted}
CLASSES=(none wrench weights random-body)

collect_all() {  # WORKDIR MOUNT SEED_BASE: the training and held-out bags of one mount, JOBS at a time
    local work=$1 mount=$2 base=$3 jobs_file="$1/collect_jobs.txt" i k plant total cls
    : >"$jobs_file"
    for ((i = 0; i < TRAIN_BAGS; i++)); do
        plant=""
        if (( i % 4 == (i / 4) % 4 )); then plant="--nominal"; fi  # a quarter, one of each class per 16 bags
        cls=${CLASSES[i % 4]}
        echo "--duration $TRAIN_SECONDS --seed $((base + i)) --payload $cls --mount $mount $plant --no-plot" \
             "--out $work/train_$(printf %02d "$i")_$cls" >>"$jobs_file"
    done
    # held out: per class six plants (and for the random class six bodies) of 20 s, so that a class's figure is the
    # class's, not that of one or two draws of the plant
    for ((k = 0; k < 24; k++)); do
        cls=${CLASSES[k % 4]}
        echo "--duration 20 --seed $((base + 100 + k)) --payload $cls --mount $mount --no-plot" \
             "--out $work/test_${cls}_$((k / 4))" >>"$jobs_file"
    done
    total=$(wc -l <"$jobs_file")
    mkdir -p "$work/logs"
    # shellcheck disable=SC2016
    nl -w1 -s' ' "$jobs_file" | xargs -P "$JOBS" -L 1 bash -c '
        n=$1; shift; out=${!#}; log="$(dirname "$out")/logs/$(basename "$out").log"
        "$PY" -m reach_nnmpc.cli collect "$@" --no-progress >"$log" 2>&1 \
            || { echo "FAILED: collect $*"; tail -5 "$log"; exit 255; }
        echo "  ['"$mount"' $n/'"$total"'] $out"' _
}

check() {  # EVAL_JSON: every class, every joint below constant velocity; all held-out bags below zero change too
    "$PY" - "$1" <<'PYEOF'
import json, sys
r = json.load(open(sys.argv[1]))
ok = True
checks = [(f"class {c}", rep, ("constant_velocity",)) for c, rep in r["per_class"].items()]
checks.append(("all held-out bags", r, ("zero_change", "constant_velocity")))
for label, rep, bases in checks:
    for key in ("rollout7_rmse_q", "rollout7_rmse_dq"):
        for base in bases:
            for j, (m, b) in enumerate(zip(rep[key], rep["baselines"][base][key])):
                if not m < b:
                    ok = False
                    print(f"FAIL {label} {key} joint {rep['joint_names'][j]}: MLP {m:.5f} >= {base} {b:.5f}")
print("every class, every joint: the MLP beats the baselines" if ok else "the model does NOT beat the baselines")
sys.exit(0 if ok else 1)
PYEOF
}

b_check() {  # MODEL MOUNT
    "$PY" - "$1" "$2" <<'PYEOF'
import sys
import numpy as np
from reach_nnmpc.arm import CONTROLLED_JOINTS, joint_by_name
from reach_nnmpc.driver.protocol import Mode
from reach_nnmpc.model.modelfile import load_model
from reach_nnmpc.sim.mujoco_arm import MujocoArm
from reach_nnmpc.sim.params import ArmParams

model = load_model(sys.argv[1]).fast
specs = [joint_by_name(n) for n in CONTROLLED_JOINTS]
arm = MujocoArm(ArmParams.nominal(), None, seed=0, mount=sys.argv[2])
rng = np.random.default_rng(0)
h = np.array([1.5, 1.5, 1.5, 0.15])  # N·m: large enough to see past the 0.035 rad/s velocity quantum


def measured_dq(q, dq, u):
    arm.set_joint_positions(q, dq)
    for s, tau in zip(specs, u):
        arm.set_setpoint(s.device_id, Mode.CURRENT, s.command_current_ma(float(tau)))
    arm.advance(model.dt)
    return np.array([arm.read(s.device_id).velocity for s in specs])


plant, mlp = [], []
for _ in range(30):
    q = rng.uniform([1.0, 1.0, 0.8, 0.8], [2.6, 2.2, 1.8, 2.4])
    dq = rng.uniform(-0.3, 0.3, 4)
    u = np.clip(arm.holding_torque(q) + rng.uniform([-3, -3, -3, -0.3], [3, 3, 3, 0.3]), [-6] * 3 + [-0.55],
                [6] * 3 + [0.55])
    fd = np.zeros(4)
    for j in range(4):
        up, um = u.copy(), u.copy()
        up[j] += h[j]
        um[j] -= h[j]
        fd[j] = (measured_dq(q, dq, up)[j] - measured_dq(q, dq, um)[j]) / (2 * h[j])
    plant.append(fd)
    mlp.append(np.diag(model.step_jacobian(np.r_[q, dq], u)[2][4:, :]))
plant_a, mlp_a = np.array(plant), np.array(mlp)
print(f"{'dDq/du [rad/s per N.m]':26}" + "".join(f"{j:>14}" for j in CONTROLLED_JOINTS))
for name, a in (("plant FD", plant_a), ("model", mlp_a)):
    lo, med, hi = np.percentile(a, [10, 50, 90], axis=0)
    print(f"{name + ' median':26}" + "".join(f"{v:14.4f}" for v in med))
    print(f"{name + ' p10..p90':26}" + "".join(f"{a_:>8.3f}..{b_:<4.3f}" for a_, b_ in zip(lo, hi)))
print(f"{'median model / plant':26}" + "".join(f"{v:14.2f}" for v in np.median(mlp_a, 0) / np.median(plant_a, 0)))
print(f"{'model > 0 (right sign)':26}" + "".join(f"{v:14.0%}" for v in np.mean(mlp_a > 0, 0)))
PYEOF
}

build() {  # MOUNT SEED_BASE: collect, train, evaluate and check one mount's model into WORK/MOUNT/model.npz
    local mount=$1 base=$2 work="$WORK/$1" t0
    mkdir -p "$work"
    echo "== $mount: collect $TRAIN_BAGS training bags x $TRAIN_SECONDS s + 24 held-out bags x 20 s (6 per class)"
    t0=$(date +%s)
    collect_all "$work" "$mount" "$base"
    echo "   collect wall time: $(( $(date +%s) - t0 )) s"
    echo "== $mount: train"
    t0=$(date +%s)
    cli train "$work"/train_*/ --out "$work/model.npz" --seed 0 | tee "$work/train.log"
    echo "   train wall time (incl. reading the bags and start-up): $(( $(date +%s) - t0 )) s" | tee -a "$work/train.log"
    echo "== $mount: evaluate on the held-out bags, per payload class"
    cli eval --model "$work/model.npz" --data "$work"/test_*/ --json --plot "$work/eval.png" >"$work/eval.json"
    cli eval --model "$work/model.npz" --data "$work"/test_*/ | tee "$work/eval.txt"
    echo "== $mount: check (every class and joint: 7-step q and dq below constant velocity; overall below zero change)"
    check "$work/eval.json"
    echo "== $mount: B-matrix check (model dDq/du against finite differences of the plant)"
    b_check "$work/model.npz" "$mount" | tee "$work/b_check.txt"
}

rm -rf "$WORK"
mkdir -p "$WORK"
start=$(date +%s)
for mount in $MOUNTS; do
    if [[ $mount == upright ]]; then build upright 1; else build inverted 1001; fi
done
for mount in $MOUNTS; do  # only once every model passed its check
    target="$DATA/default_model.npz"
    if [[ $mount == inverted ]]; then target="$DATA/default_model_inverted.npz"; fi
    cp "$WORK/$mount/model.npz" "$target"
    echo "wrote $target ($mount mount)"
done
echo "total wall time: $(( $(date +%s) - start )) s"
