"""The training API from Python: run records, safetensors checkpoints that numpy (and PyTorch,
when installed) read, `seabo.load_policy` and `seabo.evaluate`, BC and presets, options and
their documented defaults."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from _seabo_cli import REPO, copy_shared, run, run_json

MEDIUM = "seabo-bench/hopper/medium-v0"
EXPERT = "seabo-bench/hopper/expert-v0"


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return copy_shared(tmp_path_factory.mktemp("api"), ids=("expert-v0", "medium-v0"))


@pytest.fixture(scope="module")
def trained(root, tmp_path_factory):
    """One short IQL + SEABO run with an evaluation, shared by the tests below."""
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    import seabo

    out = tmp_path_factory.mktemp("runs") / "seabo"
    r = seabo.train(
        MEDIUM,
        expert=EXPERT,
        out=out,
        quiet=True,
        steps=60,
        seed=1,
        hidden_size=32,
        batch_size=64,
        eval_every=60,
        eval_episodes=2,
        eval_obs_noise=0.01,
    )
    return r


def test_the_run_record_names_everything(trained):
    rec = trained.record()
    assert rec["status"] == "finished" and rec["step"] == 60 and rec["wall_time_s"] > 0
    assert rec["seabo_version"]
    req = rec["request"]
    assert req["config"]["algo"] == "iql" and req["config"]["eval"]["obs_noise"] == 0.01
    assert req["rewards"]["kind"] == "seabo" and req["rewards"]["expert"]["dataset"] == EXPERT
    assert rec["expert"]["episode_ids"] and rec["expert"]["transitions"] == 1000
    assert trained.label.startswith("IQL + SEABO (best episode of ")
    ev = trained.metrics("eval")[-1]
    assert len(ev["returns"]) == 2 and len(ev["normalized"]) == 2 and ev["obs_noise"] == 0.01
    assert ev["normalized_mean"] == pytest.approx(np.mean(ev["normalized"]))


def test_checkpoints_are_safetensors_that_numpy_and_torch_read(trained):
    from safetensors.numpy import load_file

    path = trained.run_dir / "checkpoint.safetensors"
    t = load_file(str(path))
    assert t["actor.0.weight"].shape == (32, 11) and t["actor.2.weight"].shape == (3, 32)
    assert t["q1.0.weight"].shape == (32, 14) and t["value.2.bias"].shape == (1,)
    assert t["target_q1.0.weight"].dtype == np.float32 and "adam_m.actor.0.weight" in t
    from safetensors import safe_open

    with safe_open(str(path), framework="np") as f:
        header = json.loads(f.metadata()["seabo"])
    assert header["step"] == 60 and header["config"]["iql"]["hidden_size"] == 32
    try:
        from safetensors.torch import load_file as torch_load
    except ImportError:
        return
    tt = torch_load(str(path))
    assert np.array_equal(tt["actor.1.weight"].numpy(), t["actor.1.weight"])


def test_load_policy_and_evaluate_agree(trained):
    import gymnasium as gym
    import seabo

    policy = seabo.load_policy(trained.run_dir)
    assert (policy.obs_dim, policy.action_dim) == (11, 3)
    env = gym.make("Hopper-v5")
    obs, _ = env.reset(seed=5)
    a = policy(obs)
    assert a.shape == (3,) and np.all(np.abs(a) <= 1.0)
    batch = policy(np.stack([obs, obs]))
    assert batch.shape == (2, 3) and np.allclose(batch[0], a)
    with pytest.raises(ValueError, match="width 4"):
        policy(np.zeros(4))
    with pytest.raises(ValueError, match=r"non-finite value \(nan\) at row 0, column 0"):
        policy(np.full(11, np.nan))
    with pytest.raises(ValueError, match=r"non-finite value \(inf\) at row 1, column 2"):
        policy(np.stack([obs, np.where(np.arange(11) == 2, np.inf, obs)]))
    # The numpy policy plays the same episode as the Rust one, seeded alike.
    ret, done = 0.0, False
    while not done:
        obs, r, term, trunc, _ = env.step(policy(obs))
        ret += r
        done = term or trunc
    rec = seabo.evaluate(trained.run_dir, episodes=1, seed=5)
    assert rec["returns"][0] == pytest.approx(ret, rel=1e-3, abs=1e-3)
    assert rec["step"] == 60 and len(rec["normalized"]) == 1
    noisy = seabo.evaluate(trained.run_dir, episodes=1, seed=5, obs_noise=0.5)
    assert noisy["obs_noise"] == 0.5 and noisy["returns"][0] != rec["returns"][0]


def test_old_checkpoints_and_missing_runs_give_clear_errors(tmp_path):
    import seabo

    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "checkpoint.iql").write_bytes(b"SEABO-IQL/1\n")
    with pytest.raises(ValueError, match="old checkpoint.iql format.*train the run again"):
        seabo.load_policy(tmp_path / "old")
    with pytest.raises(ValueError, match="not a seabo run directory"):
        seabo.evaluate(tmp_path / "nothing")


def test_bc_and_presets_from_python(root, tmp_path):
    import seabo

    bc = seabo.train(MEDIUM, out=tmp_path / "bc", algo="bc", steps=20, hidden_size=16, no_eval=True, quiet=True)
    assert bc.label == "BC" and bc.record()["request"]["rewards"] == {"kind": "none"}
    top = seabo.train(
        MEDIUM, out=tmp_path / "top", algo="bc", top_fraction=0.1, steps=5, hidden_size=16, no_eval=True, quiet=True
    )
    assert top.label == "10%-BC" and top.record()["request"]["config"]["bc"]["top_fraction"] == 0.1
    am = seabo.train(
        MEDIUM,
        out=tmp_path / "am",
        preset="antmaze",
        steps=5,
        hidden_size=16,
        no_eval=True,
        quiet=True,
        set={"iql.max_weight": 50.0},
    )
    cfg = am.record()["request"]["config"]
    assert (cfg["iql"]["expectile"], cfg["iql"]["temperature"], cfg["iql"]["max_weight"]) == (0.9, 10.0, 50.0)
    with pytest.raises(ValueError, match="algo bc trains on no rewards"):
        seabo.train(MEDIUM, out=tmp_path / "x", algo="bc", expert=EXPERT)
    with pytest.raises(ValueError, match="unknown preset"):
        seabo.train(MEDIUM, out=tmp_path / "y", preset="franka")
    with pytest.raises(ValueError, match="iql.nope"):
        seabo.train(MEDIUM, out=tmp_path / "z", set={"iql.nope": 1})


def test_defaults_are_written_once(root):
    """--help, seabo.run_options(), the table in docs/cli.md and TrainConfig::default() agree."""
    import seabo

    opts = seabo.run_options()
    defaults = seabo.training.train_defaults()
    assert opts["expectile"].endswith(f"[default: {defaults['iql']['expectile']}]")
    assert opts["steps"].endswith(f"[default: {defaults['steps']}]")
    assert opts["eval_every"].endswith(f"[default: {defaults['eval']['every']}]")
    help_text = run(["train", "--help"], root).stdout
    for name, text in opts.items():
        flag = "--" + name.replace("_", "-")
        assert flag in help_text, flag
        default = re.search(r"\[default: ([^\]]*)\]$", text).group(1)
        assert f"[default: {default}]" in " ".join(help_text.split()), (flag, default)
    sys.path.insert(0, str(REPO / "scripts"))
    from options_table import table

    assert table() in (REPO / "docs" / "cli.md").read_text(), (
        "docs/cli.md's run-option table is stale: regenerate it with `python scripts/options_table.py`"
    )


def test_python_m_seabo_and_completions(root):
    p = subprocess.run([sys.executable, "-m", "seabo", "--help"], capture_output=True, text=True, check=True)
    assert "annotate" in p.stdout and "train" in p.stdout
    bash = run(["completions", "bash"], root).stdout
    assert "_seabo()" in bash and "--expectile" in bash
    assert "complete -c seabo" in run(["completions", "fish"], root).stdout


def test_tensorboard_event_files_hold_the_evaluation_scalars(root, tmp_path):
    """--tensorboard writes event files (tensorboardX) that TensorBoard's own reader opens."""
    pytest.importorskip("tensorboardX")
    os.environ.setdefault("VIRTUAL_ENV", sys.prefix)  # the binary's embedded Python finds the venv
    event_accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    out = tmp_path / "tb"
    run_json(
        [
            "train",
            MEDIUM,
            "--steps",
            40,
            "--log-every",
            20,
            "--eval-every",
            20,
            "--eval-episodes",
            1,
            "--hidden-size",
            16,
            "--tensorboard",
            "--out",
            out,
        ],
        root,
    )
    files = list((out / "tensorboard").glob("events.out.tfevents.*"))
    assert files, list(out.iterdir())
    acc = event_accumulator.EventAccumulator(str(out / "tensorboard"))
    acc.Reload()
    tags = acc.Tags()["scalars"]
    assert "eval/normalized_mean" in tags and "train/critic_loss" in tags, tags
    evals = [(e.step, e.value) for e in acc.Scalars("eval/normalized_mean")]
    logged = [
        (m["step"], m["normalized_mean"])
        for m in (json.loads(l) for l in (out / "metrics.jsonl").read_text().splitlines())
        if m["kind"] == "eval"
    ]
    assert [s for s, _ in evals] == [s for s, _ in logged] == [20, 40]
    assert all(abs(a - b) < 1e-3 for (_, a), (_, b) in zip(evals, logged))
    # without evaluation the logger still gets its Python (the binary panicked here, exit 101)
    quiet = tmp_path / "tb-no-eval"
    run_json(["train", MEDIUM, "--steps", 20, "--log-every", 10, "--hidden-size", 16, "--no-eval", "--tensorboard",
              "--out", quiet], root)  # fmt: skip
    acc = event_accumulator.EventAccumulator(str(quiet / "tensorboard"))
    acc.Reload()
    assert [e.step for e in acc.Scalars("train/critic_loss")] == [10, 20]


def _wandb_records(path):
    """The protobuf records of an offline W&B run file (`run-ID.wandb`), read with W&B's own
    schema: a 7-byte header, then LevelDB-log records in 32 KiB blocks (7-byte record headers:
    crc32c, length, type FULL=1 / FIRST=2 / MIDDLE=3 / LAST=4)."""
    from wandb.proto import wandb_internal_pb2 as pb

    data = path.read_bytes()
    assert data[:4] == b":W&B", data[:8]
    pos, block, parts, out = 7, 32768, [], []
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # block trailer: zero padding
            pos += block - pos % block
            continue
        length, kind = int.from_bytes(data[pos + 4 : pos + 6], "little"), data[pos + 6]
        if kind == 0 and length == 0:
            break
        parts.append(data[pos + 7 : pos + 7 + length])
        pos += 7 + length
        if kind in (1, 4):
            rec = pb.Record()
            rec.ParseFromString(b"".join(parts))
            out.append(rec)
            parts = []
    return out


def test_wandb_offline_run_logs_the_evaluations_under_a_stable_id(root, tmp_path, monkeypatch):
    """--wandb PROJECT with WANDB_MODE=offline: a W&B run file holding every evaluation, named
    for what ran; its id comes from the run directory (a resumed run continues it, and the seedN
    folders of a sweep do not collide)."""
    pytest.importorskip("wandb")
    import seabo

    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    ids = {}
    for name in ("a", "b"):
        out = tmp_path / name / "seed0"
        seabo.train(
            MEDIUM,
            out=out,
            quiet=True,
            steps=40,
            log_every=20,
            eval_every=20,
            eval_episodes=1,
            hidden_size=16,
            wandb="seabo-test",
        )
        files = list((out / "wandb").glob("offline-run-*/run-*.wandb"))
        assert len(files) == 1, list((out / "wandb").rglob("*"))
        recs = _wandb_records(files[0])
        run = next(r.run for r in recs if r.WhichOneof("record_type") == "run")
        assert run.display_name == f"IQL on true rewards on {MEDIUM}, seed 0", run.display_name
        ids[name] = run.run_id
        history = [
            {i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in r.history.item}
            for r in recs
            if r.WhichOneof("record_type") == "history"
        ]
        evals = [(h["_step"], h["eval/normalized_mean"]) for h in history if "eval/normalized_mean" in h]
        logged = [
            (m["step"], m["normalized_mean"])
            for m in map(json.loads, (out / "metrics.jsonl").read_text().splitlines())
            if m["kind"] == "eval"
        ]
        assert [s for s, _ in evals] == [s for s, _ in logged] == [20, 40]
        assert all(abs(x - y) < 1e-6 for (_, x), (_, y) in zip(evals, logged))
    assert ids["a"] != ids["b"] and all(len(i) == 16 for i in ids.values()), ids


def _learners():
    import seabo

    return next(o["choices"] for o in seabo.option_schema() if o["name"] == "algo")


@pytest.mark.parametrize("algo", _learners())
def test_every_learners_policy_loads_as_numpy(root, tmp_path, algo):
    """`load_policy` reads every registered learner's actor (ReBRAC's LayerNorm actor, CQL's,
    DemoDICE's and SMODICE's Gaussian heads included) and plays the episode that the Rust learner plays."""
    import gymnasium as gym
    import seabo

    os.environ["MINARI_DATASETS_PATH"] = str(root)
    demonstrations = {"expert": EXPERT}  # the learners of an expert's demonstrations
    extras = {"rebrac": {"set": {"rebrac.actor_layernorm": True}}}
    extras |= {"demodice": demonstrations, "lobsdice": demonstrations}
    extras["smodice"] = demonstrations | {"set": {"smodice.disc_steps": 8, "smodice.disc_batch_size": 16}}
    extra = extras.get(algo, {})
    if algo == "dt":
        extra = {"set": {"dt.context_len": 4, "dt.n_layer": 1}}
    r = seabo.train(
        MEDIUM,
        algo=algo,
        out=tmp_path / algo,
        quiet=True,
        steps=4,
        hidden_size=16,
        batch_size=16,
        no_eval=True,
        **extra,
    )
    policy = seabo.load_policy(r.run_dir)
    assert (policy.obs_dim, policy.action_dim) == (11, 3)
    env = gym.make("Hopper-v5")
    obs, _ = env.reset(seed=5)
    ret, done, rew = 0.0, False, None
    if algo == "dt":  # its policy keeps the episode's history, and reads each step's reward
        policy.reset()
    while not done:
        obs, rew, term, trunc, _ = env.step(policy(obs, rew) if algo == "dt" else policy(obs))
        ret += rew
        done = term or trunc
    assert seabo.evaluate(r.run_dir, episodes=1, seed=5)["returns"][0] == pytest.approx(ret, rel=1e-3, abs=1e-3)
    if algo == "dt":
        policy.reset()
        policy(obs)
        with pytest.raises(ValueError, match="previous step's reward"):
            policy(obs)
