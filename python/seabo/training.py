"""``seabo.train``: IQL on a Minari/D4RL dataset, the same Rust trainer as ``seabo train``.

Example:
    >>> import seabo                                                    # doctest: +SKIP
    >>> run = seabo.train("mujoco/hopper/medium-v0", expert="mujoco/hopper/expert-v0",
    ...                   out="runs/hopper-seabo", steps=100_000, seed=0)
    >>> run.last_eval["normalized_mean"], run.learning_curve
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class TrainResult:
    """What a training call did; ``metrics()`` reads the run's ``metrics.jsonl``."""

    run_dir: Path
    steps: int
    steps_per_second: float
    last_eval: dict | None
    learning_curve: Path | None

    def metrics(self, kind: str | None = None) -> list[dict]:
        """The logged records (``kind="train"`` losses, ``kind="eval"`` evaluations, or all)."""
        with open(self.run_dir / "metrics.jsonl") as f:
            rows = [json.loads(line) for line in f if line.strip()]
        return [r for r in rows if kind is None or r.get("kind") == kind]


def _flags(options: dict[str, Any]) -> list[str]:
    argv = []
    for key, value in options.items():
        flag = "--" + key.replace("_", "-")
        if value is None or value is False:
            continue
        if value is True:
            argv.append(flag)
        elif isinstance(value, (list, tuple)):
            argv += [flag, ",".join(map(str, value))]
        else:
            argv += [flag, os.fspath(value) if isinstance(value, os.PathLike) else str(value)]
    return argv


def train(dataset: str | os.PathLike | None = None, *, out: str | os.PathLike | None = None,
          expert: str | os.PathLike | None = None, resume: str | os.PathLike | None = None,
          quiet: bool = False, **options: Any) -> TrainResult:
    """Trains IQL on ``dataset`` (a Minari id, a dataset folder or a D4RL file) into ``out``.

    Rewards are the dataset's, or SEABO's against ``expert`` (an id, a path or ``"self"``),
    computed in-process by the same kernel as ``seabo annotate``. Every other keyword is a
    ``seabo train`` flag with ``_`` for ``-`` (see ``seabo train --help``): ``steps=``, ``seed=``,
    ``eval_every=``, ``eval_episodes=``, ``temperature=`` (0 gives behaviour cloning),
    ``beta=``, ``expert_episodes=``, ``normalize_states=True``, ``no_eval=True``, ...
    ``resume=RUN_DIR`` continues a stopped run. Evaluation runs this interpreter's Gymnasium.

    Raises ``ValueError`` for bad options, ``RuntimeError`` for failures (missing dataset,
    widths that disagree, unknown environment), ``KeyboardInterrupt`` on Ctrl-C (the run
    directory keeps a checkpoint: ``train(resume=run_dir)``).
    """
    from seabo import _core

    argv = ["seabo", "train"] + ([os.fspath(dataset)] if dataset is not None else [])
    argv += _flags({"out": out, "expert": expert, "resume": resume, "quiet": quiet, **options})
    report = json.loads(_core._train(argv))
    return TrainResult(
        run_dir=Path(report["run_dir"]),
        steps=report["steps"],
        steps_per_second=report["steps_per_second"],
        last_eval=report["last_eval"],
        learning_curve=Path(report["learning_curve"]) if report["learning_curve"] else None,
    )
