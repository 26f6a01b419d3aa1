"""IQM and stratified-bootstrap CIs (boss.stats) on hand-made score matrices."""

import numpy as np
import pytest

from boss.app.results import verdict
from boss.stats import Interval, interval_estimate, iqm, stratified_bootstrap


def test_iqm_is_the_25_percent_trimmed_mean():
    scores = np.array([[0.0, 10.0], [1.0, 2.0], [3.0, 4.0], [100.0, 5.0]])  # 8 entries
    # sorted: 0 1 2 3 4 5 10 100 -> drop 2 each side -> mean(2, 3, 4, 5)
    assert iqm(scores) == pytest.approx(3.5)
    assert iqm(np.arange(10.0)) == pytest.approx(np.mean([2, 3, 4, 5, 6, 7]))  # int(2.5) = 2
    scipy_stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(0)
    for size in (4, 5, 7, 20, 21):
        x = rng.normal(size=size)
        assert iqm(x) == pytest.approx(scipy_stats.trim_mean(x, 0.25))


def test_interval_is_deterministic_contains_the_estimate_and_collapses_on_constants():
    rng = np.random.default_rng(1)
    scores = rng.uniform(size=(5, 4))
    a, b = interval_estimate(scores, seed=3), interval_estimate(scores, seed=3)
    assert a == b
    assert a.low <= a.estimate <= a.high and a.low < a.high
    assert interval_estimate(scores, seed=4) != a  # the seed is really used
    flat = interval_estimate(np.full((5, 4), 0.7))
    assert flat.low == flat.high == flat.estimate == pytest.approx(0.7)
    assert flat.sd == pytest.approx(0, abs=1e-12)
    assert a.mean == pytest.approx(scores.mean()) and a.runs == 5


def test_bootstrap_resamples_runs_within_each_task():
    # each row sums to 5: resampling whole rows would always give a mean of 2.5; resampling
    # each task's runs independently (rliable's stratified bootstrap) does not
    scores = np.stack([np.arange(6.0), 5 - np.arange(6.0)], axis=1)
    replicates = stratified_bootstrap(scores, statistic=np.mean, reps=500, seed=0)
    assert replicates.std() > 0.3
    assert replicates.mean() == pytest.approx(2.5, abs=0.1)
    # and within a task only that task's values appear: column 0 holds 0..5 only
    one_task = stratified_bootstrap(scores[:, :1], statistic=np.min, reps=200, seed=0)
    assert set(one_task) <= set(range(6))
    with pytest.raises(ValueError):
        stratified_bootstrap(np.zeros((0, 2)))


def test_interval_matches_numbers_rliable_printed():
    # rliable 1.2.0 (arch 7.2, pandas 2), np.random.seed(0), get_interval_estimates(
    # {"m": scores}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=50000) on this
    # matrix printed IQM 0.45350965, CI [0.32217421, 0.58335378]
    scores = np.random.default_rng(2).uniform(size=(5, 4))
    ours = interval_estimate(scores, reps=20000, seed=0)
    assert ours.estimate == pytest.approx(0.45350965, abs=1e-7)
    assert ours.low == pytest.approx(0.32217421, abs=0.005)
    assert ours.high == pytest.approx(0.58335378, abs=0.005)


def test_interval_matches_rliable_where_it_is_installed():
    rly = pytest.importorskip("rliable.library")
    metrics = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(2)
    scores = rng.uniform(size=(5, 4))
    ours = interval_estimate(scores, reps=20000, seed=0)
    point, ci = rly.get_interval_estimates({"m": scores}, lambda x: np.array(
        [metrics.aggregate_iqm(x)]), reps=20000)
    assert ours.estimate == pytest.approx(point["m"][0])
    assert ours.low == pytest.approx(ci["m"][0][0], abs=0.02)
    assert ours.high == pytest.approx(ci["m"][1][0], abs=0.02)


def test_verdicts_compare_intervals():
    hi, lo = Interval(0.8, 0.7, 0.9, 0.8, 0.1, 5), Interval(0.3, 0.2, 0.4, 0.3, 0.1, 5)
    overlap = Interval(0.65, 0.5, 0.75, 0.65, 0.1, 5)
    assert verdict(hi, lo) == "holds" and verdict(lo, hi) == "reversed"
    assert verdict(hi, overlap) == "higher, CIs overlap"
    assert verdict(overlap, hi) == "lower, CIs overlap"
    assert verdict(hi, hi) == "equal"
    single = Interval(0.9, 0.9, 0.9, 0.9, 0.0, 1)
    assert verdict(single, lo).startswith("undecided")
