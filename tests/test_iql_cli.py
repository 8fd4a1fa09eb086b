"""`seabo train` / `seabo eval` end to end on the shared Hopper data: a short IQL run with
dataset rewards and one with SEABO rewards, evaluation in Gymnasium's Hopper-v5, resume,
and the errors for bad inputs."""

from __future__ import annotations

import json
import os
import sys

import pytest

from _seabo_cli import cargo_bin, copy_shared, run, run_json, seabo_bin

STEPS = 200


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return copy_shared(tmp_path_factory.mktemp("iql"), ids=("expert-v0", "medium-v0"))


def _env():
    # The embedded interpreter finds gymnasium through the test interpreter's venv.
    os.environ.setdefault("VIRTUAL_ENV", sys.prefix)


def _lines(run_dir):
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_train_dataset_rewards_eval_and_resume(root, tmp_path):
    _env()
    out = tmp_path / "run"
    rep = run_json(
        [
            "train",
            "seabo-bench/hopper/medium-v0",
            "--steps",
            STEPS,
            "--eval-every",
            100,
            "--eval-episodes",
            2,
            "--log-every",
            50,
            "--checkpoint-every",
            100,
            "--out",
            out,
        ],
        root,
    )
    assert rep["steps"] == STEPS
    ev = rep["last_eval"]
    assert ev["step"] == STEPS and ev["episodes"] == 2
    # Normalised with the dataset's ref scores (about 15.98 and 3560.22).
    meta = json.loads((root / "seabo-bench/hopper/medium-v0/data/metadata.json").read_text())
    lo, hi = meta["ref_min_score"], meta["ref_max_score"]
    assert abs(lo - 15.98) < 0.01 and abs(hi - 3560.22) < 0.01
    assert abs(ev["normalized_mean"] - 100 * (ev["return_mean"] - lo) / (hi - lo)) < 1e-9
    lines = _lines(out)
    assert [l["step"] for l in lines if l["kind"] == "train"] == [50, 100, 150, 200]
    assert [l["step"] for l in lines if l["kind"] == "eval"] == [100, 200]
    assert all(l["critic_loss"] >= 0 and l["value_loss"] >= 0 for l in lines if l["kind"] == "train")
    assert all(len(l["returns"]) == 2 and len(l["normalized"]) == 2 for l in lines if l["kind"] == "eval")
    assert (out / "checkpoint.safetensors").stat().st_size > 100_000
    assert (out / "learning_curve.png").read_bytes()[:4] == b"\x89PNG"
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "finished" and record["step"] == STEPS and record["wall_time_s"] > 0
    assert record["request"]["config"]["iql"]["expectile"] == 0.7
    assert record["request"]["rewards"] == {"kind": "dataset"}
    assert record["label"] == "IQL on true rewards" and record["seabo_version"]
    assert sorted(p.name for p in out.iterdir()) == [
        "checkpoint.safetensors",
        "learning_curve.png",
        "metrics.jsonl",
        "run.json",
    ]

    # Evaluating the checkpoint again with the same seed gives the same return.
    again = run_json(["eval", out, "--episodes", 2, "--seed", str(1_000_003 * 0 + STEPS)], root)
    assert abs(again["return_mean"] - ev["return_mean"]) < 1e-6

    # A finished run resumes as a no-op; a fresh train into it is refused.
    rep = run_json(["train", "--resume", out, "--no-eval"], root)
    assert rep["steps"] == STEPS
    assert _lines(out) == lines
    p = run(["train", "seabo-bench/hopper/medium-v0", "--steps", 10, "--out", out, "--no-eval"], root, check=False)
    assert p.returncode != 0 and "already holds a run" in p.stderr


def test_train_seabo_rewards_in_process(root, tmp_path):
    _env()
    out = tmp_path / "seabo"
    rep = run_json(
        [
            "train",
            "seabo-bench/hopper/medium-v0",
            "--expert",
            "seabo-bench/hopper/expert-v0",
            "--steps",
            50,
            "--log-every",
            25,
            "--no-eval",
            "--out",
            out,
        ],
        root,
    )
    assert rep["steps"] == 50 and rep["last_eval"] is None
    req = json.loads((out / "run.json").read_text())["request"]
    assert req["rewards"]["kind"] == "seabo" and req["rewards"]["config"]["beta"] == 0.5
    assert req["rewards"]["expert"] == {"dataset": "seabo-bench/hopper/expert-v0", "episodes": {"best": 1}}


def test_bad_inputs_are_named(root, tmp_path):
    _env()
    p = run(
        ["train", "seabo-bench/hopper/medium-v0", "--steps", 10, "--env-id", "NoSuchEnv-v9", "--out", tmp_path / "x"],
        root,
        check=False,
    )
    assert p.returncode == 1 and "NoSuchEnv-v9" in p.stderr
    p = run(
        [
            "train",
            "seabo-bench/hopper/medium-v0",
            "--steps",
            10,
            "--expectile",
            "1.5",
            "--no-eval",
            "--out",
            tmp_path / "y",
        ],
        root,
        check=False,
    )
    assert p.returncode == 1 and "expectile" in p.stderr
    p = run(["eval", tmp_path / "nothing-here"], root, check=False)
    assert p.returncode == 1 and "not a seabo run directory" in p.stderr
    # a GPU backend this build was compiled without names the cargo feature to turn on (given
    # through the old flag name, which stays an alias of --gradient-backend)
    _refuses_backend(root, tmp_path / "z", "--iql-backend", "cuda", "cuda")


def _refuses_backend(root, out, flag, backend, feature):
    """`seabo train FLAG BACKEND` in a build without that backend: exit code 1, the cargo
    feature to turn on named, nothing written."""
    args = ["train", "seabo-bench/hopper/medium-v0", "--steps", 10, "--no-eval", flag, backend, "--out", out]
    p = run(args, root, check=False)
    assert p.returncode == 1 and f"--features {feature}" in p.stderr, p.stderr
    assert not out.exists()


def test_burn_backend_trains_like_the_fused_one(root, tmp_path):
    """The reference backend (burn autodiff) runs end to end and lands near the fused one, in
    the cargo-built binary; the Python package's command line, built without it, says how to
    get it."""
    _env()
    exe = cargo_bin()
    losses = {}
    for backend in ("fused", "burn"):
        out = tmp_path / backend
        run_json(
            [
                "train",
                "seabo-bench/hopper/medium-v0",
                "--steps",
                40,
                "--log-every",
                40,
                "--no-eval",
                "--hidden-size",
                32,
                "--gradient-backend",
                backend,
                "--out",
                out,
            ],
            root,
            exe=exe,
        )
        losses[backend] = next(r for r in _lines(out) if r["kind"] == "train")["critic_loss"]
    assert losses["fused"] == pytest.approx(losses["burn"], rel=1e-3), losses
    if seabo_bin() != exe:  # the pip-installed command
        _refuses_backend(root, tmp_path / "nb", "--gradient-backend", "burn", "burn-reference")


def test_python_train_is_the_command(root, tmp_path, monkeypatch):
    """seabo.train runs the same trainer as `seabo train`: same seed, same metrics; errors raise."""
    _env()
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    import seabo

    opts = dict(steps=60, seed=3, log_every=30, eval_every=60, eval_episodes=1)
    r = seabo.train("seabo-bench/hopper/medium-v0", out=tmp_path / "py", quiet=True, **opts)
    assert r.steps == 60 and r.run_dir == tmp_path / "py"
    assert r.last_eval["step"] == 60 and r.last_eval["episodes"] == 1
    assert r.learning_curve.read_bytes()[:4] == b"\x89PNG"
    assert [m["step"] for m in r.metrics("train")] == [30, 60]
    run_json(
        [
            "train",
            "seabo-bench/hopper/medium-v0",
            "--steps",
            60,
            "--seed",
            3,
            "--log-every",
            30,
            "--eval-every",
            60,
            "--eval-episodes",
            1,
            "--out",
            tmp_path / "cli",
        ],
        root,
    )
    assert _lines(tmp_path / "cli") == r.metrics()

    with pytest.raises(ValueError, match="unknown keyword `bogus`"):
        seabo.train("seabo-bench/hopper/medium-v0", out=tmp_path / "a", bogus=1)
    with pytest.raises(RuntimeError, match="NoSuchEnv-v9"):
        seabo.train("seabo-bench/hopper/medium-v0", out=tmp_path / "b", steps=5, env_id="NoSuchEnv-v9")
    with pytest.raises(FileExistsError, match="already holds a run"):
        seabo.train("seabo-bench/hopper/medium-v0", out=tmp_path / "py", steps=5, no_eval=True)
