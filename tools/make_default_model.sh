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
cp "$WORK/model.npz" "$OUT"
echo "wrote $OUT"
