#!/usr/bin/env bash
# Creates .venv with exactly the packages of requirements/lock.txt (every transitive dependency at an exact version,
# hash-checked: runtime, the real rclpy from PyPI, test tools, build backend) and installs reach_nnmpc into it in
# editable mode. Installs from the lock only: nothing is resolved on this machine. Idempotent: a second run only
# checks. Needs Python 3.11 (the PyPI rclpy wheels are cp311). Refresh the lock with tools/lock.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null || PY=python3
# The lock must describe today's requirement files (a test checks this too).
"$PY" tools/check_lock.py || exit 1
stamp=.venv/.bootstrap-$(cat requirements/lock.txt setup.cfg | sha1sum | cut -c1-12)
if [ -f "$stamp" ]; then exit 0; fi
echo "[bootstrap] creating .venv with $($PY --version) from requirements/lock.txt" >&2
rm -rf .venv
"$PY" -m venv .venv
# pip's own exit status decides (PIPESTATUS), not the filter's: a failed install must fail the bootstrap.
pip_q() {
  .venv/bin/pip install -q --disable-pip-version-check "$@" 2>&1 | { grep -v "^WARNING: Location" || true; }
  return "${PIPESTATUS[0]}"
}
# --no-deps: the lock already lists every dependency; --require-hashes: each file must be the one locked.
# torch==2.13.0+cpu resolves to the CPU wheel on local disk (pip's find-links); a CUDA build is several GB.
pip_q --require-hashes --no-deps -r requirements/lock.txt
.venv/bin/python -c "import torch, rclpy, mujoco, nlopt, mcap_ros2, rosbags, pinocchio, hypothesis, serial
assert torch.__version__.startswith('2.13.0'), torch.__version__" \
  || { echo "[bootstrap] dependency check failed" >&2; exit 1; }
pip_q --no-deps --no-build-isolation --config-settings editable_mode=compat -e .
.venv/bin/python -c "import reach_nnmpc" || { echo "[bootstrap] reach_nnmpc not importable" >&2; exit 1; }
"$PY" tools/check_lock.py --venv .venv || { echo "[bootstrap] .venv differs from the lock" >&2; exit 1; }
rm -f .venv/.bootstrap-*; touch "$stamp"
echo "[bootstrap] done" >&2
