"""Reliable statistics over runs and tasks (Agarwal et al., 2021, "Deep RL at the Edge of the
Statistical Precipice"), with numpy only: aggregate mean, median, interquartile mean
(IQM) and optimality gap, the probability of improvement, score distributions (performance
profiles), and their stratified-bootstrap confidence intervals.

Scores are given per task as a list of 1-D arrays (one score per run; tasks may have different
numbers of runs). With the same number of runs in every task these are exactly the definitions
of the authors' ``rliable`` package (``rliable.metrics.aggregate_*``,
``probability_of_improvement``, ``library.run_score_deviation``), which the tests check when it
is importable; the bootstrap resamples runs with replacement within each task, independently per
task (rliable's ``StratifiedBootstrap``; for the probability of improvement the two methods'
runs are resampled independently, ``StratifiedIndependentBootstrap``), and the interval is the
percentile interval (rliable's default).

Every statistic is written for a batch: it takes per-task arrays of shape ``(R, n_task)`` (``R``
bootstrap replicates, or ``R = 1`` for the point estimate) and returns shape ``(R,)`` (or
``(R, len(taus))``), so a bootstrap is a few vectorised numpy calls.

Example:
    >>> import numpy as np
    >>> from seabo import stats
    >>> tasks = [np.array([10., 20., 30.]), np.array([50., 60., 70.])]
    >>> float(stats.point(stats.mean, tasks)), float(stats.point(stats.iqm, tasks))
    (40.0, 40.0)
    >>> est, lo, hi = stats.interval(stats.iqm, tasks, reps=2000, seed=0)
    >>> bool(lo <= est <= hi)
    True
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

#: A batched statistic: per-task arrays of shape (R, n_task) -> shape (R,) or (R, k).
Statistic = Callable[[Sequence[np.ndarray]], np.ndarray]


def _as_tasks(scores) -> list[np.ndarray]:
    """A (runs x tasks) matrix or a list of per-task score vectors -> a list of float64 vectors."""
    if isinstance(scores, np.ndarray) and scores.ndim == 2:
        tasks = [scores[:, j] for j in range(scores.shape[1])]
    else:
        tasks = list(scores)
    out = [np.asarray(t, dtype=np.float64).reshape(-1) for t in tasks]
    if not out:
        raise ValueError("no tasks")
    for j, t in enumerate(out):
        if t.size == 0:
            raise ValueError(f"task {j} has no runs")
        if not np.all(np.isfinite(t)):
            raise ValueError(f"task {j} has a non-finite score")
    return out


# --- batched statistics -------------------------------------------------------------------------


def mean(tasks: Sequence[np.ndarray]) -> np.ndarray:
    """Mean over tasks of each task's mean score (rliable's ``aggregate_mean``)."""
    return np.mean(task_means(tasks), axis=1)


def median(tasks: Sequence[np.ndarray]) -> np.ndarray:
    """Median over tasks of each task's mean score (rliable's ``aggregate_median``)."""
    return np.median(task_means(tasks), axis=1)


def iqm(tasks: Sequence[np.ndarray]) -> np.ndarray:
    """Interquartile mean of all runs of all tasks: the mean of the middle 50% after dropping
    ``floor(n/4)`` scores at each end (``scipy.stats.trim_mean(x, 0.25)``, rliable's
    ``aggregate_iqm``)."""
    flat = np.sort(np.concatenate(tasks, axis=1), axis=1)
    n = flat.shape[1]
    cut = int(0.25 * n)
    return flat[:, cut : n - cut].mean(axis=1)


def optimality_gap(tasks: Sequence[np.ndarray], gamma: float = 100.0) -> np.ndarray:
    """How far the runs fall short of ``gamma`` on average: ``gamma - mean(min(score, gamma))``
    over all runs of all tasks (rliable's ``aggregate_optimality_gap``; ``gamma`` = 100 on the
    normalized-score scale, where 100 is the expert)."""
    flat = np.concatenate(tasks, axis=1)
    return gamma - np.minimum(flat, gamma).mean(axis=1)


def task_means(tasks: Sequence[np.ndarray]) -> np.ndarray:
    """Each task's mean score, shape (R, n_tasks)."""
    return np.stack([t.mean(axis=1) for t in tasks], axis=1)


def total(tasks: Sequence[np.ndarray]) -> np.ndarray:
    """Sum over tasks of each task's mean score (the paper's "Total" row)."""
    return task_means(tasks).sum(axis=1)


def score_distribution(taus: np.ndarray) -> Statistic:
    """The performance profile at thresholds ``taus``: the fraction of all runs (of all tasks)
    whose score exceeds tau (rliable's ``run_score_deviation``, its default profile)."""
    taus = np.asarray(taus, dtype=np.float64)

    def profile(tasks: Sequence[np.ndarray]) -> np.ndarray:
        flat = np.concatenate(tasks, axis=1)  # (R, N)
        return (flat[:, :, None] > taus[None, None, :]).mean(axis=1)  # (R, len(taus))

    return profile


def probability_of_improvement(tasks_x: Sequence[np.ndarray], tasks_y: Sequence[np.ndarray]) -> np.ndarray:
    """P(X > Y) averaged over tasks, where per task it is the probability that a random run of X
    scores higher than a random run of Y, ties counting half (the Mann-Whitney U statistic over
    ``n_x * n_y``; rliable's ``probability_of_improvement``)."""
    if len(tasks_x) != len(tasks_y):
        raise ValueError("X and Y must have the same tasks")
    per_task = []
    for x, y in zip(tasks_x, tasks_y):
        d = x[:, :, None] - y[:, None, :]  # (R, n_x, n_y)
        per_task.append(((d > 0) + 0.5 * (d == 0)).mean(axis=(1, 2)))
    return np.mean(np.stack(per_task, axis=1), axis=1)


# --- point estimates and bootstrap intervals -----------------------------------------------------


def point(stat: Statistic, scores, *more) -> np.ndarray:
    """``stat`` on the data itself (no resampling): a scalar array, or a vector for profiles."""
    groups = [_as_tasks(s) for s in (scores, *more)]
    return stat(*[[t[None, :] for t in g] for g in groups])[0]


def bootstrap(
    stat: Statistic, scores, *more, reps: int = 10_000, seed: int | None = 0, chunk: int = 2_000
) -> np.ndarray:
    """``reps`` stratified-bootstrap replicates of ``stat``: in each, every task's runs (of each
    score group independently) are drawn with replacement, as many as the task has. Returns an
    array of shape (reps,) or (reps, k)."""
    if reps < 1:
        raise ValueError(f"reps must be >= 1, got {reps}")
    groups = [_as_tasks(s) for s in (scores, *more)]
    if len(groups) > 1 and len({len(g) for g in groups}) != 1:
        raise ValueError("every score group needs the same tasks")
    rng = np.random.default_rng(seed)
    out = []
    done = 0
    while done < reps:
        r = min(chunk, reps - done)
        sample = [[t[rng.integers(0, t.size, size=(r, t.size))] for t in g] for g in groups]
        out.append(stat(*sample))
        done += r
    return np.concatenate(out, axis=0)


def interval(
    stat: Statistic, scores, *more, reps: int = 10_000, confidence: float = 0.95, seed: int | None = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(point estimate, lower, upper): the percentile interval of ``reps`` stratified-bootstrap
    replicates at ``confidence`` (two-sided, e.g. the 2.5th and 97.5th percentiles)."""
    if not 0 < confidence < 1:
        raise ValueError("confidence must be in (0, 1)")
    est = point(stat, scores, *more)
    reps_ = bootstrap(stat, scores, *more, reps=reps, seed=seed)
    tail = (1 - confidence) / 2
    lo, hi = np.percentile(reps_, [100 * tail, 100 * (1 - tail)], axis=0)
    return est, lo, hi


AGGREGATES: dict[str, Statistic] = {
    "IQM": iqm,
    "mean": mean,
    "median": median,
    "optimality gap": optimality_gap,
}
