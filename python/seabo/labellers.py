"""Every reward labeller of the Rust kernel over numpy episodes: SEABO, OTR, PWIL, UDS and SQIL.

Example:
    >>> import numpy as np, seabo
    >>> rng = np.random.default_rng(0)
    >>> s = rng.normal(size=(30, 4)); a = rng.normal(size=(30, 2))
    >>> expert = (s[:10], a[:10], s[1:11])
    >>> r = seabo.label(s[:20], a[:20], s[1:21], lengths=[8, 12], expert=expert, labeller="otr")
    >>> r.shape
    (20,)

Each labeller's settings are its authors' defaults unless given (``epsilon=0.01`` for OTR,
``subsampling=20`` for PWIL, ...); ``labeller_fields(name)`` lists them with their defaults.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from seabo._core import Labeller, PwilRewarder
from seabo.config import NAMES, config_json, labeller_fields
from seabo.experts import load_expert


def _expert_episodes(expert: Any):
    """``(s, a, s', lengths)`` of an expert given as three arrays (one episode), four (with
    the lengths), a dict with those keys, or a Minari dataset id / path (its best episode)."""
    if isinstance(expert, dict):
        s, a, s2 = expert["observations"], expert["actions"], expert["next_observations"]
        return s, a, s2, expert.get("lengths", [len(s)])
    if isinstance(expert, (tuple, list)) and len(expert) == 4:
        return expert
    s, a, s2 = load_expert(expert)
    return s, a, s2, [len(s)]


def label(
    observations, actions, next_observations, lengths, *, expert: Any, labeller: str = "seabo", **config
) -> np.ndarray:
    """The reward of every step of consecutive episodes (``lengths[i]`` rows each) by
    ``labeller`` against ``expert`` (arrays ``(s, a, s')`` of one episode, ``(s, a, s',
    lengths)`` of several, or a Minari dataset id / path: its best episode). UDS and SQIL give every
    step their ``unlabeled_reward``; the expert's transitions they would add
    (``Labeller.expert_reward``, ``Labeller.expert_copies``) are the caller's to add."""
    s, a, s2, n = _expert_episodes(expert)
    fitted = Labeller(config_json(labeller, config), s, a, s2, [int(k) for k in n])
    return fitted.label(observations, actions, next_observations, [int(k) for k in lengths])


__all__ = ["NAMES", "Labeller", "PwilRewarder", "label", "labeller_fields"]
