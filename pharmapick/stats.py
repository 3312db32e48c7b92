"""The statistics the evaluations and reports share: the Wilson interval of a success count, the interquartile mean
(IQM) over seeds, bootstrap intervals over seeds and the probability of improvement.

Two bootstraps, each seeded so a report gives the same numbers on every run: :func:`bootstrap_ci` (one sample,
``scipy.stats.bootstrap``'s percentile interval; the sweep comparison's) and :func:`stratified_bootstrap` (groups
resampled within themselves, rliable's protocol after Agarwal et al. 2021; the benchmark's), both with
:data:`RESAMPLES` resamples. ``scipy.stats`` is imported inside the functions that use it: it takes ~0.7 s to
import and training needs it rarely.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = [
    "RESAMPLES",
    "bootstrap_ci",
    "iqm",
    "iqm_difference",
    "iqm_rows",
    "mean_rows",
    "poi_interval",
    "probability_of_improvement",
    "stratified_bootstrap",
    "wilson_interval",
]

RESAMPLES = 2000
"""Bootstrap resamples of every interval over seeds."""


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (``z`` = 1.96: 95%); (0, 1) when there were no trials."""
    if n == 0:
        return 0.0, 1.0  # binomtest needs n >= 1; no trials say nothing about the rate
    from scipy.stats import binomtest, norm

    ci = binomtest(successes, n).proportion_ci(confidence_level=1 - 2 * norm.sf(z), method="wilson")
    return float(ci.low), float(ci.high)


def _quartile_weights(n: int) -> np.ndarray:
    """Each of n sorted values' share of the middle 50% of their empirical distribution (value i holds the quantile
    range [i / n, (i + 1) / n])."""
    edges = np.arange(n + 1) / n
    return np.clip(np.minimum(edges[1:], 0.75) - np.maximum(edges[:-1], 0.25), 0.0, None)


def iqm(values: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% of the empirical distribution, the runs at the quartiles
    weighted by the fraction of their 1/n mass inside (n = 3: (a/4 + b + c/4) / 1.5; n = 4k: ``trim_mean(x, 0.25)``).

    ``scipy.stats.trim_mean`` trims whole runs only, so below 4 runs it trims nothing and returns the mean.
    """
    x = np.sort(np.asarray(values, dtype=float))
    if x.size == 0:
        raise ValueError("iqm of an empty sample")
    return float(np.average(x, weights=_quartile_weights(x.size)))


def iqm_rows(draws: np.ndarray) -> np.ndarray:
    """:func:`iqm` of each row of ``draws`` at once (the same quantile weights)."""
    draws = np.sort(np.asarray(draws, dtype=float), axis=-1)
    weights = _quartile_weights(draws.shape[-1])
    return draws @ weights / weights.sum()


def mean_rows(draws: np.ndarray) -> np.ndarray:
    """The mean of each row of ``draws``."""
    return np.asarray(draws, dtype=float).mean(axis=-1)


def bootstrap_ci(values: np.ndarray, statistic: Callable = np.mean) -> tuple[float, float]:
    """95% percentile-bootstrap interval of `statistic` over seeds (degenerate for fewer than 2 values)."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2 or np.all(values == values[0]):
        return float(values.mean()), float(values.mean())
    from scipy.stats import bootstrap

    res = bootstrap(
        (values,),
        statistic,
        confidence_level=0.95,
        n_resamples=RESAMPLES,
        method="percentile",
        rng=np.random.default_rng(0),
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def _resample(groups: list[np.ndarray], rng: np.random.Generator) -> np.ndarray:
    """RESAMPLES rows, each the concatenation of every group resampled with replacement within itself."""
    return np.concatenate([g[rng.integers(0, g.size, (RESAMPLES, g.size))] for g in groups], axis=1)


def stratified_bootstrap(
    groups: list[np.ndarray], statistic: Callable[[np.ndarray], np.ndarray] = iqm_rows, seed: int = 0
) -> tuple[float, float]:
    """95% percentile interval of ``statistic`` (row-wise: :func:`iqm_rows`, :func:`mean_rows`) over resamples that
    draw each group's values (a tier's seeds) with replacement within the group (rliable's stratified bootstrap)."""
    groups = [np.asarray(g, dtype=float) for g in groups]
    lo, hi = np.percentile(statistic(_resample(groups, np.random.default_rng(seed))), [2.5, 97.5])
    return float(lo), float(hi)


def _poi_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return ((x[:, :, None] > y[:, None, :]) + 0.5 * (x[:, :, None] == y[:, None, :])).mean(axis=(1, 2))


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) over all pairs of one run of each (ties count half): the Mann-Whitney U statistic / (n m)."""
    return float(_poi_rows(np.asarray(x, float)[None], np.asarray(y, float)[None])[0])


def poi_interval(x: np.ndarray, y: np.ndarray, seed: int = 0) -> tuple[float, float]:
    """Stratified-bootstrap 95% interval of :func:`probability_of_improvement` (x's and y's seeds resampled apart)."""
    rng = np.random.default_rng(seed)
    xs, ys = _resample([np.asarray(x, float)], rng), _resample([np.asarray(y, float)], rng)
    lo, hi = np.percentile(_poi_rows(xs, ys), [2.5, 97.5])
    return float(lo), float(hi)


def iqm_difference(x: np.ndarray, y: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    """IQM(x) - IQM(y) with its stratified-bootstrap 95% interval (x's and y's seeds resampled apart)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    rng = np.random.default_rng(seed)
    lo, hi = np.percentile(iqm_rows(_resample([x], rng)) - iqm_rows(_resample([y], rng)), [2.5, 97.5])
    return iqm(x) - iqm(y), float(lo), float(hi)
