"""The registered ``SEABO-*`` environments.

Their specs are the repository's ``envs/*.toml`` files (id, base environment, default expert
dataset, default SEABO config), embedded in the Rust extension when it is built, so the wheel
and the ``seabo`` command carry the very same specs.

Example:
    >>> import seabo.envs
    >>> [s["base_id"] for s in seabo.envs.specs()][:2]
    ['Ant-v5', 'HalfCheetah-v5']
"""

from __future__ import annotations

import json

import gymnasium as gym


def specs() -> list[dict]:
    """Every environment spec, sorted by id."""
    from seabo import _core

    return json.loads(_core._env_specs())


def register_all() -> list[str]:
    """Registers each spec's versioned id (``gymnasium.make("SEABO-Hopper")`` picks the latest)
    and returns the ids it registered."""
    ids = []
    for spec in specs():
        if spec["id"] in gym.registry:
            continue
        kwargs = {"base_id": spec["base_id"], "default_expert": spec["expert_dataset"],
                  "expert_episodes": spec["expert_episodes"], **spec["seabo"]}
        gym.register(id=spec["id"], entry_point="seabo.wrappers:make_env",
                     vector_entry_point="seabo.wrappers:make_vec_env", kwargs=kwargs)
        ids.append(spec["id"])
    return ids
