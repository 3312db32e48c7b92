"""pharmapick.stats against hand-computed values: the Wilson interval, the IQM (one sample and row-wise), both
bootstraps over seeds and the probability of improvement."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from pharmapick.stats import (
    bootstrap_ci,
    iqm,
    iqm_difference,
    iqm_rows,
    mean_rows,
    poi_interval,
    probability_of_improvement,
    stratified_bootstrap,
    wilson_interval,
)


def test_wilson_interval_hand_computed_values_and_ends() -> None:
    # 8 of 10, z = 1.96: centre (0.8 + 0.19208) / 1.38416 = 0.716738, half 1.96 * sqrt(0.025604) / 1.38416 = 0.226581
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.490157, abs=1e-5) and hi == pytest.approx(0.943319, abs=1e-5)
    # 0 of n: the low end is exactly 0, the high end z^2 / (n + z^2) (3.8415 / 6.8415 for n = 3)
    assert wilson_interval(0, 3) == (0.0, pytest.approx(0.561497, abs=1e-6))
    assert wilson_interval(3, 3) == (pytest.approx(0.438503, abs=1e-6), 1.0)
    assert wilson_interval(400, 400) == (pytest.approx(0.990488, abs=1e-6), 1.0)  # the figure docs/results.md quotes
    assert wilson_interval(0, 0) == (0.0, 1.0)  # no trials: nothing known
    assert all(isinstance(v, float) for v in wilson_interval(5, 9))


def test_wilson_interval_z_sets_the_confidence_level() -> None:
    # z = 1 (68.27%), 5 of 10: centre 0.5, half sqrt(0.025 + 0.0025) / 1.1 = 0.150756
    lo, hi = wilson_interval(5, 10, z=1.0)
    assert lo == pytest.approx(0.5 - 0.150756, abs=1e-6) and hi == pytest.approx(0.5 + 0.150756, abs=1e-6)
    assert wilson_interval(5, 10, z=2.575829)[0] < wilson_interval(5, 10)[0]  # 99% is wider than 95%


def test_bootstrap_ci_degenerate_samples_have_zero_width() -> None:
    assert bootstrap_ci(np.array([0.9, 0.9, 0.9, 0.9])) == (0.9, 0.9)
    assert bootstrap_ci(np.array([0.7])) == (0.7, 0.7)


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        # two runs a, b: resampled means are a (1/4), (a+b)/2 (1/2), b (1/4), so the 2.5/97.5% points are a and b
        ([0.9, 0.95], (0.9, 0.95)),
        # 0, 0, 1: P(resampled mean = 1) = 1/27 > 2.5%, P(mean = 0) = 8/27
        ([0.0, 0.0, 1.0], (0.0, 1.0)),
        # four 0s and a 1: P(mean >= 0.6) = 0.058 > 2.5% > P(mean >= 0.8) = 0.0067
        ([0.0, 0.0, 0.0, 0.0, 1.0], (0.0, 0.6)),
    ],
)
def test_bootstrap_ci_hand_computed_percentiles(values: list[float], expected: tuple[float, float]) -> None:
    assert bootstrap_ci(np.array(values)) == pytest.approx(expected, abs=1e-12)


def test_bootstrap_ci_is_seeded_and_agrees_with_an_independent_resampling() -> None:
    values = np.array([0.82, 0.9, 0.91, 0.95, 0.97, 0.99])
    first = bootstrap_ci(values)
    assert bootstrap_ci(values.copy()) == first  # same numbers on every call
    rng = np.random.default_rng(123)
    means = rng.choice(values, size=(200_000, values.size)).mean(axis=1)
    assert first == pytest.approx(tuple(np.percentile(means, [2.5, 97.5])), abs=0.01)


def test_bootstrap_ci_covers_a_known_mean_about_95_percent_of_the_time() -> None:
    # 20 runs from N(0.7, 0.1^2); the percentile bootstrap covers ~94% at this size (slightly under 95%)
    rng = np.random.default_rng(1)
    hits = sum(lo <= 0.7 <= hi for lo, hi in (bootstrap_ci(rng.normal(0.7, 0.1, size=20)) for _ in range(300)))
    assert 0.91 <= hits / 300 <= 0.97


def test_iqm_three_runs_weights_the_outer_runs_by_a_quarter() -> None:
    # each run holds 1/3 of the mass; [0.25, 0.75] takes 1/12 of the outer ones (weight 1/4) and all of the middle
    assert iqm(np.array([0.9, 0.2, 0.5])) == pytest.approx((0.25 * 0.2 + 0.5 + 0.25 * 0.9) / 1.5, abs=1e-12)
    assert iqm(np.array([0.2, 0.5, 0.9])) == pytest.approx(0.516667, abs=1e-6)
    assert iqm(np.array([0.2, 0.5, 0.9])) != pytest.approx(np.mean([0.2, 0.5, 0.9]), abs=1e-3)  # not the mean


def test_iqm_five_and_ten_runs_hand_computed() -> None:
    # n = 5: mass 0.2 each; [0.25, 0.75] holds 0.15 of runs 2 and 4 (weight 3/4) and all of run 3
    five = np.array([0.1, 0.4, 0.6, 0.8, 1.0])
    assert iqm(five) == pytest.approx((0.75 * 0.4 + 0.6 + 0.75 * 0.8) / 2.5, abs=1e-12)
    assert iqm(five) == pytest.approx(0.6, abs=1e-12)
    # n = 10: mass 0.1 each; half of runs 3 and 8, all of runs 4-7
    ten = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.6, 0.7, 0.8, 0.9, 1.0])
    assert iqm(ten) == pytest.approx((0.5 * 0.2 + 0.3 + 0.4 + 0.6 + 0.7 + 0.5 * 0.8) / 5, abs=1e-12)
    assert iqm(ten[::-1]) == pytest.approx(0.5, abs=1e-12)  # order does not matter


@pytest.mark.parametrize("n", [4, 8, 12, 20])
def test_iqm_equals_the_25_percent_trimmed_mean_when_n_is_a_multiple_of_4(n: int) -> None:
    values = np.random.default_rng(n).uniform(size=n)
    assert iqm(values) == pytest.approx(stats.trim_mean(values, 0.25), abs=1e-12)


def test_iqm_of_one_and_two_runs_is_their_mean_and_empty_is_an_error() -> None:
    assert iqm(np.array([0.8])) == pytest.approx(0.8) and iqm(np.array([0.8, 0.9])) == pytest.approx(0.85)
    with pytest.raises(ValueError, match="empty"):
        iqm(np.array([]))


def test_iqm_rows_is_the_iqm_of_each_row() -> None:
    draws = np.array([[0.9, 0.2, 0.5]])
    assert iqm_rows(draws) == pytest.approx([(0.25 * 0.2 + 0.5 + 0.25 * 0.9) / 1.5], abs=1e-12)
    assert iqm_rows(np.array([[0.2, 0.4, 0.6, 0.8, 1.0], [1.0, 0.8, 0.6, 0.4, 0.2]])) == pytest.approx([0.6, 0.6])
    rows = np.random.default_rng(3).random((50, 7))
    assert iqm_rows(rows) == pytest.approx([iqm(row) for row in rows], abs=1e-12)
    assert mean_rows(rows) == pytest.approx(rows.mean(axis=1))


def test_probability_of_improvement_counts_pairs_and_ties_half() -> None:
    assert probability_of_improvement([1, 2], [0, 0]) == 1.0
    assert probability_of_improvement([1, 1], [1, 1]) == 0.5
    assert probability_of_improvement([0, 2], [1, 1]) == 0.5
    assert probability_of_improvement([0, 1, 2], [1]) == pytest.approx(0.5)  # 0 < 1, tie (1/2), 2 > 1: 1.5 / 3


def test_the_stratified_bootstrap_resamples_within_each_group() -> None:
    # five 0s and five 1s as two groups: every resample holds five of each, so the mean is always 0.5 ...
    assert stratified_bootstrap([np.zeros(5), np.ones(5)], mean_rows) == (0.5, 0.5)
    # ... while one pooled group resamples the mix too
    lo, hi = stratified_bootstrap([np.array([0.0, 1.0] * 5)], mean_rows)
    assert 0.1 < lo < 0.5 < hi < 0.9
    # two runs a, b: the resampled means are a (1/4), (a + b) / 2 (1/2), b (1/4), so the 2.5/97.5% points are a, b
    assert stratified_bootstrap([np.array([0.9, 0.95])], mean_rows) == pytest.approx((0.9, 0.95), abs=1e-12)
    assert stratified_bootstrap([np.full(5, 0.7), np.full(5, 0.9)]) == pytest.approx((0.8, 0.8))  # the IQM by default
    values = [np.array([0.82, 0.9, 0.91]), np.array([0.95, 0.97, 0.99])]
    assert stratified_bootstrap(values) == stratified_bootstrap([v.copy() for v in values])  # seeded
    assert stratified_bootstrap(values, seed=1) != stratified_bootstrap(values)


def test_the_intervals_of_a_difference_and_of_the_probability_of_improvement() -> None:
    diff, lo, hi = iqm_difference(np.full(3, 0.9), np.full(3, 0.5))
    assert (diff, lo, hi) == pytest.approx((0.4, 0.4, 0.4), abs=1e-12)  # constant seeds: no spread
    assert poi_interval([1.0, 1.0], [0.0, 0.0]) == (1.0, 1.0)
    # x = (0, 1) against y = 0.5: resampled x is (0, 0), mixed or (1, 1), P(x > y) 0, 1/2 or 1
    assert poi_interval([0.0, 1.0], [0.5]) == (0.0, 1.0)
    diff, lo, hi = iqm_difference([0.2, 0.5, 0.9], [0.1, 0.2, 0.3])
    assert diff == pytest.approx(iqm(np.array([0.2, 0.5, 0.9])) - 0.2) and lo < diff < hi
