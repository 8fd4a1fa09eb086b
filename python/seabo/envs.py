"""The registered ``SEABO-*`` environments, read from the declarative specs in ``envs/*.toml``."""

from __future__ import annotations

import tomllib
from pathlib import Path

import gymnasium as gym


def spec_dir() -> Path:
    """Where the specs live: next to the package when installed, else the repository's ``envs/``."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "envs", here.parents[1] / "envs"):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"seabo's environment specs (envs/*.toml) not found near {here}")


def specs() -> list[dict]:
    """Every environment spec, sorted by id."""
    return sorted((tomllib.loads(p.read_text()) for p in spec_dir().glob("*.toml")), key=lambda s: s["id"])


def register_all() -> list[str]:
    """Registers each spec's versioned id (``gymnasium.make("SEABO-Hopper")`` picks the latest)."""
    ids = []
    for spec in specs():
        if spec["id"] in gym.registry:
            continue
        kwargs = {"base_id": spec["base_id"], "default_expert": spec.get("expert_dataset"),
                  "expert_episodes": spec.get("expert_episodes", 1), **spec.get("seabo", {})}
        gym.register(id=spec["id"], entry_point="seabo.wrappers:make_env",
                     vector_entry_point="seabo.wrappers:make_vec_env", kwargs=kwargs)
        ids.append(spec["id"])
    return ids
