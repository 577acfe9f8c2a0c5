#!/usr/bin/env bash
# Check the LeRobot export against the real lerobot package, installed in a venv of its own
# (lerobot 0.4.4 pins torch < 2.11 and pulls a CUDA torch: several GB, kept apart from ours).
#
#   scripts/lerobot_check.sh [VENV]      # VENV default: $NVS_LEROBOT_VENV or .venv-lerobot
#
# Builds VENV with lerobot if it lacks it, then runs the opt-in test in our own environment
# (python on PATH with nvs-desk[dev]): it exports a small collected dataset, and
# scripts/lerobot_check.py loads it with LeRobotDataset in VENV (frames, actions, tasks, fps,
# decoded video, action chunks) and runs one ACT and one Diffusion Policy training step.
set -euo pipefail
cd "$(dirname "$0")/.."
LEROBOT_VERSION=0.4.4
venv="${1:-${NVS_LEROBOT_VENV:-.venv-lerobot}}"
if ! "$venv/bin/python" -c "import lerobot" 2>/dev/null; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install "lerobot==$LEROBOT_VERSION"
fi
NVS_LEROBOT_VENV="$(cd "$venv" && pwd)" python -m pytest tests/test_lerobot.py -m slow -s
