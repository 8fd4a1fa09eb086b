"""Type stubs for the compiled kernel ``seabo._core``."""

from typing import Any, Literal, TypedDict

import numpy as np
import numpy.typing as npt
from typing_extensions import Unpack

__version__: str

Mode = Literal["sas", "sa", "ss"]
MetricName = Literal["euclidean", "manhattan", "cosine"]
BackendName = Literal["auto", "kdtree", "balltree", "brute", "pca", "hnsw"]

class Config(TypedDict, total=False):
    """The reward config keywords (defaults: alpha 1, beta 0.5, k 1, sas, euclidean, True, 0, auto;
    hnsw_m 16, hnsw_ef_construction 100, hnsw_ef_search 64, used by backend "hnsw" only)."""

    alpha: float
    beta: float
    k: int
    mode: Mode
    metric: MetricName
    divide_by_action_dim: bool
    bias: float
    backend: BackendName
    hnsw_m: int
    hnsw_ef_construction: int
    hnsw_ef_search: int

class Annotator:
    """SEABO reward annotator: an exact nearest-neighbour index over one expert's transitions.

    ``r = alpha * exp(-beta * d / |A|) - bias * alpha`` with ``d`` the distance from a
    transition's key to its ``k``-th nearest expert key. Inputs may be float32 or float64
    (any array-like, 2-D); outputs are float64. Every error is a ``ValueError``.
    The GIL is released while the kernel computes.
    """

    def __init__(
        self,
        expert_observations: npt.ArrayLike,
        expert_actions: npt.ArrayLike | None,
        expert_next_observations: npt.ArrayLike,
        *,
        action_dim: int | None = None,
        **config: Unpack[Config],
    ) -> None: ...
    @staticmethod
    def from_keys(keys: npt.ArrayLike, action_dim: int, **config: Unpack[Config]) -> Annotator:
        """Builds an annotator from a ready ``(n, width)`` key matrix."""
    def rewards(
        self, observations: npt.ArrayLike, actions: npt.ArrayLike | None, next_observations: npt.ArrayLike
    ) -> npt.NDArray[np.float64]:
        """SEABO reward of each transition (one float64 per row)."""
    def distances(
        self, observations: npt.ArrayLike, actions: npt.ArrayLike | None, next_observations: npt.ArrayLike
    ) -> npt.NDArray[np.float64]:
        """Distance of each transition's key to its k-th nearest expert key."""
    def reward(
        self, observation: npt.ArrayLike, action: npt.ArrayLike | None, next_observation: npt.ArrayLike
    ) -> float:
        """SEABO reward of one transition (1-D arrays): the wrappers' per-step call."""
    def rewards_from_keys(self, keys: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """SEABO reward of each row of a ready ``(n, key_width)`` key matrix."""
    @property
    def config(self) -> dict[str, Any]: ...
    @property
    def key_width(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def expert_size(self) -> int: ...
    @property
    def backend(self) -> str: ...
    def __len__(self) -> int: ...

class Labeller:
    """A labeller (``"seabo"``, ``"otr"``, ``"pwil"``, ``"uds"``) fit to expert episodes; use
    :func:`seabo.label`. ``config_json`` is ``{"name": ..., **fields}`` (``seabo.config.config_json``)."""

    def __init__(
        self,
        config_json: str,
        expert_observations: npt.ArrayLike,
        expert_actions: npt.ArrayLike,
        expert_next_observations: npt.ArrayLike,
        expert_lengths: list[int],
    ) -> None: ...
    def label(
        self,
        observations: npt.ArrayLike,
        actions: npt.ArrayLike,
        next_observations: npt.ArrayLike,
        lengths: list[int],
    ) -> npt.NDArray[np.float64]:
        """The reward of every step of the episodes (float64, one per row)."""
    @property
    def expert_reward(self) -> float | None:
        """The reward UDS and SQIL give the expert's own transitions, added to the data (else None)."""
    def expert_copies(self, data_steps: int, expert_steps: int) -> int:
        """How many times the expert's episodes are added to data of ``data_steps`` steps."""
    @property
    def name(self) -> str: ...
    @property
    def config_json(self) -> str:
        """The labeller's full config, as JSON."""

class PwilRewarder:
    """PWIL's online rewarder: ``reset()`` at each episode's start, then ``reward(obs, action)``
    per step (the observation the action was taken in)."""

    def __init__(
        self,
        config_json: str,
        expert_observations: npt.ArrayLike,
        expert_actions: npt.ArrayLike,
        expert_lengths: list[int],
    ) -> None: ...
    def reset(self) -> None:
        """Every expert atom back at full mass: call at each episode's start."""
    def reward(self, observation: npt.ArrayLike, action: npt.ArrayLike) -> float:
        """The reward of the next step, taken at ``observation`` with ``action``."""
    def copy(self) -> PwilRewarder:
        """An independent copy (same expert, its own mass): one per sub-environment."""
    @property
    def obs_dim(self) -> int:
        """The observation width the rewarder takes."""

# Private entry points of the Python package (seabo.config, seabo.datasets, seabo.cli, seabo.envs, seabo.training).
def _annotator_from_state(keys: npt.ArrayLike, action_dim: int, config: dict[str, Any]) -> Annotator: ...
def _annotate_dataset(dataset: str, expert: str, out_id: str, **options: Any) -> str: ...
def _resolve_dataset(arg: str) -> str: ...
def _cli_main(argv: list[str], standalone: bool = False) -> int: ...
def _env_specs() -> str: ...
def _train(
    dataset: str | None = None,
    out: str | None = None,
    expert: str | None = None,
    resume: str | None = None,
    quiet: bool = False,
    options: dict[str, Any] | None = None,
) -> str: ...
def _evaluate(
    run_dir: str, episodes: int = 10, seed: int = 0, obs_noise: float = 0.0, env_id: str | None = None
) -> str: ...
def _finetune(
    run_dir: str,
    env: str | None = None,
    out: str | None = None,
    resume: bool = False,
    no_eval: bool = False,
    quiet: bool = False,
    config: dict[str, Any] | None = None,
) -> str: ...
def _finetune_defaults() -> str: ...
def _option_schema() -> str: ...
def _labellers() -> str: ...
def _train_defaults() -> str: ...
def _machine_info() -> str: ...
def _run_files() -> dict[str, str]: ...
def _seabo_defaults() -> dict[str, Any]: ...
