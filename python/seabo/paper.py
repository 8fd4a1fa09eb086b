"""The scores the SEABO paper reports (``paper_scores.toml`` beside this module), and how a run's
dataset and method are matched to the paper's rows, for ``seabo report --paper``.

Example:
    >>> from seabo import paper
    >>> [r["mean"] for r in paper.scores() if r["task"] == "hopper-medium" and r["method"] == "iql-seabo"]
    [80.9]
    >>> paper.dataset_version("mujoco/hopper/medium-v0")["task"]
    'hopper-medium'
"""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path, PurePosixPath
from typing import Any

from seabo.training import option_schema

PAPER_FILE = Path(__file__).with_name("paper_scores.toml")

#: Where each family's paper datasets came from, as the paper names them.
PAPER_SOURCES = {
    "mujoco": "D4RL MuJoCo locomotion",
    "antmaze": "D4RL AntMaze",
    "adroit": "D4RL Adroit",
    "kitchen": "D4RL Kitchen",
}


def _toml(path: Path) -> dict:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    with open(path, "rb") as f:
        return tomllib.load(f)


def _cell(value: Any) -> tuple[float, float | None]:
    """A table cell, ``[mean, std]`` or a bare mean -> ``(mean, std or None)``."""
    if isinstance(value, list):
        return float(value[0]), float(value[1])
    return float(value), None


@cache
def _load(path: str) -> tuple[dict, tuple[dict, ...]]:
    data = _toml(Path(path))
    cite = data["paper"]["citation"]
    rows = []
    for table in data["tables"].values():
        for r in table["rows"]:
            task = table.get("prefix", "") + r["row"]
            for method, label in table["methods"].items():
                if method not in r:
                    continue
                mean, std = _cell(r[method])
                rows.append(
                    {
                        "table": table["title"],
                        "row": r["row"],
                        "task": task,
                        "family": table["family"],
                        "version": table["version"],
                        "dataset": f"{task}-{table['version']}",
                        "method": method,
                        "paper_method": label,
                        "mean": mean,
                        "std": std,
                        "citation": f"{cite}, {table['title']}, row {r['row']}",
                    }
                )
    return data, tuple(rows)


def tables(path: str | Path = PAPER_FILE) -> dict:
    """The paper file as parsed: ``{"paper": {...}, "tables": {NAME: {"title", "methods", "rows",
    "total" or "average", ...}}}``."""
    return _load(str(path))[0]


def scores(path: str | Path = PAPER_FILE) -> list[dict]:
    """Every reported cell: ``{"table", "row", "task", "family", "version", "dataset", "method",
    "paper_method", "mean", "std", "citation"}``; ``method`` is seabo's name for it (``iql-seabo``)
    and ``paper_method`` the paper's (``IQL+SEABO``)."""
    return [dict(r) for r in _load(str(path))[1]]


def _env_names(path: str | Path = PAPER_FILE) -> set[str]:
    return {r["task"].split("-")[0] for r in scores(path)}


def dataset_version(dataset: str, path: str | Path = PAPER_FILE) -> dict:
    """What a run's dataset (a Minari id, a dataset folder, a D4RL file) is, for comparing it
    with the paper's: ``{"task", "version", "source"}``: ``task`` in the paper's naming
    (``hopper-medium-replay``), ``version`` (``v2``) and ``source`` in words ("Minari
    mujoco/hopper/medium-v0", "D4RL file hopper-medium-v2.hdf5", ...). ``task`` is ``None`` when
    the name does not end in ``-vN``."""
    parts = [p for p in PurePosixPath(str(dataset).replace("\\", "/")).parts if p not in ("/", "data")]
    if not parts:
        return {"task": None, "version": None, "source": str(dataset)}
    last = re.sub(r"\.(hdf5|h5)$", "", parts[-1])
    m = re.fullmatch(r"(.+)-(v\d+)", last)
    if not m:
        return {"task": None, "version": None, "source": str(dataset)}
    stem, version = m.groups()
    envs = _env_names(path)
    task = stem
    if stem.split("-")[0] not in envs and len(parts) >= 2 and parts[-2] in envs:
        task = f"{parts[-2]}-{stem}"
    name = "/".join(parts[-3:-1] + [last])
    if parts[-1].endswith((".hdf5", ".h5")):
        source = f"D4RL file {parts[-1]}"
    elif len(parts) >= 3 and parts[-3] == "mujoco":
        source = f"Minari {name} (collected anew in Gymnasium's v5 environments)"
    elif len(parts) >= 3 and parts[-3] == "D4RL":
        source = f"Minari {name} (Minari's port of D4RL's {task})"
    elif len(parts) >= 3 and parts[-3].lower() == "d4rl":
        source = f"D4RL {task}-{version}, converted by `seabo convert` ({name})"
    else:
        source = f"dataset {name}"
    return {"task": task, "version": version, "source": source}


def same_data(dataset: str, paper_version: str, path: str | Path = PAPER_FILE) -> bool:
    """Whether ``dataset`` is the paper's own dataset: a D4RL file (or a ``seabo convert``ed one)
    of the same version; Minari's sets never are (new collections, or ports of another version)."""
    d = dataset_version(dataset, path)
    return d["version"] == paper_version and d["source"].startswith("D4RL ")


@cache
def _option_of_path() -> dict[str, str]:
    """config path -> the name of the run option that sets it (``otr.use_actions`` ->
    ``otr_use_actions``), from the option schema."""
    return {p: o["name"] for o in option_schema() for p in o["paths"]}


def method_key(point: dict, path_of_paper: str | Path = PAPER_FILE) -> str:
    """seabo's name for what a run point ran, as the paper file's method keys name it: the
    learner on the true rewards (``iql``), on a labeller's (``iql-seabo``, ``iql-otr``, with the
    suffix of the paper file's ``[variants]``: ``-sa`` for OTR with actions), or behaviour
    cloning (``bc``, ``bc-10`` for 10%-BC)."""
    flags = point.get("flags") or {}
    settings = flags.get("set") or {}
    algo = point.get("algo") or "iql"
    if algo == "bc" or point.get("rewards") == "none":
        top = flags.get("top_fraction", settings.get("bc.top_fraction", 1.0))
        return "bc" if top == 1.0 else f"bc-{round(100 * top)}"
    if point.get("rewards") != "seabo":
        return algo
    labeller = point.get("labeller") or "seabo"
    key = f"{algo}-{labeller}"
    named = _option_of_path()
    for path, suffix in tables(path_of_paper).get("variants", {}).items():
        if path.split(".")[0] == labeller and (settings.get(path) or flags.get(named.get(path, path))):
            key += suffix
    return key


def reported(task: str, method: str, path: str | Path = PAPER_FILE) -> dict | None:
    """The paper's cell for ``task`` (``hopper-medium``) and seabo method ``method``, from the
    first table that reports it (Table 1 before the tables that repeat its columns); ``None``
    when the paper has none."""
    for r in scores(path):
        if r["task"] == task and r["method"] == method:
            return r
    return None
