#!/usr/bin/env bash
# Every test: set-up (idempotent), then the Rust tests, then the Python tests.
# Usage: bash scripts/test.sh
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PATH="$PWD/.venv/bin:$PATH" VIRTUAL_ENV="$PWD/.venv"
echo "==> cargo test (release: reuses the extension build's artifacts)"
cargo test --workspace --release
echo "==> pytest"
python -m pytest tests
