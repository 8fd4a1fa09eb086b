#!/usr/bin/env bash
# The main job on an embedded default: set-up (idempotent), then `python -m seabo.demo`
# (make data with a scripted Hopper gait, relabel it with SEABO, print the agreement).
# Usage: bash scripts/demo.sh [--plot demo.png] [--root DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/python -m seabo.demo "$@"
