"""Minari datasets relabelled with SEABO rewards, by the same Rust pipeline as ``seabo annotate``.

    >>> import seabo.datasets
    >>> ds = seabo.datasets.load_dataset("mujoco/hopper/medium-v0", expert="mujoco/hopper/expert-v0")  # doctest: +SKIP

``load_dataset`` annotates once into a derived id (``<name>-seabo-<hash>-v0``) and reuses it while
the source, expert and config are the same; ``annotate`` writes exactly the id you name.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
from typing import Any, Iterable, Optional

__all__ = ["annotate", "load_dataset", "derived_id", "seabo_config"]

_CONFIG_KEYS = ("alpha", "beta", "k", "mode", "metric", "divide_by_action_dim", "bias", "backend")
_DEFAULTS = {"alpha": 1.0, "beta": 0.5, "k": 1, "mode": "sas", "metric": "euclidean",
             "divide_by_action_dim": True, "bias": 0.0, "backend": "auto"}


def seabo_config(**config: Any) -> dict:
    """The full SEABO config (paper defaults filled in); unknown keys raise ``TypeError``."""
    unknown = set(config) - set(_CONFIG_KEYS)
    if unknown:
        raise TypeError(f"unknown SEABO config keys {sorted(unknown)}; expected some of {list(_CONFIG_KEYS)}")
    out = dict(_DEFAULTS)
    out.update(config)
    out["alpha"], out["beta"], out["bias"] = float(out["alpha"]), float(out["beta"]), float(out["bias"])
    out["k"] = int(out["k"])
    out["mode"], out["metric"], out["backend"] = str(out["mode"]).lower(), str(out["metric"]).lower(), str(out["backend"]).lower()
    out["divide_by_action_dim"] = bool(out["divide_by_action_dim"])
    return out


def _selection(expert_episodes: Optional[int], expert_ids: Optional[Iterable[int]]) -> dict:
    ids = None if expert_ids is None else [int(i) for i in expert_ids]
    return {"expert_episodes": None if ids is not None else (1 if expert_episodes is None else int(expert_episodes)),
            "expert_ids": ids}


def derived_id(dataset_id: str, expert: str, expert_episodes: Optional[int] = None,
               expert_ids: Optional[Iterable[int]] = None, **config: Any) -> str:
    """The id ``load_dataset`` uses: ``<namespace>/<name>-seabo-<8 hex>-v0``, a hash of the inputs."""
    key = json.dumps({"dataset": dataset_id, "expert": expert, **_selection(expert_episodes, expert_ids),
                      "config": seabo_config(**config)}, sort_keys=True)
    h = hashlib.sha256(key.encode()).hexdigest()[:8]
    base = dataset_id.rsplit("-v", 1)[0] if dataset_id.rsplit("-v", 1)[-1].isdigit() else dataset_id
    return f"{base}-seabo-{h}-v0"


def annotate(dataset_id: str, expert: str, out_id: str, *, expert_episodes: Optional[int] = None,
             expert_ids: Optional[Iterable[int]] = None, format: Optional[str] = None, force: bool = False,
             env_id: Optional[str] = None, progress: bool = True, **config: Any) -> dict:
    """Writes ``out_id``: ``dataset_id`` with SEABO rewards against ``expert`` (an id, a path, or
    ``"self"``); everything else identical. Returns the report (a dict). Config keys: alpha, beta,
    k, mode, metric, divide_by_action_dim, bias, backend."""
    from seabo import _core

    sel = _selection(expert_episodes, expert_ids)
    report = _core._annotate_dataset(
        str(dataset_id), str(expert), str(out_id),
        expert_episodes=sel["expert_episodes"], expert_ids=sel["expert_ids"], format=format, force=force,
        env_id=env_id, progress=progress, config_json=json.dumps(seabo_config(**config)),
    )
    return json.loads(report)


def _matches(path: pathlib.Path, dataset_id: str, expert: str, sel: dict, config: dict) -> bool:
    try:
        meta = json.loads((path / "data" / "metadata.json").read_text())
    except (OSError, ValueError):
        return False
    prov = meta.get("seabo") or {}
    if prov.get("config") != config:
        return False
    if prov.get("expert_from_self") != (expert == "self"):
        return False
    if sel["expert_ids"] is not None and prov.get("expert_episode_ids") != sel["expert_ids"]:
        return False
    if sel["expert_ids"] is None and len(prov.get("expert_episode_ids", [])) != sel["expert_episodes"]:
        return False
    return True


def load_dataset(dataset_id: str, expert: str, *, expert_episodes: Optional[int] = None,
                 expert_ids: Optional[Iterable[int]] = None, format: Optional[str] = None,
                 progress: bool = True, **config: Any):
    """``minari.load_dataset`` of ``dataset_id`` relabelled by SEABO; annotates on first use into
    :func:`derived_id` and reuses that dataset while its recorded config matches."""
    import minari
    from minari.storage.datasets_root_dir import get_dataset_path

    cfg = seabo_config(**config)
    sel = _selection(expert_episodes, expert_ids)
    out_id = derived_id(dataset_id, expert, expert_episodes, expert_ids, **config)
    path = pathlib.Path(get_dataset_path()) / out_id
    if not (path.exists() and _matches(path, dataset_id, expert, sel, cfg)):
        annotate(dataset_id, expert, out_id, expert_episodes=expert_episodes, expert_ids=expert_ids,
                 format=format, force=path.exists(), progress=progress, **config)
    return minari.load_dataset(out_id)

