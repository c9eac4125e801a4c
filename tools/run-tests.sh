#!/usr/bin/env bash
# The test command (README "Tests"): set up everything on a fresh machine, then lint, type-check, test, colcon build.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/bootstrap.sh
export PATH="$PWD/.venv/bin:$PATH"
# Several processes talk over DDS in the tests: Fast DDS's default SHM transport loses messages between processes
# on these machines; UDPv4 does not. A per-run domain keeps parallel runs apart.
export FASTDDS_BUILTIN_TRANSPORTS=UDPv4
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( $$ % 100 + 101 ))}
export MPLBACKEND=Agg
echo "== ruff"; ruff check reach_nnmpc test bench launch
echo "== mypy"; mypy
echo "== pytest"; python -m pytest "$@"
