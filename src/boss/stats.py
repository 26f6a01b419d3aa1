"""Aggregate statistics over runs, as rliable (Agarwal et al., 2021) defines them.

A score matrix is ``[num_runs, num_tasks]``: for ``boss report`` one row per seed and one
column per (floorplan, evaluation task). The point estimate is the interquartile mean (IQM,
the mean of the middle 50 % of all entries, scipy's ``trim_mean(x, 0.25)``); its 95 %
confidence interval comes from a stratified bootstrap: each replicate resamples the runs of
every task column independently, with replacement, and the interval is the replicates'
percentiles. The generator is seeded, so a report prints the same interval every time.

rliable draws from numpy's global random state and needs arch, pandas and seaborn; this is
the same estimator in plain numpy (a test cross-checks it against rliable where it imports).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean of all entries: ``scipy.stats.trim_mean(scores, 0.25, axis=None)``."""
    flat = np.sort(np.asarray(scores, dtype=np.float64).ravel())
    if flat.size == 0:
        raise ValueError("iqm of an empty score matrix")
    cut = int(0.25 * flat.size)  # scipy rounds the trimmed count down, per side
    return float(flat[cut:flat.size - cut].mean())


def mean(scores: np.ndarray) -> float:
    return float(np.mean(scores))


def stratified_bootstrap(scores: np.ndarray, statistic=iqm, reps: int = 2000,
                         seed: int = 0) -> np.ndarray:
    """``reps`` values of ``statistic`` on resampled matrices: within each task column, runs
    are drawn with replacement (rliable's ``StratifiedBootstrap``). ``scores: [runs, tasks]``."""
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 2 or scores.size == 0:
        raise ValueError(f"expected a [runs, tasks] score matrix, got shape {scores.shape}")
    runs, tasks = scores.shape
    rng = np.random.default_rng(seed)
    rows = rng.integers(0, runs, size=(reps, runs, tasks))
    resampled = scores[rows, np.arange(tasks)[None, None, :]]  # [reps, runs, tasks]
    if statistic is iqm:  # the same trimmed mean, all replicates at once
        flat = np.sort(resampled.reshape(reps, -1), axis=1)
        cut = int(0.25 * flat.shape[1])
        return flat[:, cut:flat.shape[1] - cut].mean(axis=1)
    return np.array([statistic(r) for r in resampled])


@dataclass(frozen=True)
class Interval:
    """A point estimate with its 95 % stratified-bootstrap CI (the replicates' percentiles,
    which need not contain the estimate), and mean ± sd over runs (the sd of each run's mean
    over tasks) for comparison with the paper's tables."""

    estimate: float
    low: float
    high: float
    mean: float
    sd: float
    runs: int

    def to_json(self) -> dict:
        return {k: round(float(v), 4) if isinstance(v, float) else v
                for k, v in self.__dict__.items()}


def interval_estimate(scores: np.ndarray, statistic=iqm, reps: int = 2000, seed: int = 0,
                      confidence: float = 0.95) -> Interval:
    """Point estimate and percentile CI of ``statistic`` over a ``[runs, tasks]`` matrix."""
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim == 1:
        scores = scores[:, None]
    replicates = stratified_bootstrap(scores, statistic, reps, seed)
    tail = (1 - confidence) / 2 * 100
    low, high = np.percentile(replicates, [tail, 100 - tail])
    per_run = scores.mean(axis=1)  # sd over runs (seeds), as the paper's ± is
    return Interval(statistic(scores), float(low), float(high), float(scores.mean()),
                    float(per_run.std(ddof=1)) if len(per_run) > 1 else 0.0,
                    int(scores.shape[0]))


def separated(a: Interval, b: Interval) -> bool:
    """Whether ``a`` lies entirely above ``b`` (non-overlapping CIs)."""
    return a.low > b.high
