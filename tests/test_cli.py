"""The `seabo` command's failure modes: clear errors, sources byte-identical, no half-written
dataset (also when killed or interrupted mid-write)."""

from __future__ import annotations

import os
import signal
import subprocess
import time

import h5py
import numpy as np
import pytest

from _seabo_cli import SHARED, copy_shared, load, run, seabo_bin, tree_digest

pytestmark = pytest.mark.skipif(not SHARED.exists(), reason="needs ../shared/minari")

EXPERT = "seabo-bench/hopper/expert-v0"
MEDIUM = "seabo-bench/hopper/medium-v0"


def visible_datasets(root):
    return sorted(
        str(p.parent.relative_to(root))
        for p in root.rglob("data")
        if p.is_dir() and not any(part.startswith(".") for part in p.relative_to(root).parts)
    )


@pytest.fixture
def root(tmp_path):
    return copy_shared(tmp_path)


def test_help_and_version():
    out = subprocess.run([seabo_bin(), "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "annotate" in out.stdout and "convert" in out.stdout and "info" in out.stdout
    out = subprocess.run([seabo_bin(), "annotate", "--help"], capture_output=True, text=True)
    for flag in (
        "--expert",
        "--expert-episodes",
        "--expert-ids",
        "--out",
        "--mode",
        "--k",
        "--alpha",
        "--beta",
        "--metric",
        "--no-action-dim",
        "--bias",
        "--format",
        "--force",
        "--json",
    ):
        assert flag in out.stdout, flag


def test_bad_inputs(root, tmp_path):
    before = tree_digest(root)
    datasets = visible_datasets(root)

    def fails(args, *needles):
        p = run(args, root, check=False)
        assert p.returncode == 1, (args, p.returncode, p.stderr)
        for n in needles:
            assert n in p.stderr, (n, p.stderr)
        return p.stderr

    fails(["annotate", "seabo-bench/hopper/nope-v0", "--expert", EXPERT, "--out", "xx/y-v0"], "not found", "nope-v0")
    fails(["annotate", MEDIUM, "--expert", "no/such-v3", "--out", "xx/y-v0"], "not found")
    fails(["annotate", MEDIUM, "--expert", EXPERT, "--out", EXPERT], "already exists", "--force")
    fails(["annotate", MEDIUM, "--expert", EXPERT, "--out", MEDIUM, "--force"], "never modified in place")
    fails(["annotate", MEDIUM, "--expert", EXPERT, "--out", "bad id"], "malformed dataset id")
    fails(
        ["annotate", MEDIUM, "--expert", EXPERT, "--expert-ids", "5000", "--out", "xx/y-v0"],
        "episode 5000 does not exist",
    )
    fails(["annotate", MEDIUM, "--expert", EXPERT, "--k", "0", "--out", "xx/y-v0"], "k must be")
    # unwritable output folder: the datasets root is a file
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    fails(["annotate", MEDIUM, "--expert", EXPERT, "--out", "xx/y-v0", "--root", blocker], "cannot create")
    # expert of another observation width: a D4RL file with 5-wide observations
    with h5py.File(tmp_path / "narrow.hdf5", "w") as f:
        f["observations"] = np.zeros((10, 5), np.float32)
        f["actions"] = np.zeros((10, 3), np.float32)
        f["rewards"] = np.zeros(10, np.float32)
        f["terminals"] = np.zeros(10, bool)
        f["timeouts"] = np.r_[np.zeros(9, bool), True]
    fails(["annotate", MEDIUM, "--expert", tmp_path / "narrow.hdf5", "--out", "xx/y-v0"], "width 5", "11")
    # truncated and corrupt HDF5 sources
    bad = root / "seabo-bench/hopper/bad-v0/data"
    bad.mkdir(parents=True)
    (bad / "metadata.json").write_text((root / EXPERT / "data/metadata.json").read_text())
    data = (root / EXPERT / "data/main_data.hdf5").read_bytes()
    (bad / "main_data.hdf5").write_bytes(data[: len(data) // 3])
    fails(["annotate", "seabo-bench/hopper/bad-v0", "--expert", EXPERT, "--out", "xx/y-v0"], "main_data.hdf5")
    (bad / "main_data.hdf5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"garbage" * 100)
    fails(["info", "seabo-bench/hopper/bad-v0"], "not an HDF5 file")
    (tmp_path / "random.hdf5").write_bytes(os.urandom(4096))
    fails(["convert", tmp_path / "random.hdf5", "--out", "xx/y-v0"], "random.hdf5")
    import shutil

    shutil.rmtree(root / "seabo-bench/hopper/bad-v0")
    assert tree_digest(root) == before, "sources must stay byte-identical"
    assert visible_datasets(root) == datasets, "no dataset may be left behind"
    assert not list(root.rglob(".seabo-tmp-*")), "no temporary folder may be left behind"


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_killed_mid_write_leaves_no_dataset(root, sig):
    before = tree_digest(root)
    args = [
        seabo_bin(),
        "annotate",
        MEDIUM,
        "--expert",
        MEDIUM,
        "--expert-episodes",
        "455",
        "--out",
        "seabo-bench/hopper/killed-v0",
        "--quiet",
    ]
    env = dict(os.environ, MINARI_DATASETS_PATH=str(root))
    p = subprocess.Popen(args, env=env, stderr=subprocess.PIPE, text=True)
    # wait until the temporary folder appears (the write has started), then strike
    deadline = time.time() + 120
    while time.time() < deadline and p.poll() is None and not list(root.rglob(".seabo-tmp-killed*")):
        time.sleep(0.005)
    if p.poll() is None:
        p.send_signal(sig)
    rc = p.wait(60)
    target = root / "seabo-bench/hopper/killed-v0"
    if rc == 0:  # finished before the signal landed: then it must be complete
        load(root, "seabo-bench/hopper/killed-v0")
    else:
        assert not target.exists()
        if sig == signal.SIGINT:
            assert rc == 130, p.stderr.read()
            assert not list(root.rglob(".seabo-tmp-*"))
    assert tree_digest(root / MEDIUM) == {k[len(MEDIUM) + 1 :]: v for k, v in before.items() if k.startswith(MEDIUM)}
    # a later run cleans up what a killed one left and succeeds
    run(["annotate", MEDIUM, "--expert", EXPERT, "--out", "seabo-bench/hopper/after-v0", "--quiet"], root)
    assert not list(root.rglob(".seabo-tmp-*"))
    assert load(root, "seabo-bench/hopper/after-v0").total_steps == 200066


def test_force_replaces_and_info_reports(root):
    run(["annotate", EXPERT, "--expert", "self", "--out", "seabo-bench/hopper/e-v0"], root)
    run(
        [
            "annotate",
            EXPERT,
            "--expert",
            "self",
            "--expert-episodes",
            "3",
            "--out",
            "seabo-bench/hopper/e-v0",
            "--force",
        ],
        root,
    )
    ds = load(root, "seabo-bench/hopper/e-v0")
    assert ds.storage.metadata["seabo"]["expert_episode_ids"][0] == 80
    assert len(ds.storage.metadata["seabo"]["expert_episode_ids"]) == 3
    import json

    info = json.loads(run(["info", MEDIUM, "--expert", EXPERT, "--json"], root).stdout)
    assert info["episodes"] == 455 and info["steps"] == 200066
    assert info["observation_space"]["shape"] == [11]
    s = info["seabo_rewards"]
    assert 0 < s["reward"]["min"] <= s["reward"]["max"] <= 1
    assert -1 <= s["pearson_per_step"] <= 1 and -1 <= s["spearman_per_episode"] <= 1
    # agreement computed independently
    from scipy.stats import pearsonr, spearmanr

    from _seabo_cli import seabo_reference

    src, exp = load(root, MEDIUM), load(root, EXPERT)
    eps = list(src.iterate_episodes())
    ref = seabo_reference([exp[80]], eps)
    flat, true = np.concatenate(ref), np.concatenate([e.rewards for e in eps])
    assert abs(s["pearson_per_step"] - pearsonr(flat, true)[0]) < 1e-9
    assert abs(s["spearman_per_episode"] - spearmanr([r.sum() for r in ref], [e.rewards.sum() for e in eps])[0]) < 1e-9
    text = run(["info", MEDIUM], root).stdout
    assert "455" in text and "200066" in text
    lo, hi = src.storage.metadata["ref_min_score"], src.storage.metadata["ref_max_score"]
    norm = 100 * (np.mean([e.rewards.sum() for e in eps]) - lo) / (hi - lo)
    assert f"(dataset; normalized mean return {norm:.1f})" in text


def test_info_scores_with_the_reference_table_where_the_dataset_has_none(root):
    """A dataset without ref_min_score / ref_max_score (Minari's mujoco/* sets) is scored with
    seabo's reference table of its env, and says so."""
    import json

    meta_path = root / MEDIUM / "data" / "metadata.json"
    meta = json.loads(meta_path.read_text())
    del meta["ref_min_score"], meta["ref_max_score"]
    meta_path.write_text(json.dumps(meta))
    info = json.loads(run(["info", MEDIUM, "--json"], root).stdout)
    ref = info["score_reference"]
    assert info["ref_min_score"] is None and ref["source"].startswith("seabo reference table")
    assert ref["min"] < ref["max"]
    assert "seabo reference table" in run(["info", MEDIUM], root).stdout


def test_info_plot_writes_a_png(root, tmp_path):
    png = tmp_path / "returns.png"
    out = run(["info", EXPERT, "--expert", "self", "--plot", png], root).stdout
    assert str(png) in out
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    p = run(["info", EXPERT, "--plot", png], root, check=False)
    assert p.returncode == 1 and "--plot needs --expert" in p.stderr


def test_the_cargo_binary_hands_sweep_and_report_to_python(tmp_path):
    """A `cargo install`ed `seabo` has no Ray inside: `seabo sweep|report` run `python -m seabo`
    with the Python that has seabo ($SEABO_PYTHON), and say what to install when it has none."""
    import sys
    import venv

    from _seabo_cli import REPO

    exe = REPO / "target" / "release" / "seabo"
    if not exe.exists():
        pytest.skip("no cargo-built target/release/seabo")
    assert "sweep" in subprocess.run([exe, "--help"], capture_output=True, text=True, check=True).stdout
    env = dict(os.environ, SEABO_PYTHON=sys.executable)
    for cmd in ("sweep", "report"):
        p = subprocess.run([exe, cmd, "--help"], capture_output=True, text=True, env=env)
        assert p.returncode == 0 and p.stdout.startswith(f"usage: seabo {cmd}"), p.stdout + p.stderr
    bare = tmp_path / "bare"
    venv.create(bare, with_pip=False)
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    env["SEABO_PYTHON"] = str(bare / "bin" / "python")
    p = subprocess.run([exe, "sweep", "x.toml"], capture_output=True, text=True, env=env)
    assert p.returncode == 1 and "has no seabo package" in p.stderr and "pip install" in p.stderr, p.stderr
