"""The Decision Transformer's policy as numpy code: it keeps the episode's history (states,
actions, returns-to-go, timesteps) and acts on its last ``context_len`` steps, as seabo's
evaluation does (``Learner::episode_policy``) and as the authors' ``evaluate_episode_rtg``.

>>> policy = seabo.load_policy("runs/hopper-dt")   # doctest: +SKIP
>>> obs, _ = env.reset(seed=0); policy.reset()     # doctest: +SKIP
>>> action = policy(obs)                            # doctest: +SKIP
>>> obs, reward, terminated, truncated, _ = env.step(action)   # doctest: +SKIP
>>> action = policy(obs, reward)                    # doctest: +SKIP
"""

from __future__ import annotations

import math

import numpy as np

MASKED = np.float32(-1e4)  # GPT2's replaced (future) and added (padded key) scores


def _layer_norm(x, w, b, eps):
    mean = x.mean(-1, keepdims=True)
    c = x - mean
    var = (c * c).mean(-1, keepdims=True)
    return c / np.sqrt(var + np.float32(eps)) * w + b


def _activation(name):
    if name == "relu":
        return lambda x: np.maximum(x, 0.0)
    if name == "gelu-new":
        c = np.float32(math.sqrt(2.0 / math.pi))
        return lambda x: np.float32(0.5) * x * (1.0 + np.tanh(c * (x + np.float32(0.044715) * x**3)))
    raise ValueError(f"a Decision Transformer with activation {name!r}: this seabo knows relu and gelu-new")


class DecisionTransformerPolicy:
    """A trained Decision Transformer (``--algo dt``): ``reset()`` at each episode's start, then
    ``policy(obs)`` at its first step and ``policy(obs, reward)`` after each step (the reward the
    previous action got), giving actions in the environment's action bounds when they are known.
    The return-to-go starts at the run's target return over ``scale`` and falls by each reward
    over ``scale`` (``dt.returns_to_go = "env-reward"``) or by the target's per-step share
    (``"schedule"``)."""

    def __init__(self, tensors: dict, cfg: dict, obs_mean, obs_std, low=None, high=None):
        self.t = {k: np.asarray(v, dtype=np.float32) for k, v in tensors.items() if not k.startswith("adam_")}
        self.cfg = cfg
        self.obs_mean, self.obs_std = obs_mean, obs_std
        self.low, self.high = low, high
        self.act = _activation(cfg["activation"])
        self.target, self.length = (float(v) for v in self.t["condition"])
        self.reset()

    @property
    def obs_dim(self) -> int:
        return self.t["embed_state.weight"].shape[1]

    @property
    def action_dim(self) -> int:
        return self.t["predict_action.weight"].shape[0]

    def reset(self) -> None:
        """Starts a new episode (forgets the history)."""
        self._states, self._actions, self._rtg, self._timesteps = [], [], [], []

    def __call__(self, obs, reward: float | None = None) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float64)
        if x.ndim != 1 or x.shape[0] != self.obs_dim:
            raise ValueError(
                f"one observation of width {self.obs_dim} per call (got shape {x.shape}): the policy keeps one "
                "episode's history; make one policy per episode that runs at the same time"
            )
        if not np.all(np.isfinite(x)):
            raise ValueError("the observation holds a non-finite value: the policy acts only on finite observations")
        if (reward is None) != (not self._states):
            raise ValueError(
                "give the previous step's reward after the first step (policy(obs, reward)), and none at the "
                "first (call reset() when an episode starts)"
            )
        cfg = self.cfg
        scale, last = cfg["scale"], cfg["max_ep_len"] - 1
        if self._states:
            fall = reward if cfg["returns_to_go"] == "env-reward" else self.target / max(self.length, 1.0)
            self._rtg.append(np.float32(np.float64(self._rtg[-1]) - fall / scale))
            self._timesteps.append(min(self._timesteps[-1] + 1, last))
        else:
            self._rtg.append(np.float32(self.target / scale))
            self._timesteps.append(0)
        if self.obs_mean is not None:
            x = (x - self.obs_mean) / self.obs_std
        self._states.append(x.astype(np.float32))
        self._actions.append(np.zeros(self.action_dim, dtype=np.float32))
        k = cfg["context_len"]
        for h in (self._states, self._actions, self._rtg, self._timesteps):
            del h[:-k]
        a = self._predict()
        self._actions[-1] = a
        a = a.astype(np.float64)
        if self.low is not None and self.high is not None:
            a = np.clip(self.low + (np.clip(a, -1, 1) + 1.0) * 0.5 * (self.high - self.low), self.low, self.high)
        return a

    def _predict(self) -> np.ndarray:
        """The action at the last state token of the history (no padding is needed: padded keys
        get no weight, so the last ``n <= K`` steps alone give the same)."""
        t, cfg = self.t, self.cfg
        e, heads = t["embed_ln.weight"].shape[0], cfg["n_head"]
        d, eps = e // heads, cfg["layer_norm_eps"]
        s, a = np.stack(self._states), np.stack(self._actions)
        r = np.asarray(self._rtg, dtype=np.float32)[:, None]
        time = t["embed_timestep.weight"][np.asarray(self._timesteps)]
        tokens = np.stack(
            [
                r @ t["embed_return.weight"].T + t["embed_return.bias"] + time,
                s @ t["embed_state.weight"].T + t["embed_state.bias"] + time,
                a @ t["embed_action.weight"].T + t["embed_action.bias"] + time,
            ],
            axis=1,
        ).reshape(-1, e)
        x = _layer_norm(tokens, t["embed_ln.weight"], t["embed_ln.bias"], 1e-5)
        n = x.shape[0]
        future = np.arange(n)[None, :] > np.arange(n)[:, None]
        for i in range(cfg["n_layer"]):
            p = f"blocks.{i}."
            y = _layer_norm(x, t[p + "ln_1.weight"], t[p + "ln_1.bias"], eps)
            qkv = y @ t[p + "attn.c_attn.weight"].T + t[p + "attn.c_attn.bias"]
            att = np.zeros_like(x)
            for h in range(heads):
                q, kk, v = (qkv[:, m * e + h * d : m * e + (h + 1) * d] for m in range(3))
                scores = np.where(future, MASKED, q @ kk.T / np.float32(math.sqrt(d)))
                w = np.exp(scores - scores.max(-1, keepdims=True))
                att[:, h * d : (h + 1) * d] = (w / w.sum(-1, keepdims=True)) @ v
            x = x + att @ t[p + "attn.c_proj.weight"].T + t[p + "attn.c_proj.bias"]
            y = _layer_norm(x, t[p + "ln_2.weight"], t[p + "ln_2.bias"], eps)
            y = self.act(y @ t[p + "mlp.c_fc.weight"].T + t[p + "mlp.c_fc.bias"])
            x = x + y @ t[p + "mlp.c_proj.weight"].T + t[p + "mlp.c_proj.bias"]
        hs = _layer_norm(x[-2], t["ln_f.weight"], t["ln_f.bias"], eps)
        return np.tanh(hs @ t["predict_action.weight"].T + t["predict_action.bias"])
