"""``seabo sweep SWEEP.toml``: a grid of datasets x methods x seeds x any ``seabo train`` field,
run on Ray, one ``seabo.train`` run (and run directory) per point.

A sweep file (TOML)::

    name = "hopper"                            # optional
    out = "runs/sweeps/hopper"                 # the sweep directory (--out overrides it)
    seeds = 3                                  # or a list: [0, 1, 2]
    datasets = ["seabo-bench/hopper/medium-v0", "seabo-bench/hopper/mixed-v0"]
    # or tables: [[datasets]] id = "...", label = "medium", expert = "...", <train fields>,
    #   methods = { iql-seabo = { beta = 1.0 } }   (fields for one method on this dataset only)
    threads_per_run = 1                        # CPUs (Ray resources and rayon threads) per run

    [train]                                    # fields for every run (any `seabo train` flag)
    steps = 200000
    eval_every = 10000
    normalize_states = true

    [methods.iql]                              # one table per method; its fields override [train]
    [methods.iql-seabo]
    expert = "seabo-bench/hopper/expert-v0"    # SEABO rewards against this expert
    [methods.bc]
    algo = "bc"                                # behaviour cloning (no rewards)

    [grid]                                     # more axes: every combination with every method
    beta = [0.5, 1.0]

A method's rewards are the dataset's unless it names an ``expert`` (or says ``rewards = "seabo"``
and its datasets name theirs); ``labeller = "otr"`` (``pwil``, ``uds``, ``oril``) labels them
with another labeller than SEABO, and ``[grid] labeller = [...]`` makes it an axis. A learner
of demonstrations (``algo = "demodice"``) says ``rewards = "demonstrations"``: it takes the
expert as the labellers do and labels nothing. Every
field is checked against the fields ``seabo train`` accepts and the type of value each takes
(``train.steps must be a non-negative integer, got "many"``), and every dataset must resolve,
before anything starts.

The sweep directory holds ``sweep.json`` (the expanded grid) and ``runs/DATASET/METHOD/seedN``;
each run directory holds ``point.json`` (what it runs), ``attempts.jsonl`` (one line per start:
``started``, ``host``, ``pid``, the Ray node it ran on, ``node_id`` and ``node_ip``, and whether
it resumed, from which ``checkpoint_step``, with ``logged_step`` the last step logged then) and,
once the run has finished, ``result.json``. Rerunning the same sweep skips finished runs and
resumes the others from their checkpoints. Ctrl-C cancels the Ray tasks: each in-flight run
saves a checkpoint and stops, so the next call resumes it. A run whose node (or worker process)
dies under it goes back into the queue and resumes from its last checkpoint on another node, at
most ``REQUEUES`` (3) times, then counts as failed; see docs/sweeps_cluster.md for clusters.

``seabo sweep FILE --plan`` (:func:`plan`) lists the runs and their state and estimates the
sweep's core-hours from timed updates on this machine, before any dataset is downloaded.

Example:
    >>> import seabo                                                # doctest: +SKIP
    >>> res = seabo.sweep("benchmarks/sweeps/hopper-smoke.toml", out="runs/sw")
    >>> [r["result"]["last_eval"]["normalized_mean"] for r in res.runs]
"""

from __future__ import annotations

import argparse
import copy
import difflib
import datetime as _dt
import json
import os
import re
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from seabo import sweep_plan
from seabo.runfiles import (
    ATTEMPTS_FILE,
    CHECKPOINT_FILE,
    ERROR_FILE,
    LEARNING_CURVE_FILE,
    LOCK_FILE,
    METRICS_FILE,
    OLD_CHECKPOINT_FILE,
    POINT_FILE,
    RESULT_FILE,
    RUN_FILE,
    SWEEP_FILE,
    checkpoint_step,
    last_step,
    read_jsonl,
)

# what an unfinished run without a checkpoint leaves (seabo.train's files), cleared to start it
# over; an old-format checkpoint.iql cannot be resumed either
PARTIAL_RUN_FILES = (RUN_FILE, METRICS_FILE, LEARNING_CURVE_FILE, OLD_CHECKPOINT_FILE)

#: How many times a run whose task was lost with its node (or worker) goes back into the queue
#: before it counts as failed.
REQUEUES = 3

INSTALL_HINT = 'seabo sweep runs on Ray: pip install "seabo[sweep]"  (or: pip install ray)'

TOP_KEYS = {
    "name",
    "description",
    "out",
    "seeds",
    "datasets",
    "threads_per_run",
    "max_parallel",
    "train",
    "methods",
    "grid",
}
DATASET_KEYS = {"id", "label", "expert", "methods"}
METHOD_KEYS = {"rewards", "label"}
#: A method's ``rewards``: the dataset's, a labeller's from an expert, or none and the expert's
#: demonstrations beside the data (DemoDICE).
REWARDS = ("dataset", "seabo", "demonstrations")
#: `seabo train` flags a sweep sets itself (or that make no sense in one).
RESERVED = {"out", "resume", "quiet", "json", "help", "version", "dataset"}
#: Keywords of seabo.train besides its run options (``seabo.option_schema()``), and the type of
#: value each takes (see ``_TYPES``).
_PY_KEYWORDS = {
    "expert": "str",
    "expert_episodes": "int",
    "expert_ids": "int_list",
    "env_id": "str",
    "max_episode_steps": "int",
    "no_eval": "switch",
    "set": "table",
    "preset": "str",
    "config": "str",
}
#: The sweep's names of the option schema's value types (``seabo.option_schema()``).
_SCHEMA_TYPES = {
    "count": "int",
    "optional_count": "int",
    "number": "float",
    "text": "str",
    "text_or_list": "str_or_list",
    "switch": "switch",
    "negated_switch": "switch",
}
#: A field's value type: a key of ``_TYPES``, or a choice's words.
Kind = str | tuple[str, ...]
#: The value types of the fields, as the errors name them.
_TYPES = {
    "switch": "true or false",
    "int": "a non-negative integer",
    "float": "a number",
    "str": "a string",
    "str_or_list": "a string or a list of strings",
    "int_list": "a list of non-negative integers",
    "table": "a table of config paths and values",
    "any": "a number, a string, a switch or a list",
}


class SweepError(ValueError):
    """A sweep file that cannot run: unknown fields, values of the wrong type, datasets that do
    not resolve, ..."""


# --- what `seabo train` accepts --------------------------------------------------------------------

_FIELDS_CACHE: dict[str, Kind] | None = None


def train_fields() -> dict[str, Kind]:
    """Every ``seabo.train`` keyword a sweep may set, mapped to the type of its value (a key of
    ``_TYPES``: ``"switch"``, ``"int"``, ``"float"``, ``"str"``, ...; or a choice's words, a tuple).
    Read from the Rust option schema (``seabo.option_schema()``), plus ``seabo.train``'s own
    keywords."""
    global _FIELDS_CACHE
    if _FIELDS_CACHE is not None:
        return _FIELDS_CACHE
    from seabo.training import option_schema

    fields = {o["name"]: tuple(o["choices"]) if o["choices"] else _SCHEMA_TYPES[o["type"]] for o in option_schema()}
    fields.update({k: v for k, v in _PY_KEYWORDS.items() if k not in fields})
    _FIELDS_CACHE = fields
    return fields


def _show(value: Any) -> str:
    """A value as a sweep file writes it (``"many"``, ``true``, ``[1, 2]``)."""
    try:
        return json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)


def _type_ok(kind: Kind, value: Any) -> bool:
    def count(v):
        return isinstance(v, int) and not isinstance(v, bool) and v >= 0

    if isinstance(kind, tuple):
        return isinstance(value, str) and value in kind

    if kind == "switch":
        return isinstance(value, bool)
    if kind == "int":
        return count(value)
    if kind == "float":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind == "str":
        return isinstance(value, str)
    if kind == "str_or_list":
        return isinstance(value, str) or (isinstance(value, list) and all(isinstance(v, str) for v in value))
    if kind == "int_list":
        return isinstance(value, list) and all(count(v) for v in value)
    if kind == "table":
        return isinstance(value, dict)
    return not isinstance(value, dict)


def _check_type(name: str, value: Any, kind: Kind) -> None:
    """``SweepError`` unless ``value`` is of ``kind``: ``NAME must be TYPE, got VALUE``."""
    if not _type_ok(kind, value):
        what = f"one of {', '.join(kind)}" if isinstance(kind, tuple) else _TYPES[kind]
        raise SweepError(f"{name} must be {what}, got {_show(value)}")


def _check_fields(where: str, flags: dict, fields: dict[str, Kind], path: str = "", values: bool = True) -> None:
    """Checks the ``seabo train`` fields ``flags`` of the table ``where`` (its name in errors
    about the fields: ``[train]``) and, with ``values``, their values' types (``path``, e.g.
    ``methods.iql``, names the table in those errors)."""
    for key, value in flags.items():
        if key == "seed":
            raise SweepError(f"{where}: give the seeds as the sweep's `seeds` (a count or a list), not `seed`")
        if key in RESERVED:
            raise SweepError(f"{where}: `{key}` is set by the sweep itself and cannot be given")
        if key not in fields:
            close = difflib.get_close_matches(key.replace("-", "_"), list(fields), n=1, cutoff=0.75)
            hint = f" (did you mean `{close[0]}`?)" if close else ""
            raise SweepError(
                f"{where}: unknown field `{key}`{hint}; `seabo train` accepts: "
                + ", ".join(sorted(k for k in fields if k not in RESERVED))
            )
        if values:
            _check_type(f"{path}.{key}", value, fields[key])


# --- datasets -------------------------------------------------------------------------------------


def resolve_dataset(arg: str) -> Path:
    """Where ``seabo train`` will find ``arg`` (a path or a Minari id; an id without ``-vN`` is
    its highest local version): a Minari dataset's ``data/`` folder or a D4RL file, found by the
    Rust loader itself. ``SweepError`` says where it looked."""
    from seabo import _core

    try:
        return Path(_core._resolve_dataset(os.path.expanduser(arg)))
    except (OSError, ValueError, NotImplementedError) as e:
        raise SweepError(str(e)) from None


# --- the grid -------------------------------------------------------------------------------------


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=+-]+", "_", text).strip("_") or "x"


def _fmt(value: Any) -> str:
    return ",".join(map(str, value)) if isinstance(value, list) else str(value)


def load_spec(spec: str | os.PathLike | dict) -> tuple[dict, Path | None]:
    """A sweep file (path) or an already parsed dict -> (dict, the file's path or None)."""
    if isinstance(spec, dict):
        return copy.deepcopy(spec), None
    path = Path(spec)
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    try:
        with open(path, "rb") as f:
            return tomllib.load(f), path
    except FileNotFoundError:
        raise SweepError(f"no sweep file {path}") from None
    except tomllib.TOMLDecodeError as e:
        raise SweepError(f"{path}: not valid TOML: {e}") from None


def _check_top(spec: dict, fields: dict[str, Kind]) -> dict:
    """Checks the file's own fields and its ``[train]`` table; returns ``[train]``."""
    unknown = set(spec) - TOP_KEYS
    if unknown:
        raise SweepError(
            f"unknown sweep field(s) {', '.join(sorted(unknown))}; a sweep file has: " + ", ".join(sorted(TOP_KEYS))
        )
    train = spec.get("train", {})
    if not isinstance(train, dict):
        raise SweepError(f"[train] must be a table of `seabo train` fields, got {_show(train)}")
    _check_fields("[train]", train, fields, "train")
    if "expert" in train:
        raise SweepError(
            "[train]: put `expert` into the methods that use SEABO rewards (or into a "
            "dataset's table), not into every run"
        )
    for key in ("name", "description", "out"):
        if key in spec:
            _check_type(key, spec[key], "str")
    return train


def _seeds(spec: dict) -> list[int]:
    """The file's ``seeds``: a count (``3`` is ``[0, 1, 2]``) or a list without duplicates."""
    seeds = spec.get("seeds", [0])
    if isinstance(seeds, int) and not isinstance(seeds, bool) and seeds >= 1:
        seeds = list(range(seeds))
    if not seeds or not _type_ok("int_list", seeds):
        raise SweepError(f"seeds must be a count >= 1 or a list of non-negative integers, got {_show(spec['seeds'])}")
    if len(set(seeds)) != len(seeds):
        raise SweepError("`seeds` has duplicates")
    return seeds


def _methods(spec: dict, fields: dict[str, Kind]) -> dict:
    """The ``[methods.NAME]`` tables, each checked."""
    methods = spec.get("methods")
    if not methods or not isinstance(methods, dict):
        raise SweepError("give at least one method: a [methods.NAME] table (it may be empty)")
    for mname, m in methods.items():
        if not isinstance(m, dict):
            raise SweepError(f"methods.{mname} must be a table ([methods.{mname}]), got {_show(m)}")
        if "label" in m:
            _check_type(f"methods.{mname}.label", m["label"], "str")
        if m.get("rewards", "dataset") not in REWARDS:
            kinds = ", ".join(f'"{k}"' for k in REWARDS)
            raise SweepError(f"methods.{mname}.rewards must be one of {kinds}, got {_show(m['rewards'])}")
        _check_fields(
            f"[methods.{mname}]", {k: v for k, v in m.items() if k not in METHOD_KEYS}, fields, f"methods.{mname}"
        )
    return methods


def _grid_axes(spec: dict, fields: dict[str, Kind]) -> list[dict]:
    """Every combination of the ``[grid]`` values (``[{}]`` without a grid)."""
    grid = spec.get("grid", {})
    if not isinstance(grid, dict):
        raise SweepError(f"[grid] must be a table of field = [values], got {_show(grid)}")
    for k, vals in grid.items():
        if not isinstance(vals, list) or not vals:
            raise SweepError(f"[grid] {k} must be a non-empty list of values, got {_show(vals)}")
        _check_fields("[grid]", {k: vals}, fields, values=False)
        for j, v in enumerate(vals):
            _check_type(f"grid.{k}[{j}]", v, fields[k])
    axes: list[dict] = [{}]
    for k, vals in grid.items():
        axes = [{**a, k: v} for a in axes for v in vals]
    return axes


def _dataset_methods(i: int, d: dict, methods: dict, fields: dict[str, Kind]) -> dict[str, dict]:
    """A dataset table's ``methods = { NAME = { field = value } }``: fields for one method on
    that dataset only (the paper's per-dataset settings), each checked."""
    where = f"datasets[{i}] ({d['id']})"
    over = d.get("methods", {})
    if not isinstance(over, dict) or not all(isinstance(v, dict) for v in over.values()):
        raise SweepError(f"{where}: `methods` must be a table of method = {{ field = value }}, got {_show(over)}")
    for mname, flags in over.items():
        if mname not in methods:
            raise SweepError(f"{where}: methods.{mname} is not a method of this sweep ({', '.join(methods)})")
        if "expert" in flags:
            raise SweepError(f"{where}: give the dataset's `expert` in its own table, not in methods.{mname}")
        _check_fields(f"{where} methods.{mname}", flags, fields, f"datasets[{i}].methods.{mname}")
    return over


def _one_dataset(i: int, d: Any, methods: dict, fields: dict[str, Kind], check: bool) -> dict:
    """Dataset entry ``i`` (an id or a table), checked: ``{"id", "label", "expert", "flags",
    "methods"}``."""
    d = {"id": d} if isinstance(d, str) else d
    if not isinstance(d, dict) or not isinstance(d.get("id"), str):
        raise SweepError(f"datasets[{i}] must be a string or a table with a string `id`, got {_show(d)}")
    for key in ("label", "expert"):
        if key in d:
            _check_type(f"datasets[{i}].{key}", d[key], "str")
    flags = {k: v for k, v in d.items() if k not in DATASET_KEYS}
    _check_fields(f"datasets[{i}] ({d['id']})", flags, fields, f"datasets[{i}]")
    over = _dataset_methods(i, d, methods, fields)
    if check:
        resolve_dataset(d["id"])
        if isinstance(d.get("expert"), str) and d["expert"] != "self":
            resolve_dataset(d["expert"])
    return {
        "id": d["id"],
        "label": d.get("label") or d["id"],
        "expert": d.get("expert"),
        "flags": flags,
        "methods": over,
    }


def _datasets(spec: dict, methods: dict, fields: dict[str, Kind], check: bool) -> list[dict]:
    """The file's datasets, checked (and, with ``check``, resolved), each with its run label
    (``hopper-medium-v0`` for ``mujoco/hopper/medium-v0`` where those are distinct)."""
    raw = spec.get("datasets")
    if not raw or not isinstance(raw, list):
        raise SweepError(f"datasets must be a non-empty list of dataset ids/paths or tables, got {_show(raw)}")
    datasets = [_one_dataset(i, d, methods, fields, check) for i, d in enumerate(raw)]
    short = ["-".join(d["id"].strip("/").split("/")[-2:]) for d in datasets]  # hopper-medium-v0
    if len(set(short)) == len(short):
        for d, sh in zip(datasets, short):
            if d["label"] == d["id"] and not Path(d["id"]).exists():
                d["label"] = sh
    for d in datasets:
        d["slug"] = _slug(d["label"])
    if len({d["slug"] for d in datasets}) != len(datasets):
        raise SweepError("two datasets have the same label; give them distinct `label`s")
    return datasets


def _method_expert(mname: str, m: dict, d: dict, check: bool) -> tuple[str, str | None]:
    """``(rewards, expert)`` of method ``mname`` on dataset ``d``: SEABO rewards take the
    method's expert, else the dataset's."""
    rewards = m.get("rewards", "seabo" if "expert" in m else "dataset")
    expert = m.get("expert")
    if rewards != "dataset":
        expert = expert or d["expert"]
        if not expert:
            uses = "SEABO rewards" if rewards == "seabo" else "an expert's demonstrations"
            raise SweepError(f"[methods.{mname}] uses {uses} but neither it nor dataset {d['id']!r} names an `expert`")
        if check and expert != "self":
            resolve_dataset(expert)
    elif expert:
        raise SweepError(f'[methods.{mname}] has rewards = "dataset" and an expert')
    return rewards, expert


def _point(d: dict, mname: str, m: dict, rewards: str, expert: str | None, flags: dict, ax: dict, seed: int) -> dict:
    """One run of the grid: its name (``runs/DATASET/METHOD/seedN``), what it runs and the
    ``seabo.train`` keywords."""
    if expert:
        flags["expert"] = expert
    for k in ("expert", "config"):  # the workers' cwd is not ours
        if isinstance(flags.get(k), str) and Path(flags[k]).expanduser().exists():
            flags[k] = str(Path(flags[k]).expanduser().resolve())
    label = mname + "".join(f" {k}={_fmt(v)}" for k, v in ax.items())
    sub = _slug(mname + "".join(f"__{k}={_fmt(v)}" for k, v in ax.items()))
    dpath = Path(d["id"]).expanduser()
    return {
        "name": f"runs/{d['slug']}/{sub}/seed{seed}",
        "dataset": str(dpath.resolve()) if dpath.exists() else d["id"],
        "dataset_label": d["label"],
        "method": mname,
        "label": m.get("label", label),
        "rewards": rewards,
        "expert": expert,
        "labeller": flags.get("labeller", "seabo") if rewards == "seabo" else None,
        "seed": seed,
        # IQL at temperature 0 is behaviour cloning: no reward source to compare
        "algo": flags.get("algo") or ("bc" if flags.get("temperature") == 0 else "iql"),
        "axes": ax,
        "flags": flags,
    }


def expand(spec: dict, *, check_datasets: bool = True) -> list[dict]:
    """The points of a parsed sweep file, every field and dataset checked; each point is
    ``{"name", "dataset", "dataset_label", "method", "label", "rewards", "expert", "algo",
    "seed", "axes", "flags"}`` where ``flags`` are the ``seabo.train`` keywords (without
    ``out``). A dataset's flags override ``[train]``'s, a method's the dataset's, the dataset's
    ``methods.NAME`` table the method's on that dataset, and the grid's all of them."""
    fields = train_fields()
    train = _check_top(spec, fields)
    seeds = _seeds(spec)
    methods = _methods(spec, fields)
    axes = _grid_axes(spec, fields)
    points = []
    for d in _datasets(spec, methods, fields, check_datasets):
        for mname, m in methods.items():
            rewards, expert = _method_expert(mname, m, d, check_datasets)
            mflags = {k: v for k, v in m.items() if k not in METHOD_KEYS and k != "expert"}
            for ax in axes:
                for seed in seeds:
                    flags = {**train, **d["flags"], **mflags, **d["methods"].get(mname, {}), **ax, "seed": seed}
                    points.append(_point(d, mname, m, rewards, expert, flags, ax, seed))
    return points


# --- one run (inside a Ray task) ------------------------------------------------------------------


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, default=str) + "\n")
    os.replace(tmp, path)


def _has_checkpoint(run_dir: Path) -> bool:
    return (run_dir / CHECKPOINT_FILE).exists()


def _node() -> dict:
    """The Ray node this process runs on: ``{"node_id", "node_ip"}`` (``None`` outside Ray)."""
    ray = sys.modules.get("ray")  # a Ray worker has imported it
    try:
        if ray is not None and ray.is_initialized():
            return {"node_id": ray.get_runtime_context().get_node_id(), "node_ip": ray.util.get_node_ip_address()}
    except Exception:
        pass
    return {"node_id": None, "node_ip": None}


def run_point(run_dir: str, point: dict, env: dict | None = None) -> dict:
    """Runs (or resumes, or skips when finished) one sweep point in ``run_dir``; returns its
    ``result.json``. What the Ray tasks call, usable without Ray too."""
    import fcntl

    os.environ.update(env or {})
    import seabo

    rd = Path(run_dir)
    rd.mkdir(parents=True, exist_ok=True)
    with open(rd / LOCK_FILE, "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # a stray worker of a killed sweep still on it: wait
        if (rd / RESULT_FILE).exists():
            return json.loads((rd / RESULT_FILE).read_text())
        if not (rd / POINT_FILE).exists():
            _write_json(rd / POINT_FILE, point)
        resume = _has_checkpoint(rd)
        if not resume:  # killed before its first checkpoint: nothing to resume, start it over
            for name in PARTIAL_RUN_FILES:
                (rd / name).unlink(missing_ok=True)
        _log_attempt(rd, resume)
        t0 = time.time()
        res = None
        if resume:
            try:
                res = seabo.train(resume=rd, quiet=True)
            except RuntimeError as e:
                if "nothing to resume" not in str(e):
                    raise
        if res is None:
            flags = dict(point["flags"])
            res = seabo.train(point["dataset"], out=rd, quiet=True, **flags)
        result = _result(rd, point, res, time.time() - t0, getattr(seabo, "__version__", None))
        _write_json(rd / RESULT_FILE, result)
        return result


def _log_attempt(rd: Path, resume: bool) -> None:
    """One line of ``attempts.jsonl``: when, where and from which step a run (re)starts."""
    with open(rd / ATTEMPTS_FILE, "a") as f:
        line = {
            "started": _now(),
            "host": socket.gethostname(),
            "pid": os.getpid(),
            **_node(),
            "resume": resume,
            "checkpoint_step": (checkpoint_step(rd) or 0) if resume else 0,
            "logged_step": last_step(rd) if resume else 0,
        }
        f.write(json.dumps(line) + "\n")


def _result(rd: Path, point: dict, res: Any, wall: float, version: str | None) -> dict:
    """A finished run's ``result.json``."""
    evals = [r for r in read_jsonl(rd / METRICS_FILE) if r.get("kind") == "eval"]
    return {
        "point": point,
        "steps": res.steps,
        "steps_per_second": res.steps_per_second,
        "last_eval": evals[-1] if evals else res.last_eval,
        "wall_time_s": wall,
        "attempts": len(read_jsonl(rd / ATTEMPTS_FILE)),
        "finished": _now(),
        "host": socket.gethostname(),
        **_node(),
        "seabo_version": version,
    }


# --- the driver -----------------------------------------------------------------------------------


@dataclass
class SweepResult:
    """What a sweep did: its directory, every run's point and result, and the failures."""

    sweep_dir: Path
    runs: list[dict] = field(default_factory=list)
    skipped: int = 0
    failed: list[dict] = field(default_factory=list)
    wall_time_s: float = 0.0


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ModuleNotFoundError(INSTALL_HINT) from None
    return ray


def _plan(spec, out, check_datasets=True):
    data, path = load_spec(spec)
    points = expand(data, check_datasets=check_datasets)
    out = out or data.get("out")
    if not out:
        raise SweepError('no sweep directory: give --out DIR (or `out = "DIR"` in the sweep file)')
    sweep_dir = Path(out).expanduser().resolve()
    for p in points:  # a changed sweep file must not mix into old runs
        old = sweep_dir / p["name"] / POINT_FILE
        if old.exists():
            prev = json.loads(old.read_text())
            if prev.get("flags") != p["flags"] or prev.get("dataset") != p["dataset"]:
                raise SweepError(
                    f"{old.parent} was run with other settings ({prev.get('flags')}) than "
                    f"this sweep asks ({p['flags']}); use another --out or remove that run"
                )
    return data, path, points, sweep_dir


def _init_ray(ray, address: str | None, kw: dict, tries: int = 3) -> None:
    """``ray.init`` of the sweep's cluster: with no ``address`` a local cluster of its own
    ("local": a bare ``ray.init()`` joins the cluster RAY_ADDRESS names, or the last one
    ``ray start`` started on this machine). Ray gives a local node 30 s to register, which a
    loaded machine can miss: that start is tried ``tries`` times."""
    for attempt in range(1, tries + 1):
        try:
            ray.init(address=address or "local", **kw)
            return
        except Exception as e:
            if address is not None or "timed out during startup" not in str(e):
                raise
            ray.shutdown()
            if attempt == tries:
                raise RuntimeError(
                    f"Ray's local cluster did not start in {tries} tries ({e}); on a loaded machine, start "
                    "one with `ray start --head` and pass --address auto"
                ) from e


def _count(name: str, given: Any, from_file: Any) -> int | None:
    """``given`` (an argument) or else ``from_file`` (the sweep file's field), checked to be an
    integer >= 1; ``None`` when neither is set."""
    value = given if given is not None else from_file
    if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
        raise SweepError(f"{name} must be an integer >= 1, got {value!r}")
    return value


def _write_sweep_file(sweep_dir: Path, data: dict, path: Path | None, threads: int, points: list[dict]) -> None:
    """``sweep.json``: the expanded grid and where it came from."""
    sweep_dir.mkdir(parents=True, exist_ok=True)
    _write_json(
        sweep_dir / SWEEP_FILE,
        {
            "name": data.get("name", path.stem if path else sweep_dir.name),
            "description": data.get("description"),
            "source": str(path.resolve()) if path else None,
            "spec": data,
            "threads_per_run": threads,
            "points": points,
            "written": _now(),
        },
    )


def _finished(points: list[dict], sweep_dir: Path, result: SweepResult) -> list[dict]:
    """The points still to run; the finished ones go into ``result`` as skipped."""
    todo = []
    for p in points:
        rd = sweep_dir / p["name"]
        if (rd / RESULT_FILE).exists():
            result.runs.append({"point": p, "run_dir": str(rd), "result": json.loads((rd / RESULT_FILE).read_text())})
            result.skipped += 1
        else:
            todo.append(p)
    return todo


def _run_env(threads: int) -> dict[str, str]:
    """The environment variables of every run's worker."""
    env = {"RAYON_NUM_THREADS": str(threads), "OMP_NUM_THREADS": str(threads)}
    if os.environ.get("MINARI_DATASETS_PATH"):
        env["MINARI_DATASETS_PATH"] = str(Path(os.environ["MINARI_DATASETS_PATH"]).resolve())
    return env


def _record_failure(result: SweepResult, p: dict, rd: Path, msg: str) -> None:
    rd.mkdir(parents=True, exist_ok=True)
    (rd / ERROR_FILE).write_text(msg + "\n")
    result.failed.append({"point": p, "run_dir": str(rd), "error": msg})


class _Driver:
    """The sweep's queue on Ray: starts runs (at most ``max_parallel`` at once), collects
    their results and failures, and requeues those lost with their node."""

    def __init__(self, ray, sweep_dir, todo, points, threads, max_parallel, progress, result):
        self.ray, self.sweep_dir, self.result, self.max_parallel = ray, sweep_dir, result, max_parallel
        self.env = _run_env(threads)
        self.task = ray.remote(run_point).options(num_cpus=threads, max_retries=0, runtime_env={"env_vars": self.env})
        self.bar = _Progress(points, todo, sweep_dir, enabled=progress)
        self.inflight: dict[Any, dict] = {}
        # seed-major: a sweep stopped part-way has whole seeds of every dataset x method finished
        self.queue = sorted(todo, key=lambda p: p["seed"])
        self.lost_errors = _lost_errors(ray)
        self.lost: dict[str, int] = {}  # run name -> times its task was lost with its node

    def run(self) -> None:
        """Until every run has finished or failed."""
        while self.queue or self.inflight:
            while self.queue and (self.max_parallel is None or len(self.inflight) < self.max_parallel):
                p = self.queue.pop(0)
                self.inflight[self.task.remote(str(self.sweep_dir / p["name"]), p, self.env)] = p
            done, _ = self.ray.wait(list(self.inflight), num_returns=1, timeout=1.0)
            for ref in done:
                self._collect(ref)
            self.bar.poll(self.inflight.values())

    def _collect(self, ref) -> None:
        p = self.inflight.pop(ref)
        rd = self.sweep_dir / p["name"]
        try:
            res = self.ray.get(ref)
            (rd / ERROR_FILE).unlink(missing_ok=True)  # an earlier attempt's, now resumed
            self.result.runs.append({"point": p, "run_dir": str(rd), "result": res})
        except self.lost_errors as e:  # its node (or worker) died: run it again, from its checkpoint
            n = self.lost[p["name"]] = self.lost.get(p["name"], 0) + 1
            if n <= REQUEUES:
                self.queue.insert(0, p)
                self.bar.write(_lost_line(e, p, rd, n))
                return
            msg = f"{type(e).__name__}: {e} (lost {n} times; rerun the sweep to resume it from its checkpoint)"
            _record_failure(self.result, p, rd, msg)
            self.bar.write(f"run {p['name']} failed: lost {n} times ({type(e).__name__})")
        except Exception as e:  # a failed run: report it, run the others
            cause = getattr(e, "cause", None) or e
            msg = f"{type(cause).__name__}: {cause}"
            _record_failure(self.result, p, rd, msg)
            self.bar.write(f"run {p['name']} failed: {msg.splitlines()[0] if msg else ''}")
        self.bar.finish(p)

    def stop(self) -> None:
        """Ctrl-C: cancels the runs in flight (each saves a checkpoint)."""
        if self.inflight:
            n = len(self.inflight)
            self.bar.write(f"seabo sweep: stopping {n} run(s); each saves a checkpoint (Ctrl-C again to kill them)...")
            _cancel(self.ray, list(self.inflight))
        print(f"seabo sweep: stopped; rerun the same command to resume ({self.sweep_dir})", file=sys.stderr)


def _own_ray_kwargs(address: str | None) -> dict:
    import logging

    kw: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
    if address is None:
        kw["object_store_memory"] = 256 * 1024**2  # runs return small dicts only
    return kw


def sweep(
    spec: str | os.PathLike | dict,
    *,
    out: str | os.PathLike | None = None,
    address: str | None = None,
    threads_per_run: int | None = None,
    max_parallel: int | None = None,
    progress: bool = True,
    dry_run: bool = False,
) -> SweepResult:
    """Runs every point of the sweep file ``spec`` (a path, or the parsed dict) on Ray.

    ``out`` is the sweep directory (default: the file's ``out``). ``address`` joins an existing
    Ray cluster (``"auto"``, ``"ray://host:10001"``, ...; the sweep directory must then be on a
    path every node shares, and seabo installed on every node); without it a local cluster
    uses every core. Each run is a Ray task with ``threads_per_run`` CPUs (default 1) and as
    many rayon threads; ``max_parallel`` caps the runs in flight. ``dry_run`` only checks the
    file and writes ``sweep.json``. Finished runs are skipped and killed ones resumed; a run
    whose node (or worker) dies is requeued, at most ``REQUEUES`` times, and resumes from its
    checkpoint.
    Ctrl-C cancels the runs (each saves a checkpoint) and raises ``KeyboardInterrupt``.
    Raises ``SweepError`` (a ``ValueError``) for a bad sweep file, before anything runs.
    """
    data, path, points, sweep_dir = _plan(spec, out)
    threads = _count("threads_per_run", threads_per_run, data.get("threads_per_run", 1))
    max_parallel = _count("max_parallel", max_parallel, data.get("max_parallel"))
    if not dry_run:
        _import_ray()  # say what to install before writing anything
    _write_sweep_file(sweep_dir, data, path, threads, points)
    result = SweepResult(sweep_dir)
    todo = _finished(points, sweep_dir, result)
    if dry_run or not todo:
        if progress and not dry_run:
            print(f"seabo sweep: all {len(points)} runs of {sweep_dir} are finished", file=sys.stderr)
        return result

    ray = _import_ray()
    own_ray = not ray.is_initialized()  # a Ray the caller started is left running
    t0 = time.time()
    driver = _Driver(ray, sweep_dir, todo, points, threads, max_parallel, progress, result)
    try:
        if own_ray:
            _init_ray(ray, address, _own_ray_kwargs(address))
        driver.run()
    except KeyboardInterrupt:
        driver.stop()
        raise
    finally:
        driver.bar.close()
        if own_ray:
            ray.shutdown()
    result.wall_time_s = time.time() - t0
    return result


def _dataset_or_none(dataset: str) -> Path | None:
    try:
        return resolve_dataset(dataset)
    except SweepError:
        return None


def plan(
    spec: str | os.PathLike | dict,
    *,
    out: str | os.PathLike | None = None,
    threads_per_run: int | None = None,
    nodes: int = 1,
    timing: bool = True,
) -> dict:
    """What ``sweep(spec, out=out)`` would run, without running it (``seabo sweep FILE --plan``):
    every run's state (to run, resumes from step N, done), the gradient and evaluation steps to
    go and, with ``timing``, the core-hours measured on this machine and their share per node
    for ``nodes`` nodes (see ``seabo.sweep_plan``). Works before the datasets are downloaded."""
    data, _, points, sweep_dir = _plan(spec, out, check_datasets=False)
    threads = _count("threads_per_run", threads_per_run, data.get("threads_per_run", 1))
    nodes = _count("nodes", nodes, None)
    return sweep_plan.plan(points, sweep_dir, _dataset_or_none, threads=threads, nodes=nodes, timing=timing)


def _lost_errors(ray) -> tuple[type[BaseException], ...]:
    """What ``ray.get`` raises for a task whose node or worker process died under it (a node
    that Ray removed raises ``NodeDiedError``), not errors of the run itself."""
    names = ("NodeDiedError", "LocalRayletDiedError", "WorkerCrashedError", "ObjectLostError")
    return tuple(getattr(ray.exceptions, n) for n in names if hasattr(ray.exceptions, n))


def _lost_line(e: BaseException, p: dict, rd: Path, times: int) -> str:
    """``node 10.0.0.5 (6f2a...) lost: requeued run NAME (resumes from step 400)``: the node
    from the error (``NodeDiedError`` names it), else from the run's last attempt."""
    text = str(e)
    node_id = re.search(r"node ID: ([0-9a-f]+)", text)
    node_ip = re.search(r"Node IP: ([0-9A-Fa-f.:]+[0-9A-Fa-f])", text)
    last = (read_jsonl(rd / ATTEMPTS_FILE) or [{}])[-1]
    node_id = node_id.group(1) if node_id else last.get("node_id")
    node_ip = node_ip.group(1) if node_ip else last.get("node_ip")
    node = " ".join(x for x in (node_ip, f"({node_id[:12]})" if node_id else None) if x) or "?"
    what = f"node {node} lost" if "node" in type(e).__name__.lower() else f"{type(e).__name__} on node {node}"
    step = checkpoint_step(rd)
    where = f"resumes from step {step}" if step else "starts over: no checkpoint yet"
    return f"{what}: requeued run {p['name']} ({where}; requeue {times} of {REQUEUES})"


def _cancel(ray, refs) -> None:
    """Asks every run to stop (a KeyboardInterrupt in its worker: it saves a checkpoint), then
    waits for them; a second Ctrl-C kills the workers (they resume from the last checkpoint)."""
    for r in refs:
        try:
            ray.cancel(r, force=False)
        except Exception:
            pass
    try:
        ray.wait(refs, num_returns=len(refs), timeout=120)
    except KeyboardInterrupt:
        for r in refs:
            try:
                ray.cancel(r, force=True)
            except Exception:
                pass


class _Progress:
    """A tqdm bar over the sweep's gradient steps (so the ETA counts partial runs), with the
    finished/all runs in its text; falls back to plain lines without tqdm."""

    def __init__(self, points, todo, sweep_dir, enabled=True):
        self.sweep_dir = sweep_dir
        from seabo.training import train_defaults

        default = int(train_defaults()["steps"])  # TrainConfig::default().steps
        self.steps = {p["name"]: int(p["flags"].get("steps", default)) for p in points}
        self.total_runs = len(points)
        self.finished = len(points) - len(todo)
        self.seen = {p["name"]: last_step(sweep_dir / p["name"]) for p in todo}
        self.enabled = enabled
        self.bar = None
        self.last_poll = 0.0
        if enabled:
            try:
                from tqdm.auto import tqdm
            except ImportError:
                tqdm = None
            total = sum(self.steps[p["name"]] for p in todo)
            if tqdm is not None:
                # started at the steps the unfinished runs have logged, so the ETA counts what is left
                self.bar = tqdm(
                    total=total,
                    initial=sum(min(s, self.steps[n]) for n, s in self.seen.items()),
                    unit="step",
                    unit_scale=True,
                    dynamic_ncols=True,
                    desc="sweep",
                    file=sys.stderr,
                )
                self._text()
            else:
                print(f"seabo sweep: {len(todo)} run(s) to go in {sweep_dir}", file=sys.stderr)

    def _text(self):
        if self.bar is not None:
            self.bar.set_postfix_str(f"runs {self.finished}/{self.total_runs}")

    def _advance(self, name, step):
        step = min(step, self.steps[name])
        if self.bar is not None and step > self.seen.get(name, 0):
            self.bar.update(step - self.seen[name])
        self.seen[name] = max(step, self.seen.get(name, 0))

    def poll(self, points):
        if not self.enabled or time.time() - self.last_poll < 2.0:
            return
        self.last_poll = time.time()
        for p in points:
            self._advance(p["name"], last_step(self.sweep_dir / p["name"]))

    def finish(self, p):
        self.finished += 1
        self._advance(p["name"], self.steps[p["name"]])
        self._text()
        if self.enabled and self.bar is None:
            print(f"seabo sweep: {self.finished}/{self.total_runs} runs done", file=sys.stderr)

    def write(self, msg):
        if self.bar is not None:
            self.bar.write(msg, file=sys.stderr)
        else:
            print(msg, file=sys.stderr)

    def close(self):
        if self.bar is not None:
            self.bar.close()


# --- the command ----------------------------------------------------------------------------------


class _InterruptFlag(list):
    """While active (main thread only), records each SIGINT before Python turns it into
    ``KeyboardInterrupt`` as usual; truthy once one arrived."""

    def __enter__(self):
        import signal

        self._prev = None
        if threading.current_thread() is threading.main_thread():

            def on_sigint(signum, frame):
                self.append(signum)
                signal.default_int_handler(signum, frame)

            self._prev = signal.signal(signal.SIGINT, on_sigint)
        return self

    def __exit__(self, *exc):
        if self._prev is not None:
            import signal

            signal.signal(signal.SIGINT, self._prev)
        return False


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="seabo sweep",
        description=(
            "Run a grid of seabo trainings (datasets x methods x seeds x fields) on Ray. Rerunning "
            "skips finished runs and resumes killed ones; Ctrl-C leaves every run resumable."
        ),
    )
    ap.add_argument("sweep_file", help="the sweep file (TOML); see `python -m pydoc seabo.sweep`")
    ap.add_argument("--out", help="the sweep directory [default: the file's `out`]")
    ap.add_argument(
        "--address",
        help="join this Ray cluster (e.g. auto) instead of starting a local "
        "one; --out must then be a path every node shares",
    )
    ap.add_argument("--threads-per-run", type=int, help="CPUs and rayon threads per run [default: the file's, else 1]")
    ap.add_argument("--max-parallel", type=int, help="at most this many runs at once [default: as many as fit]")
    ap.add_argument("--dry-run", action="store_true", help="check the file, write sweep.json, list the runs")
    ap.add_argument(
        "--plan",
        action="store_true",
        help="list the runs to start and those done, the gradient and evaluation steps, and the core-hours "
        "(timed on this machine); needs no dataset",
    )
    ap.add_argument(
        "--nodes", type=int, default=1, help="with --plan: the core-hours per node for N nodes [default: 1]"
    )
    ap.add_argument("--no-timing", action="store_true", help="with --plan: counts only, no timed updates")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("--json", action="store_true", help="print the runs' results as JSON")
    return ap


def main(argv: list[str] | None = None) -> int:
    """``seabo sweep SWEEP.toml [--out DIR] [--address ADDR] ...``; returns the exit code."""
    a = _parser().parse_args(argv)
    if a.plan:
        return _print_plan(a)
    with _InterruptFlag() as interrupted:
        try:
            res = sweep(
                a.sweep_file,
                out=a.out,
                address=a.address,
                threads_per_run=a.threads_per_run,
                max_parallel=a.max_parallel,
                progress=not (a.quiet or a.json),
                dry_run=a.dry_run,
            )
        except (SweepError, ModuleNotFoundError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2 if isinstance(e, SweepError) else 1
        except KeyboardInterrupt:
            return 130
        except Exception as e:
            if not interrupted:
                raise
            # Ctrl-C landed inside Ray (starting or stopping its cluster), which raised its own
            # error instead of KeyboardInterrupt: still an interruption, and every run resumable
            print(f"seabo sweep: interrupted ({type(e).__name__}: {e})", file=sys.stderr)
            return 130
    return _print_result(a, res)


def _print_result(a: argparse.Namespace, res: SweepResult) -> int:
    """Prints what a sweep did (the runs of a --dry-run); returns the exit code."""
    if a.dry_run:
        spec = json.loads((res.sweep_dir / SWEEP_FILE).read_text())
        for p in spec["points"]:
            state = "done" if (res.sweep_dir / p["name"] / RESULT_FILE).exists() else "to run"
            print(f"{p['name']}\t{state}")
        print(f"{len(spec['points'])} runs, {res.skipped} finished", file=sys.stderr)
        return 0
    if a.json:
        print(
            json.dumps(
                {
                    "sweep_dir": str(res.sweep_dir),
                    "runs": res.runs,
                    "failed": res.failed,
                    "skipped": res.skipped,
                    "wall_time_s": res.wall_time_s,
                },
                default=str,
            )
        )
    else:
        print(
            f"seabo sweep: {len(res.runs)} runs finished ({res.skipped} already were), "
            f"{len(res.failed)} failed, {res.wall_time_s:.0f} s; report: seabo report {res.sweep_dir}"
        )
    for f in res.failed:
        print(f"failed: {f['run_dir']}: {f['error']}", file=sys.stderr)
    return 1 if res.failed else 0


def _print_plan(a: argparse.Namespace) -> int:
    try:
        p = plan(a.sweep_file, out=a.out, threads_per_run=a.threads_per_run, nodes=a.nodes, timing=not a.no_timing)
    except (SweepError, ModuleNotFoundError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2 if isinstance(e, SweepError) else 1
    print(json.dumps(p, default=str) if a.json else sweep_plan.text(p))
    return 0


if __name__ == "__main__":
    sys.exit(main())
