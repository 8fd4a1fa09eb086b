"""Training and evaluation on a Dict-observation dataset, end to end: GoalPoint datasets
(tests/_goalpoint.py, a registered goal-reaching env) trained on with SEABO rewards from Python
and from the `seabo` command, evaluated in the env rebuilt from the dataset's recorded
`env_spec` (success rate beside the return), the checkpoint read back by `seabo.evaluate` and
`seabo.load_policy`; `key_leaves` reaches the rewards as `seabo annotate --key-leaves` does."""

from __future__ import annotations

import json
import os
import pathlib
import sys

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("minari")
pytest.importorskip("pyarrow")
seabo = pytest.importorskip("seabo")

from _goalpoint import ENV_ID, record  # noqa: E402
from _seabo_cli import run_json  # noqa: E402
from seabo.datasets import annotate  # noqa: E402

DATA = "goalpoint/mixed-v0"
EXPERT = "goalpoint/expert-v0"
#: Small enough to finish in seconds.
FAST = dict(hidden_size=32, batch_size=64, log_every=50, quiet=True)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("dict-train") / "minari"
    record(root, DATA, "hdf5", episodes=16, registered=True)
    record(root, EXPERT, "arrow", episodes=4, seed=1, registered=True)
    return root


@pytest.fixture(scope="module")
def trained(root, tmp_path_factory):
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    out = tmp_path_factory.mktemp("runs") / "py"
    return seabo.train(DATA, expert=EXPERT, out=out, steps=300, eval_every=150, eval_episodes=2, seed=2, **FAST)


def test_python_train_evaluates_in_the_recorded_env_with_a_success_rate(trained):
    evals = trained.metrics("eval")
    assert [e["step"] for e in evals] == [150, 300]
    for e in evals:
        assert len(e["returns"]) == 2 and e["success_rate"] in (0.0, 0.5, 1.0)
        # GoalPoint's reward is 1 on the step that reaches the goal, its `success` info the same
        assert e["success_rate"] == pytest.approx(np.mean(e["returns"]))
    rec = trained.record()
    assert rec["status"] == "finished" and rec["obs_dim"] == 8 and rec["action_dim"] == 2
    assert json.loads(rec["eval_env"]["spec"])["id"] == ENV_ID
    assert rec["request"]["rewards"]["key_leaves"] == "auto"
    assert rec["key_leaves"] == ["achieved_goal", "observation"]  # desired_goal left out
    assert trained.learning_curve is not None and trained.learning_curve.exists()


def test_evaluate_and_load_policy_play_the_same_episode(trained):
    rec = seabo.evaluate(trained.run_dir, episodes=2, seed=7)
    assert len(rec["returns"]) == 2 and rec["success_rate"] in (0.0, 0.5, 1.0)
    policy = seabo.load_policy(trained.run_dir)
    assert (policy.obs_dim, policy.action_dim) == (8, 2)
    # gymnasium's own flatten order, as the evaluator sees the Dict observations
    env = gym.wrappers.FlattenObservation(gym.make(ENV_ID))
    for ep in range(2):
        obs, _ = env.reset(seed=7 + ep)
        ret, done = 0.0, False
        while not done:
            a = policy(obs)
            assert a.shape == (2,) and np.all(np.abs(a) <= 1.0)
            obs, r, term, trunc, _ = env.step(a)
            ret += r
            done = term or trunc
        assert rec["returns"][ep] == pytest.approx(ret)


def test_key_leaves_reach_the_rewards_as_annotate_does(root, tmp_path):
    """Training on in-process SEABO rewards with key_leaves X follows exactly the run on the
    dataset `seabo annotate --key-leaves X` writes (same rewards, unscaled); other leaves differ."""
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    kw = dict(steps=100, no_eval=True, seed=4, **FAST)

    def losses(run):
        return [(m["critic_loss"], m["value_loss"], m["actor_loss"]) for m in run.metrics("train")]

    only_obs = seabo.train(DATA, expert=EXPERT, out=tmp_path / "obs", key_leaves=["observation"], **kw)
    assert only_obs.record()["request"]["rewards"]["key_leaves"] == "observation"
    assert only_obs.record()["key_leaves"] == ["observation"]
    annotate(DATA, EXPERT, "goalpoint/mixed-seabo-obs-v0", key_leaves="observation", progress=False)
    annotated = seabo.train("goalpoint/mixed-seabo-obs-v0", out=tmp_path / "ann", reward_scaling="none", **kw)
    assert annotated.record()["request"]["rewards"]["kind"] == "dataset"
    np.testing.assert_allclose(losses(only_obs), losses(annotated), rtol=1e-5)
    auto = seabo.train(DATA, expert=EXPERT, out=tmp_path / "auto", **kw)
    assert not np.allclose(losses(auto), losses(only_obs), rtol=1e-3)
    with pytest.raises(RuntimeError, match="desired_goal"):
        seabo.train(DATA, expert=EXPERT, out=tmp_path / "bad", key_leaves="goal", **kw)
    assert not (tmp_path / "bad").exists()


def test_cli_train_on_a_dict_dataset(root, tmp_path, monkeypatch):
    # the `seabo` binary's embedded Python imports the env's entry point, _goalpoint, from here
    here = str(pathlib.Path(__file__).parent)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in [here, os.environ.get("PYTHONPATH")] if p))
    monkeypatch.setenv("VIRTUAL_ENV", os.environ.get("VIRTUAL_ENV", sys.prefix))
    out = tmp_path / "cli"
    args = ["train", DATA, "--expert", EXPERT, "--out", out, "--steps", 200, "--eval-every", 100]
    args += ["--eval-episodes", 2, "--hidden-size", 32, "--batch-size", 64, "--log-every", 50]
    rep = run_json([*args, "--key-leaves", "observation,achieved_goal"], root)
    assert rep["steps"] == 200 and rep["last_eval"]["success_rate"] in (0.0, 0.5, 1.0)
    evals = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    evals = [e for e in evals if e["kind"] == "eval"]
    assert [e["step"] for e in evals] == [100, 200] and all("success_rate" in e for e in evals)
    rec = json.loads((out / "run.json").read_text())
    # named in any order, the leaves are taken in flatten order
    assert rec["key_leaves"] == ["achieved_goal", "observation"]
    assert rec["request"]["rewards"]["key_leaves"] == "observation,achieved_goal"
    assert seabo.evaluate(out, episodes=1)["success_rate"] in (0.0, 1.0)
