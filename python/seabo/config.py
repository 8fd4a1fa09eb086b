"""The kernel's reward-labeller configs: SEABO's keys and defaults, and every labeller's fields.

One place for what several modules check a config against (the wrappers, ``seabo.datasets``,
``seabo.labellers``); the defaults come from the Rust kernel, the one source.

Example:
    >>> from seabo.config import seabo_config, labeller_config
    >>> seabo_config(beta=0.5)["beta"], seabo_config()["k"]
    (0.5, 1)
    >>> labeller_config("pwil", {"alpha": 2.0})["alpha"]
    2.0
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from seabo._core import Labeller, _labellers, _seabo_defaults

#: The SEABO config keys (every field of the kernel's ``SeaboConfig``, in its order).
CONFIG_KEYS = tuple(_seabo_defaults())

#: The labellers' registry (``{name: {display_name, summary, offline_only, trained, ...}}``).
LABELLERS = json.loads(_labellers())

#: Every labeller the kernel has (ORIL, a trained one, is a ``labeller`` of ``seabo train``).
NAMES = tuple(n for n, about in LABELLERS.items() if not about["trained"])

_HNSW_KEYS = ("hnsw_m", "hnsw_ef_construction", "hnsw_ef_search")


def seabo_config(**config: Any) -> dict:
    """The full SEABO config (paper defaults filled in); unknown keys raise ``TypeError``. The
    ``hnsw`` backend's parameters appear only when given, so the ``derived_id`` of every
    other config stays what it was before that backend existed."""
    defaults = _seabo_defaults()  # SeaboConfig::default(), the one source
    unknown = set(config) - set(defaults)
    if unknown:
        raise TypeError(f"unknown SEABO config keys {sorted(unknown)}; expected some of {list(defaults)}")
    out = {k: v for k, v in defaults.items() if k not in _HNSW_KEYS}
    out.update(config)
    out["alpha"], out["beta"], out["bias"] = float(out["alpha"]), float(out["beta"]), float(out["bias"])
    out["k"] = int(out["k"])
    for k in _HNSW_KEYS:
        if k in out:
            out[k] = int(out[k])
    out["mode"], out["metric"], out["backend"] = (
        str(out["mode"]).lower(),
        str(out["metric"]).lower(),
        str(out["backend"]).lower(),
    )
    out["divide_by_action_dim"] = bool(out["divide_by_action_dim"])
    return out


def config_json(labeller: str, config: dict) -> str:
    """The kernel's JSON config of ``labeller`` (``{"name": ..., **fields}``); an unknown
    labeller raises ``ValueError`` naming the known ones, an unknown SEABO key ``TypeError``."""
    if labeller not in NAMES:
        raise ValueError(f"unknown labeller {labeller!r}: expected one of {', '.join(NAMES)}")
    if labeller == "seabo":
        return json.dumps({"name": "seabo", **seabo_config(**config)})
    return json.dumps({"name": labeller, **config})


def _toy_expert():
    """The smallest expert a labeller fits on: two one-dimensional transitions."""
    z = np.zeros((2, 1))
    return z + 1.0, z + 1.0, z + 1.0, [2]


def labeller_fields(labeller: str) -> dict:
    """The settings of ``labeller`` with their defaults (the authors')."""
    s, a, s2, lengths = _toy_expert()
    cfg = json.loads(Labeller(config_json(labeller, {}), s, a, s2, lengths).config_json)
    cfg.pop("name")
    return cfg


def labeller_config(labeller: str, config: dict) -> dict:
    """``labeller``'s full config (its defaults filled in), without its name; unknown keys
    raise ``TypeError`` naming the known ones."""
    if labeller == "seabo":
        return seabo_config(**config)
    fields = labeller_fields(labeller)
    unknown = set(config) - set(fields)
    if unknown:
        raise TypeError(f"unknown {labeller} config keys {sorted(unknown)}; expected some of {list(fields)}")
    return {**fields, **config}


__all__ = ["CONFIG_KEYS", "NAMES", "config_json", "labeller_config", "labeller_fields", "seabo_config"]
