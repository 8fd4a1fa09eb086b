"""The Python that seabo's Rust learners run: evaluation and online envs, logging, the plot.

``seabo train``, ``seabo eval`` and ``seabo finetune`` (the Rust crate ``seabo-learn``, module
``gym``) import this module and call its functions: :func:`make_env` builds a dataset's
recorded environment, :class:`VectorEpisodes` runs evaluation episodes side by side in one
Gymnasium vector env, :func:`make_online`, :func:`reset` and :func:`step` drive the env of
online fine-tuning, :func:`plot_learning_curve` draws a run's curve and :class:`Logger` writes
TensorBoard and Weights & Biases scalars.

Example:
    >>> from seabo.host import VectorEpisodes
    >>> run = VectorEpisodes(None, "Pendulum-v1", episodes=3, seed=7, width=2)
    >>> while (obs := run.observations()).size:
    ...     run.step([0.0] * (obs.size // 3))
    >>> len(run.returns), run.successes
    (3, None)
    >>> run.close()
"""

from __future__ import annotations

import functools
import hashlib
import json
import os

import gymnasium as gym
import numpy as np

from seabo._compat import patch_gymnasium_robotics
from seabo.config import CONFIG_KEYS
from seabo.spaces import flatten_observations

#: Words of an env id or spec that mark a Gymnasium-Robotics environment.
ROBOTICS = ("gymnasium_robotics", "AntMaze", "PointMaze", "Adroit", "Kitchen")

#: The info keys in which goal-reaching envs (the mazes, Adroit) report success.
SUCCESS_KEYS = ("success", "is_success")

#: Episode seeds wrap around as Rust's ``u64::wrapping_add`` does.
_SEED_MASK = 2**64 - 1


def _made(build, text: str) -> gym.Env:
    """``build()``, with the install hint when the env needs gymnasium-robotics; Dict and Tuple
    observations flattened in ``gymnasium.spaces.flatten`` order."""
    robotics = any(k in text for k in ROBOTICS)
    if robotics:
        try:
            patch_gymnasium_robotics()
        except ImportError:
            pass  # no gymnasium-robotics here: build() says what is missing
    try:
        env = build()
    except (ImportError, gym.error.Error) as e:
        if robotics:
            raise RuntimeError(f"{e}: this environment needs gymnasium-robotics: pip install 'seabo[robotics]'") from e
        raise
    return flatten_observations(env)


def make_env(spec_json: str | None, env_id: str | None = None) -> gym.Env:
    """The env as ``MinariDataset.recover_environment`` builds it from a recorded ``EnvSpec``
    (JSON: kwargs, ``max_episode_steps``, additional wrappers), else ``gymnasium.make(env_id)``."""
    if spec_json is not None:
        spec = gym.envs.registration.EnvSpec.from_json(spec_json)
        return _made(lambda: gym.make(spec), spec_json)
    if env_id is None:
        raise ValueError("make_env needs a recorded env spec (JSON) or an env id")
    return _made(lambda: gym.make(env_id), env_id)


def make_online(env_id: str, expert, config_json: str | None, key_leaves: str | None) -> gym.Env:
    """``gymnasium.make(env_id)``; a SEABO env gets the run's expert transitions
    ``(s, a, s', obs_dim, action_dim)`` (flat sequences) and labeller config (JSON), so that its
    online reward is the one the run was trained on."""
    kwargs = {}
    if expert is not None:
        (s, a, s2), (o, na) = expert[:3], expert[3:]
        s, a, s2 = (np.asarray(x, dtype=np.float64).reshape(-1, w) for x, w in ((s, o), (a, na), (s2, o)))
        config = {k: v for k, v in json.loads(config_json).items() if k in CONFIG_KEYS}
        kwargs = dict(expert=(s, a, s2), key_leaves=key_leaves, **config)
    return _made(lambda: gym.make(env_id, **kwargs), env_id)


def step(env: gym.Env, action) -> tuple[list[float], float, float | None, bool, bool]:
    """One step: the flat float64 observation, the reward, the env's own reward
    (``info["env_reward"]`` of a SEABO env, else ``None``), terminated, truncated."""
    obs, reward, terminated, truncated, info = env.step(np.asarray(action, dtype=np.float32))
    true = info.get("env_reward")
    return (
        np.asarray(obs, dtype=np.float64).ravel().tolist(),
        float(reward),
        None if true is None else float(true),
        bool(terminated),
        bool(truncated),
    )


def reset(env: gym.Env, seed: int) -> list[float]:
    """Starts an episode from ``seed``; the first observation, flat float64."""
    obs, _ = env.reset(seed=seed)
    return np.asarray(obs, dtype=np.float64).ravel().tolist()


def _success_flag(value) -> bool | None:
    """An info success value as a flag (``None`` when it is no number, such as ``None``)."""
    try:
        return float(value) > 0.5
    except (TypeError, ValueError):
        return None


class _EvalEnv(gym.Wrapper):
    """An evaluation env in a vector env: its infos cut down to the success keys (the vector
    env batches every key of every step), and parked after its last episode:
    ``reset(options={"park": True})`` keeps its last observation, and its steps give no
    reward, never end and simulate nothing until the next reset."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._parked, self._last = False, None

    def reset(self, *, seed=None, options=None):
        if options and options.get("park"):
            self._parked = True
            return self._last, {}
        self._parked = False
        self._last, info = self.env.reset(seed=seed, options=options or None)
        return self._last, _success_info(info)

    def step(self, action):
        if self._parked:
            return self._last, 0.0, False, False, {}
        self._last, reward, terminated, truncated, info = self.env.step(action)
        return self._last, reward, terminated, truncated, _success_info(info)


def _success_info(info: dict) -> dict:
    return {k: info[k] for k in SUCCESS_KEYS if k in info}


def _eval_env(spec_json: str | None, env_id: str | None) -> gym.Env:
    return _EvalEnv(make_env(spec_json, env_id))


class VectorEpisodes:
    """``episodes`` evaluation episodes of one env, ``width`` at a time side by side in a
    ``gymnasium.vector.SyncVectorEnv`` (MuJoCo steps in this process). Episode ``i`` starts
    from ``reset(seed=seed + i)``; a slot whose episode ends takes the next episode, or is
    parked when none is left. :meth:`observations` and :meth:`step` see the running episodes
    in slot order, so a policy gets the same rows, in the same order, as when the episodes ran
    in separate envs; autoreset is off, so nothing past an episode's end counts."""

    def __init__(self, spec_json: str | None, env_id: str | None, episodes: int, seed: int, width: int):
        if episodes < 1 or width < 1:
            raise ValueError(f"VectorEpisodes needs at least one episode and slot, got {episodes} and {width}")
        if not hasattr(gym.vector, "AutoresetMode"):
            raise RuntimeError(f"evaluation needs gymnasium>=1.1 (found {gym.__version__}): pip install -U gymnasium")
        width = min(width, episodes)
        make = functools.partial(_eval_env, spec_json, env_id)
        self.vec = gym.vector.SyncVectorEnv(
            [make] * width, copy=False, autoreset_mode=gym.vector.AutoresetMode.DISABLED
        )
        self._returns = np.zeros(episodes)
        self._success: list[bool | None] = [None] * episodes
        self._seed, self._next = seed, width
        self._episode = np.arange(width)  # slot -> its episode, -1 once parked
        self._last_reward = np.zeros(width)  # slot -> its episode's previous reward
        obs, _ = self.vec.reset(seed=[self._episode_seed(i) for i in range(width)])
        self._obs = np.array(obs, dtype=np.float64).reshape(width, -1)

    def _episode_seed(self, episode: int) -> int:
        return (self._seed + episode) & _SEED_MASK

    @property
    def returns(self) -> list[float]:
        """The undiscounted return of each episode (so far)."""
        return self._returns.tolist()

    @property
    def successes(self) -> list[bool] | None:
        """Per episode: whether it reached its goal; ``None`` when the env never reports it."""
        if all(s is None for s in self._success):
            return None
        return [bool(s) for s in self._success]

    def running(self) -> tuple[list[int], list[float]]:
        """The running episodes' indices and the reward each got at its previous step (0 at its
        first), in the order of :meth:`observations`."""
        live = self._episode >= 0
        return self._episode[live].tolist(), self._last_reward[live].tolist()

    def observations(self) -> np.ndarray:
        """The observations of the running episodes (float64 rows, slot order); empty when
        every episode has ended."""
        return self._obs[self._episode >= 0]

    def step(self, actions) -> None:
        """Steps every running episode with its row of ``actions`` (flat, in the env's units, in
        the order of :meth:`observations`); ended episodes hand their slot to the next."""
        live = self._episode >= 0
        batch = np.zeros((len(live), *self.vec.single_action_space.shape), dtype=np.float32)
        batch[live] = np.asarray(actions, dtype=np.float32).reshape(int(live.sum()), -1)
        obs, reward, terminated, truncated, info = self.vec.step(batch)
        self._obs = np.array(obs, dtype=np.float64).reshape(len(live), -1)
        self._returns[self._episode[live]] += reward[live]
        self._last_reward[live] = reward[live]
        if info:
            for slot in np.flatnonzero(live):
                self._note_success(self._episode[slot], info, slot)
        ended = live & (terminated | truncated)
        if ended.any():
            self._refill(ended)

    def _note_success(self, episode: int, info: dict, slot: int) -> None:
        for key in SUCCESS_KEYS:
            if key in info and info[f"_{key}"][slot]:
                flag = _success_flag(info[key][slot])
                if flag is not None:
                    self._success[episode] = bool(self._success[episode]) or flag

    def _refill(self, ended: np.ndarray) -> None:
        """Gives each ended slot (in slot order) the next episode, or parks it."""
        refill, seeds = np.zeros_like(ended), [None] * len(ended)
        for slot in np.flatnonzero(ended):
            if self._next < len(self._returns):
                self._episode[slot], seeds[slot], refill[slot] = self._next, self._episode_seed(self._next), True
                self._last_reward[slot] = 0.0
                self._next += 1
            else:
                self._episode[slot] = -1
        if refill.any():
            obs, _ = self.vec.reset(seed=seeds, options={"reset_mask": refill})
            self._obs[refill] = np.asarray(obs, dtype=np.float64).reshape(len(ended), -1)[refill]
        park = ended & ~refill
        if park.any():
            self.vec.reset(options={"reset_mask": park, "park": True})

    def close(self) -> None:
        """Closes the envs."""
        self.vec.close()


def plot_learning_curve(metrics: str, png: str, title: str) -> bool:
    """Draws the ``eval`` records of a run's ``metrics.jsonl`` (normalized score when the run
    has one, else return; mean and a one-std band per evaluation) into ``png``; ``False``
    (nothing drawn) when there are none. Needs matplotlib."""
    steps, ys, sd, label = [], [], [], "return"
    with open(metrics) as f:
        for line in f:
            try:
                r = json.loads(line)
            except ValueError:
                continue
            if r.get("kind") != "eval":
                continue
            steps.append(r["step"])
            if r.get("normalized_mean") is not None:
                label = "normalized score"
                ys.append(r["normalized_mean"])
                sd.append(r["normalized_std"])
            else:
                ys.append(r["return_mean"])
                sd.append(r["return_std"])
    if not steps:
        return False
    _draw(steps, ys, sd, label, title, png)
    return True


def _draw(steps, ys, sd, label: str, title: str, png: str) -> None:
    try:
        import matplotlib
    except ImportError as e:
        raise RuntimeError("the learning curve needs matplotlib: pip install matplotlib") from e
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(steps, ys, marker="o")
    ax.fill_between(steps, [y - s for y, s in zip(ys, sd)], [y + s for y, s in zip(ys, sd)], alpha=0.2)
    ax.set_xlabel("gradient steps")
    ax.set_ylabel(label)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


class Logger:
    """TensorBoard (tensorboardX's ``SummaryWriter``, event files in ``run_dir/tensorboard``)
    and Weights & Biases scalars; the W&B run is named ``name``, holds ``config`` (JSON) and
    takes its id from the run directory."""

    def __init__(self, run_dir: str, tensorboard: bool, wandb_project: str | None, name: str, config: str):
        self.tb = self.run = None
        if tensorboard:
            try:
                from tensorboardX import SummaryWriter
            except ImportError as e:
                raise RuntimeError("--tensorboard needs the tensorboardX package: pip install 'seabo[logging]'") from e
            self.tb = SummaryWriter(logdir=os.path.join(run_dir, "tensorboard"))
        if wandb_project:
            try:
                import wandb
            except ImportError as e:
                raise RuntimeError("--wandb needs the wandb package: pip install 'seabo[logging]'") from e
            # the id names the run directory: a resumed run continues its W&B run, and two
            # directories (a sweep's runs/A/iql/seed0 and runs/B/iql/seed0) never share one
            run_id = hashlib.sha256(os.path.abspath(run_dir).encode()).hexdigest()[:16]
            self.run = wandb.init(
                project=wandb_project, name=name, dir=run_dir, config=json.loads(config), resume="allow", id=run_id
            )

    def log(self, group: str, step: int, values) -> None:
        """Logs ``(name, value)`` pairs as ``group/name`` at ``step``."""
        if self.tb is not None:
            for k, v in values:
                self.tb.add_scalar(f"{group}/{k}", v, step)
        if self.run is not None:
            self.run.log({f"{group}/{k}": v for k, v in values}, step=step)

    def close(self) -> None:
        """Flushes and closes the writers."""
        if self.tb is not None:
            self.tb.close()
        if self.run is not None:
            self.run.finish()
