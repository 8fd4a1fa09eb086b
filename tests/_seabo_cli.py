"""Helpers shared by tests/test_datasets*.py and tests/test_cli*.py: find (or build) the
`seabo` binary, make a private copy of ../shared/minari, run commands."""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import shutil
import subprocess

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED = pathlib.Path(os.environ.get("SEABO_SHARED", REPO.parent / "shared")).resolve() / "minari"


_BIN = None


def _works(exe) -> bool:
    try:
        return subprocess.run([exe, "--version"], capture_output=True, timeout=60).returncode == 0
    except OSError:
        return False


def seabo_bin() -> str:
    """The `seabo` command to test: $SEABO_BIN; else the `seabo` console script on PATH (the
    release-built Python package); else a cargo-built binary (release, then debug); else build
    one with cargo."""
    global _BIN
    if _BIN:
        return _BIN
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    candidates = [
        os.environ.get("SEABO_BIN"),
        shutil.which("seabo"),
        target / "release" / "seabo",
        target / "debug" / "seabo",
    ]
    for c in candidates:
        if c and pathlib.Path(c).exists() and _works(c):
            _BIN = str(c)
            return _BIN
    if shutil.which("cargo"):
        subprocess.run(["cargo", "build", "--release", "-p", "seabo-cli"], cwd=REPO, check=True)
        _BIN = str(target / "release" / "seabo")
        return _BIN
    raise RuntimeError("no seabo command: set SEABO_BIN, `pip install .`, or `cargo build --release -p seabo-cli`")


def cargo_bin() -> str:
    """The cargo-built `seabo` of this checkout (built if missing): its default features include
    burn's autodiff reference (`--gradient-backend burn`), which the Python package leaves out."""
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    exe = target / "release" / "seabo"
    if not (exe.exists() and _works(exe)):
        subprocess.run(["cargo", "build", "--release", "-p", "seabo-cli"], cwd=REPO, check=True)
    return str(exe)


def run(args, root, check=True, exe=None, **kw):
    """Runs `seabo ARGS` (or `exe ARGS`) with MINARI_DATASETS_PATH=root; returns the CompletedProcess."""
    env = dict(os.environ, MINARI_DATASETS_PATH=str(root))
    p = subprocess.run([exe or seabo_bin(), *map(str, args)], env=env, capture_output=True, text=True, **kw)
    if check and p.returncode != 0:
        raise AssertionError(f"seabo {' '.join(map(str, args))} failed ({p.returncode}):\n{p.stderr}")
    return p


def run_json(args, root, exe=None):
    return json.loads(run([*args, "--json"], root, exe=exe).stdout)


def copy_shared(tmp_path: pathlib.Path, ids=("expert-v0", "medium-v0")) -> pathlib.Path:
    """Copies the chosen shared Hopper datasets into tmp_path/minari (writable) and returns it."""
    root = tmp_path / "minari"
    for i in ids:
        src = SHARED / "seabo-bench" / "hopper" / i
        shutil.copytree(src, root / "seabo-bench" / "hopper" / i)
    for ns in (root / "seabo-bench", root / "seabo-bench" / "hopper"):
        (ns / "namespace_metadata.json").write_text("{}")
    for p in root.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    return root


def tree_digest(path: pathlib.Path) -> dict:
    """sha256 of every file under path (relative names)."""
    return {
        str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(path.rglob("*"))
        if p.is_file()
    }


def load(root, dataset_id):
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    import minari

    return minari.load_dataset(dataset_id)


def seabo_reference(expert_eps, eps, beta=0.5, alpha=1.0):
    """SEABO rewards computed independently with scipy's cKDTree (mode sas, Euclidean, k=1, /|A|)."""
    import numpy as np
    from scipy.spatial import cKDTree

    def keys(e):
        o = np.asarray(e.observations, dtype=np.float64)
        a = np.asarray(e.actions, dtype=np.float64)
        return np.concatenate([o[:-1], a, o[1:]], axis=1)

    tree = cKDTree(np.concatenate([keys(e) for e in expert_eps]))
    out = []
    for e in eps:
        d, _ = tree.query(keys(e), k=1)
        out.append(alpha * np.exp(-beta * d / np.asarray(e.actions).shape[1]))
    return out
