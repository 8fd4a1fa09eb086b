"""seabo: SEABO rewards (Lyu et al., ICLR 2024) from one expert trajectory.

Every transition gets ``r = alpha * exp(-beta * d / |A|)``, where ``d`` is the distance from its
key ``(s, a, s')`` to the nearest transition of an expert. The search runs in a Rust kernel.

Example:
    >>> import numpy as np, seabo
    >>> rng = np.random.default_rng(0)
    >>> s, a, s2 = rng.normal(size=(100, 11)), rng.normal(size=(100, 3)), rng.normal(size=(100, 11))
    >>> ann = seabo.Annotator(s, a, s2)            # the expert's transitions
    >>> r = ann.rewards(s[:5], a[:5], s2[:5])      # on the expert itself: reward 1
    >>> bool(np.allclose(r, 1.0))
    True
"""

from seabo._core import Annotator, __version__
from seabo.envs import register_all as _register_all
from seabo.labellers import label
from seabo.report import report
from seabo.sweep import sweep
from seabo.training import Policy, TrainResult, evaluate, finetune, load_policy, option_schema, run_options, train
from seabo.wrappers import reward_fn

_register_all()

__all__ = [
    "Annotator",
    "Policy",
    "TrainResult",
    "__version__",
    "evaluate",
    "finetune",
    "label",
    "load_policy",
    "report",
    "reward_fn",
    "option_schema",
    "run_options",
    "sweep",
    "train",
]
