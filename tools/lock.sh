#!/usr/bin/env bash
# Refresh requirements/lock.txt, the exact set of packages (every transitive dependency, with hashes) that
# tools/bootstrap.sh and CI install, from the requirement files with pip-tools' pip-compile:
#
#     tools/lock.sh              keep today's pins where the requirement files still allow them
#     tools/lock.sh --upgrade    move every package to the newest release the requirement files allow
#
# Then run the tests (tools/run-tests.sh reinstalls .venv from the new lock) and commit both files. The lock is for
# Linux x86_64, CPython 3.11 (the PyPI rclpy wheels are cp311); torch resolves to the CPU build on local disk.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null || PY=python3
tools=build/lock-tools
if [ ! -x "$tools/bin/pip-compile" ]; then
  "$PY" -m venv "$tools"
  "$tools/bin/pip" install -q "pip-tools==7.7.0"
fi
"$tools/bin/pip-compile" --quiet --generate-hashes --allow-unsafe --strip-extras --no-emit-index-url \
  --no-emit-find-links --output-file=requirements/lock.txt "$@" \
  requirements/build.txt requirements/ros.txt requirements/runtime.txt requirements/test.txt
"$PY" tools/check_lock.py --stamp
echo "[lock] wrote requirements/lock.txt ($(grep -cE '^[A-Za-z0-9]' requirements/lock.txt) packages)" >&2
