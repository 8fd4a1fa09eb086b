"""Shared fixtures: the ../shared Minari hopper datasets, read with h5py (independent of seabo)."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def load_benchmark(name: str):
    """The script `benchmarks/{name}.py` as a module (its folder on `sys.path`: the reference
    scripts import their peers from there)."""
    if str(BENCHMARKS) not in sys.path:
        sys.path.insert(0, str(BENCHMARKS))
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def built_example(name: str) -> Path:
    """seabo-learn's example `name`, built (release); the test skips when the example is missing
    or does not build."""
    root = BENCHMARKS.parent
    if not (root / "crates" / "seabo-learn" / "examples" / f"{name}.rs").exists():
        pytest.skip(f"no example {name} (crates/seabo-learn/examples/{name}.rs)")
    cmd = ["cargo", "build", "--release", "-q", "--workspace", "--example", name]
    p = subprocess.run(cmd, cwd=root, capture_output=True, text=True)
    if p.returncode != 0:
        pytest.skip(f"the {name} example does not build ({' '.join(cmd)}):\n{p.stderr[-3000:]}")
    return Path(os.environ.get("CARGO_TARGET_DIR", root / "target")) / "release" / "examples" / name


SHARED = Path(os.environ.get("SEABO_SHARED", Path(__file__).resolve().parents[1] / ".." / "shared")).resolve()
MINARI_ROOT = SHARED / "minari"


# Ray's modules share one worker: a `ray.init()` with no address joins the newest local
# cluster, which may be another test's.
RAY_MODULES = {"test_sweep", "test_sweep_cluster"}
# The longest groups go first, so that none of them is the last to start.
LONG_GROUPS = ["ray", "test_wheel", "test_labellers"]


def pytest_collection_modifyitems(items):
    """Under pytest-xdist (`-n N --dist loadgroup`, as scripts/test.sh runs) each module's tests
    stay on one worker, so its module fixtures (a wheel build, a trained run) are made once."""
    group = {}
    for item in items:
        module = item.module.__name__.rpartition(".")[2]
        group[item.nodeid] = "ray" if module in RAY_MODULES else module
        item.add_marker(pytest.mark.xdist_group(group[item.nodeid]))
    rank = {g: i for i, g in enumerate(LONG_GROUPS)}
    items.sort(key=lambda item: rank.get(group[item.nodeid], len(rank)))


def shared_hopper_root(*datasets: str):
    """A module fixture's body: `MINARI_DATASETS_PATH` set to the shared Minari root while it
    runs (skipped when one of `datasets` is not there), the root yielded."""
    missing = [d for d in datasets if not (MINARI_ROOT / d).exists()]
    if missing:
        pytest.skip(f"shared datasets {', '.join(missing)} not found under {MINARI_ROOT}")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MINARI_DATASETS_PATH", str(MINARI_ROOT))
        yield MINARI_ROOT


def reference_smoke(script, root, out, record: str, *args: str):
    """A learning-check reference's smoke run (`--smoke --seeds 5`, `args` added, its records
    in `out`) on the shared Minari root `root`: the finished process, its first evaluations
    (steps 100 and 200) and score checked, and the record `{record}-s5.json`."""
    env = dict(os.environ, MINARI_DATASETS_PATH=str(root))
    cmd = [sys.executable, str(script), "--smoke", "--seeds", "5", *args, "--out", str(out), "--seabo-runs", str(out)]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    rec = json.loads((Path(out) / f"{record}-s5.json").read_text())
    assert [e["step"] for e in rec["evals"]] == [100, 200] and np.isfinite(rec["score"])
    assert rec["score"] == pytest.approx(np.mean([e["normalized_mean"] for e in rec["evals"]]))
    return p, rec


def read_episodes(dataset_id: str):
    """All episodes of a shared Minari hdf5 dataset as dicts of numpy arrays."""
    path = MINARI_ROOT / dataset_id / "data" / "main_data.hdf5"
    if not path.exists():
        pytest.skip(f"shared dataset {dataset_id} not found at {path}")
    episodes = []
    with h5py.File(path, "r") as f:
        for name in sorted(f.keys(), key=lambda n: int(n.split("_")[1])):
            g = f[name]
            episodes.append(
                {
                    "id": int(name.split("_")[1]),
                    "observations": g["observations"][()],
                    "actions": g["actions"][()],
                    "rewards": g["rewards"][()],
                    "terminations": g["terminations"][()],
                    "truncations": g["truncations"][()],
                }
            )
    return episodes


def transitions(episodes):
    """(observations, actions, next_observations) stacked over episodes."""
    s = np.concatenate([e["observations"][:-1] for e in episodes])
    a = np.concatenate([e["actions"] for e in episodes])
    s2 = np.concatenate([e["observations"][1:] for e in episodes])
    return s, a, s2


@pytest.fixture(scope="session")
def hopper_expert():
    """The best-return episode of seabo-bench/hopper/expert-v0, as (s, a, s')."""
    eps = read_episodes("seabo-bench/hopper/expert-v0")
    best = max(eps, key=lambda e: e["rewards"].sum())
    return transitions([best])


@pytest.fixture(scope="session")
def hopper_medium():
    """All transitions of seabo-bench/hopper/medium-v0, as (s, a, s')."""
    return transitions(read_episodes("seabo-bench/hopper/medium-v0"))
