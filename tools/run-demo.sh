#!/usr/bin/env bash
# The main job (README "Two commands"): set up everything on a fresh machine, then run the simulated closed loop
# end to end — emulator (MuJoCo arm behind a pty), driver_node, nnmpc_node, logger_node — and report the result.
# Arguments go to `reach-nnmpc demo` (default: the paper's wrench case with the NNMPC).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/bootstrap.sh
export PATH="$PWD/.venv/bin:$PATH"
export FASTDDS_BUILTIN_TRANSPORTS=UDPv4   # Fast DDS's default SHM transport loses messages between processes here
export MPLBACKEND=Agg
exec reach-nnmpc demo "$@"
