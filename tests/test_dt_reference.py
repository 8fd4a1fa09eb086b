"""benchmarks/dt_reference.py trains on what seabo's Decision Transformer trains on and
evaluates as it does: its trajectories are seabo's episodes of the medium data (read again with
h5py), its state statistics and target return are those of a `seabo train --algo dt` run, and
that run's checkpoint loaded into TorchDT, evaluated by the reference's protocol, gives the run's
own evaluation returns; its defaults are the sweep's; and `--smoke` runs end to end."""

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from conftest import load_benchmark, read_episodes, reference_smoke, shared_hopper_root

torch = pytest.importorskip("torch")
minari = pytest.importorskip("minari")

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "dt_reference.py"
SWEEP = ROOT / "benchmarks" / "sweeps" / "hopper-dt.toml"
ref = load_benchmark("dt_reference")

SEED = 3


@pytest.fixture(scope="module")
def minari_root():
    yield from shared_hopper_root(ref.DATASET, ref.EXPERT)


@pytest.fixture(scope="module")
def trajs(minari_root):
    return ref.trajectories(minari.MinariDataset(str(minari_root / ref.DATASET / "data")))


def test_trajectories_are_seabos_episodes(trajs):
    """One trajectory per episode (the shared data ends its episodes at their last step), its
    states the observations without the last, actions clamped to [-1, 1], rewards and
    terminations as stored."""
    episodes = read_episodes(ref.DATASET)
    assert len(trajs) == len(episodes)
    for t, e in zip(trajs, episodes):
        np.testing.assert_array_equal(t["observations"], e["observations"][:-1])
        np.testing.assert_array_equal(t["actions"], np.clip(e["actions"], -1.0, 1.0))
        np.testing.assert_array_equal(t["rewards"], e["rewards"])
        np.testing.assert_array_equal(t["terminals"], e["terminations"])


def seabo_knows_dt() -> bool:
    from _seabo_cli import seabo_bin

    p = subprocess.run([seabo_bin(), "train", "--help"], capture_output=True, text=True)
    return " dt " in p.stdout or "dt (" in p.stdout


def test_statistics_target_and_evaluation_equal_seabo(minari_root, trajs, tmp_path):
    """A `seabo train --algo dt` run of 2 steps at the sweep's sizes: its state mean and std are
    the reference's, its target return and length the best trajectory's, and its checkpoint,
    loaded into TorchDT and evaluated by the reference's protocol, returns the run's own
    evaluation returns."""
    from _seabo_cli import run as seabo_run
    from safetensors import safe_open
    from safetensors.numpy import load_file
    from seabo.runfiles import read_jsonl

    if not seabo_knows_dt():
        pytest.skip("this seabo has no `--algo dt` (rebuild the package or set SEABO_BIN)")
    run = tmp_path / "run"
    c = ref.CONFIG
    args = ["train", ref.DATASET, "--algo", "dt", "--steps", 2, "--seed", SEED, "--eval-every", 2]
    args += ["--eval-episodes", 2, "--batch-size", c["batch_size"], "--hidden-size", c["embed_dim"], "--out", run]
    for k in ("n_layer", "context_len", "warmup_steps"):
        args += ["--set", f"dt.{k}={c[k]}"]
    seabo_run([*args, "-q"], minari_root)
    ckpt = str(run / "checkpoint.safetensors")
    header = json.loads(safe_open(ckpt, "np").metadata()["seabo"])
    mean, std = ref.state_stats(trajs)
    np.testing.assert_allclose(header["obs_mean"], mean, rtol=1e-12)
    np.testing.assert_allclose(header["obs_std"], std, rtol=1e-12)
    returns = [float(np.sum(t["rewards"])) for t in trajs]
    best = int(np.argmax(returns))
    weights = load_file(ckpt)
    np.testing.assert_array_equal(weights["condition"], np.float32([returns[best], len(trajs[best]["rewards"])]))
    cfg = {k: v for k, v in c.items() if k != "batch_size"}
    model = ref.TorchDT(11, 3, state_mean=mean, state_std=std, **cfg)
    model.load_state(
        [
            {"name": k, "values": v.reshape(-1)}
            for k, v in weights.items()
            if not k.startswith("adam_") and k != "condition"
        ]
    )
    ds = minari.MinariDataset(str(minari_root / ref.DATASET / "data"))
    env = ds.recover_environment(eval_env=True)
    target = (returns[best], len(trajs[best]["rewards"]))
    ours = ref.evaluate(model, env, target, False, ref.references(ds), 2, SEED, 2)
    env.close()
    seabo_eval = [r for r in read_jsonl(run / "metrics.jsonl") if r.get("kind") == "eval"][-1]
    np.testing.assert_allclose(ours["returns"], seabo_eval["returns"], rtol=1e-4)


def test_defaults_are_the_sweeps(monkeypatch):
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    sweep = tomllib.loads(SWEEP.read_text())
    train, methods = sweep["train"], sweep["methods"]
    assert sweep["datasets"] == [ref.DATASET] and list(ref.METHODS) == list(methods) == ["dt", "dt-seabo"]
    assert methods["dt-seabo"]["expert"] == ref.EXPERT
    assert methods["dt-seabo"]["set"] == {**train["set"], "dt.returns_to_go": "schedule"}
    assert train["algo"] == "dt" and train["batch_size"] == ref.CONFIG["batch_size"]
    sizes = {f"dt.{k}": v for k, v in ref.CONFIG.items() if k != "batch_size"}
    assert train["set"] == sizes
    monkeypatch.setattr(sys, "argv", [str(SCRIPT)])
    monkeypatch.setenv("MINARI_DATASETS_PATH", "unused")
    a = ref.parse_args()
    assert (a.steps, a.eval_every, a.episodes) == (train["steps"], train["eval_every"], train["eval_episodes"])
    assert a.seeds == list(range(sweep["seeds"])) and a.seabo_runs == pathlib.Path(sweep["out"])


def test_smoke_run_completes(minari_root, tmp_path):
    p, rec = reference_smoke(SCRIPT, minari_root, tmp_path, "dt", "--methods", "dt")
    assert rec["target_length"] > 0 and rec["target_return"] > 0
