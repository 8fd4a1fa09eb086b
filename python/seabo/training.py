"""Training and evaluation from Python: the same Rust run pipeline as ``seabo train``.

Example:
    >>> import seabo                                                    # doctest: +SKIP
    >>> run = seabo.train("mujoco/hopper/medium-v0", expert="mujoco/hopper/expert-v0",
    ...                   out="runs/hopper-seabo", steps=100_000, seed=0)
    >>> run.last_eval["normalized_mean"], run.learning_curve
    >>> policy = seabo.load_policy("runs/hopper-seabo")                # numpy in, actions out
    >>> seabo.evaluate("runs/hopper-seabo", episodes=10, seed=0)["normalized"]
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from safetensors import safe_open

from seabo import _core
from seabo.runfiles import CHECKPOINT_FILE, CHECKPOINT_METADATA_KEY, METRICS_FILE, OLD_CHECKPOINT_FILE, RUN_FILE


@dataclass(frozen=True)
class TrainResult:
    """What a training call did; ``metrics()`` reads the run's ``metrics.jsonl``."""

    run_dir: Path
    label: str
    steps: int
    steps_per_second: float
    last_eval: dict | None
    learning_curve: Path | None

    def metrics(self, kind: str | None = None) -> list[dict]:
        """The logged records (``kind="train"`` losses, ``kind="eval"`` evaluations, or all)."""
        with open(self.run_dir / METRICS_FILE) as f:
            rows = [json.loads(line) for line in f if line.strip()]
        return [r for r in rows if kind is None or r.get("kind") == kind]

    def record(self) -> dict:
        """The run's ``run.json``: version, the full resolved request, status, wall time."""
        return json.loads((self.run_dir / RUN_FILE).read_text())


def option_schema() -> list[dict]:
    """The option schema: every run option, as ``seabo train --help`` lists them, each a dict
    with its ``name`` (the keyword), ``flag``, config ``paths``, ``type`` (``count``,
    ``optional_count``, ``number``, ``text``, ``choice``, ``text_or_list``, ``switch``,
    ``negated_switch``), ``choices``, ``owners`` (the learners or labeller it belongs to;
    empty: every run), ``labelling`` (``seabo annotate`` takes it too), ``help`` and
    ``default``. Declared once in Rust, beside each config."""
    return json.loads(_core._option_schema())


def run_options() -> dict[str, str]:
    """Every run option ``seabo.train`` takes as a keyword, with its help and default (read
    from the Rust config structs, as ``seabo train --help`` shows them)."""
    return {o["name"]: o["help"] for o in option_schema()}


def train_defaults() -> dict:
    """The default configuration of a run (``TrainConfig::default()``), as a dict."""
    return json.loads(_core._train_defaults())


def train(
    dataset: str | os.PathLike | None = None,
    *,
    out: str | os.PathLike | None = None,
    expert: str | os.PathLike | None = None,
    resume: str | os.PathLike | None = None,
    quiet: bool = False,
    **options: Any,
) -> TrainResult:
    """Trains a learner on ``dataset`` (a Minari id, a dataset folder or a D4RL file) into ``out``.

    Rewards are the dataset's, or SEABO's against ``expert`` (an id, a path or ``"self"``),
    computed in-process by the same kernel as ``seabo annotate``; ``algo="bc"`` uses none.
    Keywords: every run option of ``seabo train`` with ``_`` for ``-`` (``run_options()``
    lists them with their defaults: ``algo=``, ``steps=``, ``seed=``, ``eval_every=``,
    ``eval_episodes=``, ``eval_obs_noise=``, ``temperature=``, ``beta=``,
    ``normalize_states=True``, ...), ``set={"iql.max_weight": 50}`` for any config path,
    ``preset="antmaze"``, ``config="file.toml"``, ``expert_episodes=``, ``expert_ids=``,
    ``env_id=``, ``max_episode_steps=``, ``no_eval=True``. ``resume=RUN_DIR`` continues a
    stopped run. Evaluation runs in this interpreter's Gymnasium, in the dataset's own
    environment spec.

    Raises ``ValueError`` for bad options, ``RuntimeError`` for failures (missing dataset,
    widths that disagree, unknown environment), ``KeyboardInterrupt`` on Ctrl-C (the run
    directory keeps a checkpoint: ``train(resume=run_dir)``).
    """
    fs = lambda p: None if p is None else os.fspath(p)  # noqa: E731
    report = json.loads(
        _core._train(
            fs(dataset),
            fs(out),
            fs(expert),
            fs(resume),
            quiet,
            {k: (fs(v) if isinstance(v, os.PathLike) else v) for k, v in options.items()},
        )
    )
    return TrainResult(
        run_dir=Path(report["run_dir"]),
        label=report["label"],
        steps=report["steps"],
        steps_per_second=report["steps_per_second"],
        last_eval=report["last_eval"],
        learning_curve=Path(report["learning_curve"]) if report["learning_curve"] else None,
    )


def evaluate(
    run_dir: str | os.PathLike, *, episodes: int = 10, seed: int = 0, obs_noise: float = 0.0, env_id: str | None = None
) -> dict:
    """Evaluates the checkpoint of ``run_dir`` in its dataset's environment (or ``env_id``):
    ``episodes`` episodes, episode ``i`` reset with seed ``seed + i``, Gaussian noise of std
    ``obs_noise`` on the observations the policy sees. Returns the evaluation record:
    ``returns`` and ``normalized`` (per episode), their means and stds, ``step``."""
    return json.loads(_core._evaluate(os.fspath(run_dir), episodes, seed, obs_noise, env_id))


def finetune_defaults() -> dict:
    """The defaults of :func:`finetune`'s options (``steps``, ``bc_decay``, ``eval_every``,
    ``eval_episodes``, ``checkpoint_every``, ``log_every``, ``seed``)."""
    return json.loads(_core._finetune_defaults())


def finetune(
    run_dir: str | os.PathLike,
    *,
    env: str | None = None,
    out: str | os.PathLike | None = None,
    resume: bool = False,
    no_eval: bool = False,
    quiet: bool = False,
    **options: Any,
) -> dict:
    """Continues the ``seabo.train`` run in ``run_dir`` online in the Gymnasium env ``env``
    (``seabo finetune``): a replay buffer seeded with the run's offline data (its training
    rewards) and filled by the policy's own transitions, one gradient step per env step. In a
    ``SEABO-*`` env the online reward is SEABO's from the run's expert and labeller config, so
    the agent never sees the true reward; evaluation scores the policy by the run's dataset
    env. Writes to ``out`` (default ``run_dir/finetune``); ``resume=True`` continues it.
    ``options``: the fields of :func:`finetune_defaults` (``steps=``, ``bc_decay=True``, ``seed=``, ...).

    Returns the report (``out_dir``, ``online_steps``, ``steps_per_second``, ``episodes``,
    ``last_eval``, ``learning_curve``). Raises ``ValueError`` for bad options or an env whose
    spaces differ from the run's (before anything is written), ``FileExistsError`` when ``out``
    holds a fine-tuning already, ``KeyboardInterrupt`` on Ctrl-C (a checkpoint remains).
    """
    unknown = set(options) - set(finetune_defaults())
    if unknown:
        raise ValueError(f"unknown finetune options {sorted(unknown)}; expected {sorted(finetune_defaults())}")
    config = {**finetune_defaults(), **options}
    out = None if out is None else os.fspath(out)
    return json.loads(_core._finetune(os.fspath(run_dir), env, out, resume, no_eval, quiet, config))


#: The epsilon of the LayerNorm after a hidden layer (flax's, as ReBRAC's networks use it).
LAYER_NORM_EPS = 1e-6


class Policy:
    """A trained policy as numpy code: ``policy(obs)`` for one observation (1-D) or a batch
    (2-D) gives actions in the environment's action bounds, computed from the weights of the
    run's ``checkpoint.safetensors``: normalised observations, the actor's ReLU layers (each
    followed by its LayerNorm where it has one), ``tanh`` of the first ``action_dim`` outputs (a
    Gaussian policy's mean), then scaled from ``[-1, 1]`` to ``[low, high]`` when the bounds are
    known."""

    def __init__(
        self,
        layers: list[tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray] | None]],
        obs_mean: np.ndarray | None,
        obs_std: np.ndarray | None,
        low: np.ndarray | None = None,
        high: np.ndarray | None = None,
        action_dim: int | None = None,
    ):
        self.layers = layers
        self.obs_mean, self.obs_std = obs_mean, obs_std
        self.low, self.high = low, high
        self._action_dim = action_dim or layers[-1][0].shape[0]

    @property
    def obs_dim(self) -> int:
        return self.layers[0][0].shape[1]

    @property
    def action_dim(self) -> int:
        return self._action_dim

    def __call__(self, obs) -> np.ndarray:
        if isinstance(obs, dict):
            raise ValueError(
                "the policy takes flat observations: flatten a Dict one first "
                "(gymnasium.spaces.flatten(env.observation_space, obs), or gymnasium.wrappers.FlattenObservation)"
            )
        x = np.asarray(obs, dtype=np.float64)
        single = x.ndim == 1
        x = np.atleast_2d(x)
        if x.shape[1] != self.obs_dim:
            raise ValueError(f"observations of width {x.shape[1]}, the policy takes {self.obs_dim}")
        bad = np.argwhere(~np.isfinite(x))
        if bad.size:
            row, col = bad[0]
            raise ValueError(
                f"observations contain a non-finite value ({x[row, col]}) at row {row}, column {col}: "
                "the policy acts only on finite observations"
            )
        if self.obs_mean is not None:
            x = (x - self.obs_mean) / self.obs_std
        a = np.tanh(self._outputs(x.astype(np.float32))[:, : self.action_dim]).astype(np.float64)
        if self.low is not None and self.high is not None:
            a = np.clip(self.low + (np.clip(a, -1, 1) + 1.0) * 0.5 * (self.high - self.low), self.low, self.high)
        return a[0] if single else a

    def _outputs(self, h: np.ndarray) -> np.ndarray:
        """The actor's outputs (before ``tanh``) for normalised float32 observations."""
        for i, (w, b, norm) in enumerate(self.layers):
            h = h @ w.T + b
            if i + 1 < len(self.layers):
                h = np.maximum(h, 0.0)
            if norm is not None:
                c = h - h.mean(axis=1, keepdims=True)
                h = c / np.sqrt((c * c).mean(axis=1, keepdims=True) + LAYER_NORM_EPS) * norm[0] + norm[1]
        return h


def _avg_l1_norm(x: np.ndarray) -> np.ndarray:
    """TD7's ``AvgL1Norm``: each row over the mean of its absolute values (at least 1e-8)."""
    return x / np.maximum(np.abs(x).mean(axis=1, keepdims=True), 1e-8)


class SalePolicy(Policy):
    """TD7's actor (SALE): its first layer's output under ``AvgL1Norm`` beside the state embedding
    ``z_s`` of the fixed encoder (``fixed_encoder.zs.*``: two ELU layers, a linear one, ``AvgL1Norm``),
    then two ReLU layers and the output."""

    def __init__(self, layers, encoder, obs_mean, obs_std, low=None, high=None, action_dim=None):
        super().__init__(layers, obs_mean, obs_std, low, high, action_dim)
        self.encoder = encoder

    def _outputs(self, x: np.ndarray) -> np.ndarray:
        def elu(h):
            return np.where(h > 0, h, np.expm1(np.minimum(h, 0.0)))

        (w0, b0), (w1, b1), (w2, b2) = self.encoder
        zs = _avg_l1_norm(elu(elu(x @ w0.T + b0) @ w1.T + b1) @ w2.T + b2)
        (a0, c0, _), *rest = self.layers
        h = np.concatenate([_avg_l1_norm(x @ a0.T + c0), zs], axis=1)
        for i, (w, b, _) in enumerate(rest):
            h = h @ w.T + b
            if i + 1 < len(rest):
                h = np.maximum(h, 0.0)
        return h


def load_policy(run_dir: str | os.PathLike, *, action_space=None) -> Policy:
    """The policy of a run directory as a :class:`Policy` (numpy observation(s) -> action(s)); a
    Decision Transformer's as a :class:`seabo.dt_policy.DecisionTransformerPolicy`, which keeps
    the episode's history (``reset()``, then ``policy(obs)`` and ``policy(obs, reward)``).

    Reads ``checkpoint.safetensors`` (tensors ``actor.0.weight`` ... in PyTorch's layout)
    with the ``safetensors`` package. Actions are
    scaled to ``action_space`` (a Gymnasium Box), else to the bounds of the run's environment
    when Gymnasium can make it, else left in ``[-1, 1]``."""
    run_dir = Path(run_dir)
    tensors, header = read_checkpoint(run_dir / CHECKPOINT_FILE)
    layers = []
    i = 0
    while f"actor.{i}.weight" in tensors:
        norm = tuple(tensors.get(f"actor.{i}.norm.{k}") for k in ("weight", "bias"))
        layers.append((tensors[f"actor.{i}.weight"], tensors[f"actor.{i}.bias"], None if norm[0] is None else norm))
        i += 1
    sequence = "embed_timestep.weight" in tensors  # a Decision Transformer
    if not layers and not sequence:
        raise ValueError(f"{run_dir}: the checkpoint holds no actor.N.weight tensors")
    mean = None if header.get("obs_mean") is None else np.asarray(header["obs_mean"])
    std = None if header.get("obs_std") is None else np.asarray(header["obs_std"])
    low = high = None
    if action_space is None:
        try:
            record = json.loads((run_dir / RUN_FILE).read_text())
            recipe = record.get("eval_env") or {}
            spec = recipe.get("spec")
            env = gym.make(gym.envs.registration.EnvSpec.from_json(spec)) if spec else gym.make(recipe["id"])
            action_space = env.action_space
            env.close()
        except Exception:  # the bounds are a convenience: without them actions stay in [-1, 1]
            action_space = None
    if action_space is not None:
        low, high = np.asarray(action_space.low, np.float64), np.asarray(action_space.high, np.float64)
    if sequence:
        from seabo.dt_policy import DecisionTransformerPolicy

        return DecisionTransformerPolicy(tensors, header["config"]["dt"], mean, std, low, high)
    if "fixed_encoder.zs.0.weight" in tensors:  # TD7
        encoder = [(tensors[f"fixed_encoder.zs.{i}.weight"], tensors[f"fixed_encoder.zs.{i}.bias"]) for i in range(3)]
        return SalePolicy(layers, encoder, mean, std, low, high, header.get("action_dim"))
    return Policy(layers, mean, std, low, high, header.get("action_dim"))


def read_checkpoint(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict]:
    """The tensors (name -> float32 array) and the seabo header of a checkpoint, read with the
    ``safetensors`` package (PyTorch: ``safetensors.torch.load_file``, JAX:
    ``safetensors.flax.load_file`` read the same file)."""
    path = Path(path)
    if not path.exists():
        old = path.with_name(OLD_CHECKPOINT_FILE)
        if old.exists():
            raise ValueError(
                f"{old} is in the old {OLD_CHECKPOINT_FILE} format (seabo's before safetensors checkpoints), which "
                "this version does not read: train the run again"
            )
        raise FileNotFoundError(f"{path}: no checkpoint (is this a seabo run directory?)")
    with safe_open(str(path), framework="np") as f:
        header = json.loads((f.metadata() or {}).get(CHECKPOINT_METADATA_KEY, "{}"))
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    return tensors, header
