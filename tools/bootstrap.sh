#!/usr/bin/env bash
# Creates .venv with every pinned dependency (runtime, real rclpy from PyPI, test tools) and installs reach_nnmpc
# into it in editable mode. Idempotent: a second run only checks. Needs Python 3.11 (the PyPI rclpy wheels are cp311).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null || PY=python3
stamp=.venv/.bootstrap-$(cat requirements/*.txt setup.cfg | sha1sum | cut -c1-12)
if [ -f "$stamp" ]; then exit 0; fi
echo "[bootstrap] creating .venv with $($PY --version)" >&2
"$PY" -m venv .venv
# pip's own exit status decides (PIPESTATUS), not the filter's: a failed install must fail the bootstrap.
pip_q() {
  .venv/bin/pip install -q --disable-pip-version-check "$@" 2>&1 | { grep -v "^WARNING: Location" || true; }
  return "${PIPESTATUS[0]}"
}
# torch first, pinned: a CPU build on local disk; anything unpinned would pull a multi-GB CUDA build.
pip_q torch==2.13.0
pip_q -r requirements/runtime.txt -r requirements/ros.txt -r requirements/test.txt
.venv/bin/python -c "import torch, rclpy, mujoco, nlopt, mcap_ros2, rosbags, pinocchio, hypothesis, serial
assert torch.__version__.startswith('2.13.0'), torch.__version__" \
  || { echo "[bootstrap] dependency check failed" >&2; exit 1; }
pip_q --no-deps --no-build-isolation --config-settings editable_mode=compat -e .
.venv/bin/python -c "import reach_nnmpc" || { echo "[bootstrap] reach_nnmpc not importable" >&2; exit 1; }
rm -f .venv/.bootstrap-*; touch "$stamp"
echo "[bootstrap] done" >&2
