#!/usr/bin/env bash
# One-time (idempotent) set-up of a development checkout:
#   - Debian packages the build needs (cmake, for the statically built HDF5),
#   - a virtual environment in .venv with the Python dependencies from PyPI,
#   - the `seabo` Python package with its Rust extension, built in release mode.
# Usage: bash scripts/setup.sh          (then: source .venv/bin/activate)
set -euo pipefail
cd "$(dirname "$0")/.."

need_apt=()
command -v cmake >/dev/null 2>&1 || need_apt+=(cmake)
command -v cc >/dev/null 2>&1 || need_apt+=(build-essential)
if ((${#need_apt[@]})); then
    echo "==> installing Debian packages: ${need_apt[*]}"
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO apt-get update -qq && $SUDO apt-get install -y -qq "${need_apt[@]}"
fi

if ! command -v cargo >/dev/null 2>&1; then
    echo "error: cargo not found; install Rust from https://rustup.rs and rerun" >&2
    exit 1
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    echo "==> creating .venv"
    "$PY" -m venv .venv
fi
echo "==> installing Python dependencies"
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q "maturin>=1.7,<2" ruff numpy scipy "gymnasium[mujoco]>=1.0" "minari>=0.5" h5py pytest matplotlib tqdm
# seabo sweep runs on Ray; its report is checked against rliable, which needs pandas < 3.
.venv/bin/python -m pip install -q ray rliable "pandas<3"
# HDF5 (built from source by hdf5-metno-src) needs CMake >= 3.26, newer than Debian 12 ships: take it from PyPI
# (.venv/bin comes first on PATH for the builds); pyarrow lets Minari read and write arrow datasets.
.venv/bin/python -m pip install -q "cmake>=3.26" pyarrow safetensors
# TensorBoard and W&B logging (tensorboardX writes, tensorboard's own reader checks it; wandb runs offline in the tests).
.venv/bin/python -m pip install -q "tensorboardX>=2.6" tensorboard wandb
.venv/bin/python -m pip install -q "gymnasium-robotics>=1.2"  # seabo[robotics]: SEABO-PointMaze/AntMaze/Adroit, tests/test_robotics.py (~3 s, 51 MB)

echo "==> building the seabo extension (release)"
VIRTUAL_ENV="$PWD/.venv" PATH="$PWD/.venv/bin:$PATH" .venv/bin/maturin develop --release -q
.venv/bin/python -c "import seabo; print('seabo', seabo.__version__, 'ready in .venv')"
