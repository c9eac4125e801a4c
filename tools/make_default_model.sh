#!/usr/bin/env bash
# Reproduce the packaged default model, reach_nnmpc/data/default_model.npz (issue 4), in one command:
#
#     tools/make_default_model.sh [WORKDIR]          (default WORKDIR: build/default_model; ~2-3 min on 2 cores)
#
# 1. collect (lockstep MuJoCo, `reach-nnmpc collect`): 10 simulated minutes of random safe excitation of the
#    UNLOADED arm, as 4 bags of 150 s: three plants with randomised physics (seeds 1-3) and the nominal plant
#    (excitation seed 4). Unloaded only, like the paper: the payload is unknown to the controller (a model without a
#    payload input trained on a mix would be wrong for every case); payloads are the adaptation layer's job.
#    Randomised physics across seeds so the model is not tuned to one exact plant.
# 2. train (`reach-nnmpc train`, seed 0: 12-25-25-8 ReLU/tanh, MSE, Adam lr 0.001, early stopping on a time-block
#    validation split).
# 3. evaluate (`reach-nnmpc eval`) on held-out bags never trained on: a randomised plant of another seed (100) and
#    the nominal plant with another excitation (seed 101), 120 s each; for information also 60 s with each payload.
#    Reports (JSON + PNG) go to WORKDIR/eval_*.{json,png}; the model's 7-step RMSE must beat the zero-change and
#    constant-velocity baselines on every joint, or the script fails and keeps the old model.
# 4. B-matrix check (information, WORKDIR/b_check.txt): the model's ∂Δq̇/∂u per step (FastMLP.step_jacobian,
#    diagonal) against central finite differences of the true nominal plant's *measured* velocity (what the model
#    is trained on) after one held period, at 30 random states near the paper's poses.
# The excitation (sim/excitation.py) includes fast random torque steps (held 1-10 periods over the MPC's torque
# range): without them the model under-predicted the effect of torque on E/D and B badly.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
WORK=${1:-build/default_model}
OUT=${OUT:-reach_nnmpc/data/default_model.npz}
cli() { "$PY" -m reach_nnmpc.cli "$@"; }
export MPLBACKEND=Agg

rm -rf "$WORK"
mkdir -p "$WORK"
echo "== collect (training: unloaded, 4 x 150 s)"
cli collect --duration 150 --seed 1 --out "$WORK/train_s1" --no-progress
cli collect --duration 150 --seed 2 --out "$WORK/train_s2" --no-progress
cli collect --duration 150 --seed 3 --out "$WORK/train_s3" --no-progress
cli collect --duration 150 --seed 4 --nominal --out "$WORK/train_nominal_s4" --no-progress
echo "== collect (held out)"
cli collect --duration 120 --seed 100 --out "$WORK/test_s100" --no-progress --no-plot
cli collect --duration 120 --seed 101 --nominal --out "$WORK/test_nominal_s101" --no-progress --no-plot
cli collect --duration 60 --seed 102 --nominal --payload wrench --out "$WORK/test_wrench_s102" --no-progress --no-plot
cli collect --duration 60 --seed 103 --nominal --payload weights --out "$WORK/test_weights_s103" --no-progress --no-plot

echo "== train"
SECONDS=0
cli train "$WORK"/train_* --out "$WORK/model.npz" --seed 0 --no-progress | tee "$WORK/train.log"
echo "train wall time (incl. reading the bags and start-up): ${SECONDS} s" | tee -a "$WORK/train.log"

echo "== evaluate"
for bag in test_s100 test_nominal_s101 test_wrench_s102 test_weights_s103; do
    cli eval --model "$WORK/model.npz" --data "$WORK/$bag" --json --plot "$WORK/eval_$bag.png" >"$WORK/eval_$bag.json"
    cli eval --model "$WORK/model.npz" --data "$WORK/$bag" | tee "$WORK/eval_$bag.txt"
done

echo "== check: the MLP beats both baselines on every joint (7-step q and dq) on the unloaded held-out bags"
"$PY" - "$WORK" <<'EOF'
import json, sys
work = sys.argv[1]
ok = True
for bag in ("test_s100", "test_nominal_s101"):
    r = json.load(open(f"{work}/eval_{bag}.json"))
    for key in ("rollout7_rmse_q", "rollout7_rmse_dq"):
        for base in ("zero_change", "constant_velocity"):
            for j, (m, b) in enumerate(zip(r[key], r["baselines"][base][key])):
                if not m < b:
                    ok = False
                    print(f"FAIL {bag} {key} joint {r['joint_names'][j]}: MLP {m:.5f} >= {base} {b:.5f}")
print("all joints beat both baselines" if ok else "the model does NOT beat the baselines")
sys.exit(0 if ok else 1)
EOF
echo "== B-matrix check (model dDq/du against finite differences of the plant)"
"$PY" - "$WORK/model.npz" <<'EOF' | tee "$WORK/b_check.txt"
import sys
import numpy as np
from reach_nnmpc.arm import CONTROLLED_JOINTS, joint_by_name
from reach_nnmpc.driver.protocol import Mode
from reach_nnmpc.model.modelfile import load_model
from reach_nnmpc.sim.mujoco_arm import MujocoArm
from reach_nnmpc.sim.params import ArmParams

model = load_model(sys.argv[1]).fast
specs = [joint_by_name(n) for n in CONTROLLED_JOINTS]
arm = MujocoArm(ArmParams.nominal(), None, seed=0)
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
EOF
cp "$WORK/model.npz" "$OUT"
echo "wrote $OUT"
