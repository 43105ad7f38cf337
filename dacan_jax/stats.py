"""Statistics over seeds for the report: the IQM and its bootstrap intervals from ``rliable`` (Agarwal
et al. 2021, "Deep Reinforcement Learning at the Edge of the Statistical Precipice"), Student-t intervals
and the two tests that a claim of "better" comes with (Welch's t and a permutation test), from scipy.

With few seeds a percentile bootstrap cannot say what "95%" promises: over n seeds it resamples only
those n values, so its interval lies within their range, and for n = 3 it is the range itself (whose
coverage of the true mean is 1 - 2 (1/2)^3 = 75% for a symmetric distribution; 50% for n = 2). The
report marks every bootstrap over fewer than :data:`MIN_SEEDS_FOR_BOOTSTRAP` seeds and shows the
t-interval beside it.
"""

from __future__ import annotations

import warnings

import numpy as np

MIN_SEEDS_FOR_BOOTSTRAP = 5
BOOTSTRAP_REPS = 10_000


def iqm(scores) -> float:
    """Interquartile mean of a set of scores: rliable's ``aggregate_iqm``, which is scipy's
    ``trim_mean(scores, 0.25)``: int(0.25 n) scores are cut from each end (none for n < 4)."""
    from rliable import metrics

    return float(metrics.aggregate_iqm(np.asarray(scores, dtype=np.float64)))


def bootstrap_ci(scores, statistic: str = "mean", reps: int = BOOTSTRAP_REPS, seed: int = 0) -> tuple[float, float]:
    """95% percentile-bootstrap interval of the ``statistic`` (``mean`` or ``iqm``) over the runs' ``scores``,
    by rliable's stratified bootstrap (one task: a bootstrap over runs)."""
    from rliable import library, metrics

    scores = np.asarray(scores, dtype=np.float64).reshape(-1, 1)  # (runs, tasks)
    func = {"mean": metrics.aggregate_mean, "iqm": metrics.aggregate_iqm}[statistic]
    with warnings.catch_warnings():  # arch's notice that rliable's random_state= is deprecated
        warnings.simplefilter("ignore", FutureWarning)
        _, intervals = library.get_interval_estimates({"x": scores}, lambda s: np.array([func(s)]), reps=reps,
                                                      random_state=np.random.RandomState(seed))
    low, high = intervals["x"][:, 0]
    return float(low), float(high)


def t_interval(samples, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the 95% Student-t interval of the mean along ``axis``; the mean itself for one sample."""
    from scipy import stats

    samples = np.asarray(samples, dtype=np.float64)
    n = samples.shape[axis]
    mean = samples.mean(axis=axis)
    if n < 2:
        return mean, mean
    half = stats.t.ppf(0.975, n - 1) * samples.std(axis=axis, ddof=1) / np.sqrt(n)
    return mean - half, mean + half


def summary(scores) -> dict:
    """Mean, IQM and their intervals over the runs' ``scores``, and whether the bootstrap means what it says."""
    scores = np.asarray(scores, dtype=np.float64)
    low, high = t_interval(scores)
    return {"n": int(len(scores)), "mean": float(scores.mean()), "iqm": iqm(scores),
            "std": float(scores.std(ddof=1)) if len(scores) > 1 else 0.0,
            "mean_bootstrap95": bootstrap_ci(scores, "mean"), "iqm_bootstrap95": bootstrap_ci(scores, "iqm"),
            "mean_t95": (float(low), float(high)),
            "bootstrap_reliable": len(scores) >= MIN_SEEDS_FOR_BOOTSTRAP}


def compare(a, b) -> dict:
    """Whether the runs ``a`` score differently from the runs ``b``: the difference of the means, Welch's t-test
    (unequal variances) and a two-sided permutation test of the difference of means (exact: every split of
    the pooled scores, as there are few), both from scipy. NaN p-values where a side has fewer than 2 runs."""
    from scipy import stats

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    out = {"n_a": int(len(a)), "n_b": int(len(b)), "difference": float(a.mean() - b.mean()),
           "welch_t": float("nan"), "welch_p": float("nan"), "permutation_p": float("nan")}
    if len(a) < 2 or len(b) < 2:
        return out
    if np.ptp(np.concatenate([a, b])) == 0:  # every score the same: no difference to test
        out.update(welch_t=0.0, welch_p=1.0, permutation_p=1.0)
        return out
    with warnings.catch_warnings():  # scipy's precision notice for near-constant samples
        warnings.simplefilter("ignore", RuntimeWarning)
        if np.ptp(a) > 0 or np.ptp(b) > 0:  # Welch's t is undefined when neither side varies
            welch = stats.ttest_ind(a, b, equal_var=False)
            out.update(welch_t=float(welch.statistic), welch_p=float(welch.pvalue))
        permutation = stats.permutation_test((a, b), lambda x, y: np.mean(x) - np.mean(y),
                                             permutation_type="independent",
                                             alternative="two-sided", n_resamples=np.inf)
    out["permutation_p"] = float(permutation.pvalue)
    return out
