"""The Rust command reads the same environment specs (envs/*.toml) as `import seabo`:
`seabo envs` lists them, and `seabo annotate` takes a dataset env's default expert from them."""

from __future__ import annotations

import tomllib

from _seabo_cli import REPO, copy_shared, run, run_json


def test_envs_lists_the_repository_specs(tmp_path):
    listed = run_json(["envs"], tmp_path)
    files = sorted(tomllib.loads(p.read_text())["id"] for p in (REPO / "envs").glob("*.toml"))
    assert sorted(s["id"] for s in listed) == files
    hopper = next(s for s in listed if s["base_id"] == "Hopper-v5")
    assert hopper["expert_dataset"] == "mujoco/hopper/expert-v0" and hopper["seabo"]["beta"] == 0.5


def test_annotate_defaults_to_the_env_specs_expert(tmp_path):
    root = copy_shared(tmp_path, ids=("medium-v0",))
    # The shared data is Hopper-v5: the default expert is mujoco/hopper/expert-v0, not local here.
    p = run(["annotate", "seabo-bench/hopper/medium-v0", "--out", "x/y/z-v0"], root, check=False)
    assert p.returncode == 1 and "mujoco/hopper/expert-v0" in p.stderr, p.stderr
    assert not (root / "x").exists()
