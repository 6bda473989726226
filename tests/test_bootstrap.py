"""Bootstrap intervals: the resampled figures are the scorer's, intervals are reproducible, and they
cover a known truth at their stated rate (one run per side, and several seeds per side)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from helpers.store import make_results, make_run
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy import stats

from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.bootstrap import (
    BLOCK_KEY,
    LEVEL_KEY,
    RESAMPLES_KEY,
    UNITS_KEY,
    RunErrors,
    accuracy_figures,
    bootstrap_figures,
    ci_keys,
    difference_samples,
    is_interval_key,
    percentile_interval,
    seed_spread,
    summarize_with_ci,
)
from scrbench.benchmark.scoring.metrics import summarize
from scrbench.benchmark.scoring.resampling import plan
from scrbench.benchmark.scoring.thresholds import get_thresholds
from scrbench.errors import ScrbenchError

NAMES = accuracy_figures()
# errors with ties, exact threshold values (strict <), failures as inf and NaN
ERROR_VALUES = st.one_of(st.sampled_from([0.0, 0.01, 0.02, 0.05, 0.1, 0.5, 5.0, math.inf, math.nan]),
                         st.floats(0.0, 10.0))
ANGLE_VALUES = st.one_of(st.sampled_from([0.0, 1.0, 2.0, 5.0, 10.0, math.inf, math.nan]), st.floats(0.0, 180.0))


@st.composite
def error_sets(draw, max_n: int = 40):
    n = draw(st.integers(1, max_n))
    t = draw(arrays(np.float64, n, elements=ERROR_VALUES))
    r = draw(arrays(np.float64, n, elements=ANGLE_VALUES))
    return t, r


@settings(max_examples=60, deadline=None)
@given(error_sets(), st.integers(0, 2**32 - 1))
def test_resampled_figures_are_the_scorers(errors, seed):
    """Each resample's figures equal summarize() of that resample, materialised: upper median,
    strict-< recalls, NaN and inf as failures, ties."""
    t, r = errors
    idx = np.random.default_rng(seed).integers(0, t.size, size=(7, t.size))
    got = RunErrors.of(t, r, get_thresholds()).figures(idx)
    for row, picked in zip(got, idx, strict=True):
        want = summarize(t[picked], r[picked])
        np.testing.assert_allclose(row, [want[name] for name in NAMES], rtol=1e-12, atol=0)


@settings(max_examples=25, deadline=None)
@given(error_sets(), error_sets(), st.integers(0, 2**32 - 1))
def test_bootstrap_is_deterministic_for_a_seed(a, b, seed):
    first = bootstrap_figures(*a, n_resamples=1000, seed=seed)[1]
    np.testing.assert_array_equal(first, bootstrap_figures(*a, n_resamples=1000, seed=seed)[1])
    n = min(a[0].size, b[0].size)
    base, new = [(a[0][:n], a[1][:n])], [(b[0][:n], b[1][:n])]
    d1 = difference_samples(base, new, n_resamples=1000, seed=seed)[1]
    np.testing.assert_array_equal(d1, difference_samples(base, new, n_resamples=1000, seed=seed)[1])
    assert not np.isnan(d1).any()


def test_another_seed_gives_other_draws():
    t, r = make_results(n=50, seed=1).errors()
    one = bootstrap_figures(t, r, n_resamples=1000, seed=1)[1]
    assert not np.array_equal(one, bootstrap_figures(t, r, n_resamples=1000, seed=2)[1])


def test_summary_intervals_are_flat_keys_around_the_figures():
    res = make_results(n=200, seed=3, t_noise_m=0.05, r_noise_deg=2.0, n_failed=10)
    summary = summarize_with_ci(*res.errors(), res.seconds, n_resamples=1000)
    plain = summarize(*res.errors(), res.seconds)
    assert {k: summary[k] for k in plain} == plain
    added = set(summary) - set(plain)
    assert added == {k for name in NAMES for k in ci_keys(name)} | {LEVEL_KEY, RESAMPLES_KEY, BLOCK_KEY, UNITS_KEY}
    assert all(is_interval_key(k) for k in added) and not any(is_interval_key(k) for k in plain)
    assert summary[LEVEL_KEY] == 0.95 and summary[RESAMPLES_KEY] == 1000
    for name in NAMES:
        lo, hi = (summary[k] for k in ci_keys(name))
        assert lo <= hi
        if name.endswith("_pct"):
            assert lo >= 0 and hi <= 100
        assert lo <= plain[name] <= hi
    assert summary["median_t_cm_ci_low"] < plain["median_t_cm"] < summary["median_t_cm_ci_high"]


def test_intervals_of_a_run_without_queries_are_nan_and_settings_are_checked():
    empty = summarize_with_ci(np.zeros(0), np.zeros(0), n_resamples=1000)
    assert math.isnan(empty["median_t_cm_ci_low"]) and math.isnan(empty["recall_5cm_5deg_pct_ci_high"])
    t, r = make_results(n=20).errors()
    with pytest.raises(ScrbenchError, match="at least 1000"):
        summarize_with_ci(t, r, n_resamples=10)
    with pytest.raises(ScrbenchError, match="between 0 and 1"):
        summarize_with_ci(t, r, level=1.0)
    with pytest.raises(ScrbenchError, match="same queries"):
        difference_samples([(t, r)], [(t[:5], r[:5])])


def test_mostly_failed_runs_have_infinite_median_bounds():
    t = np.r_[np.full(30, np.inf), np.linspace(0.01, 0.1, 10)]
    summary = summarize_with_ci(t, t, n_resamples=1000)
    assert summary["median_t_cm"] == math.inf and summary["median_t_cm_ci_high"] == math.inf


def test_median_interval_matches_the_exact_bootstrap_distribution():
    """For one run the bootstrap distribution of the upper median is known exactly: it is at most the
    j-th smallest value when at least n//2 + 1 of the n draws fall among the j smallest."""
    n = 101
    t = np.sort(np.random.default_rng(4).exponential(size=n))
    # single frames (block length 1): the sorted errors in frame order would otherwise read as one
    # strongly autocorrelated sequence and be drawn in blocks
    samples = bootstrap_figures(t, np.zeros(n), n_resamples=20000, seed=5, resampling=plan(None, n))[1][:, 0] / 100.0
    lo, hi = percentile_interval(samples[:, None], 0.9)
    cdf = stats.binom.sf(n // 2, n, np.arange(1, n + 1) / n)  # P(median* <= t[j])
    want_lo, want_hi = int(np.argmax(cdf >= 0.05)), int(np.argmax(cdf >= 0.95))
    assert abs(int(np.searchsorted(t, lo[0])) - want_lo) <= 1
    assert abs(int(np.searchsorted(t, hi[0])) - want_hi) <= 1


def _correlated_runs(rng, n, mu, shared, n_seeds=1, seed_sd=0.0, sd=0.8, rho=0.7):
    """Log-normal translation errors: median exp(mu) x seed offset; runs on one scene correlate
    through ``shared`` (the per-query difficulty). Rotation errors are tiny (0.1 deg)."""
    runs = []
    for _ in range(n_seeds):
        z = rho * shared + math.sqrt(1 - rho**2) * rng.normal(size=n)
        runs.append((np.exp(mu + seed_sd * rng.normal() + sd * z), np.full(n, 0.1)))
    return runs


def _coverage(n_seeds, seed_sd, reps, n):
    """Share of ``reps`` intervals of NEW - BASE (NEW's median 1.2x BASE's) that hold the truth, for
    the median (cm) and the 5 cm recall (points)."""
    mu_b, mu_n, sd = math.log(0.05), math.log(0.05 * 1.2), 0.8
    gain = math.exp(seed_sd**2 / 2)  # mean over seeds of a log-normal offset of the median
    truth_median = 100 * (math.exp(mu_n) - math.exp(mu_b)) * gain
    offsets = np.random.default_rng(9).normal(size=100_000) * seed_sd
    recall = [100 * float(np.mean(stats.norm.cdf((math.log(0.05) - mu - offsets) / sd))) for mu in (mu_b, mu_n)]
    truth_recall = recall[1] - recall[0]
    i_med, i_rec = NAMES.index("median_t_cm"), NAMES.index("recall_5cm_5deg_pct")
    hits = np.zeros(2)
    for rep in range(reps):
        rng = np.random.default_rng([rep, 77])
        shared = rng.normal(size=n)
        base = _correlated_runs(rng, n, mu_b, shared, n_seeds, seed_sd)
        new = _correlated_runs(rng, n, mu_n, shared, n_seeds, seed_sd)
        lo, hi = percentile_interval(difference_samples(base, new, n_resamples=1000, seed=rep)[1])
        hits += [lo[i_med] <= truth_median <= hi[i_med], lo[i_rec] <= truth_recall <= hi[i_rec]]
    return hits


def test_paired_interval_covers_the_true_difference_at_its_level():
    """200 repetitions, one run per side: coverage inside the 99.9 % binomial band around 0.95."""
    reps = 200
    low, high = stats.binom.interval(0.999, reps, 0.95)
    hits = _coverage(n_seeds=1, seed_sd=0.0, reps=reps, n=300)
    assert all(low <= h <= high for h in hits), hits


def test_interval_over_seeds_covers_the_method_not_only_the_runs():
    """Three seeds per side whose error scales differ (the truth is the method's mean over seeds, not
    these six runs): the interval still covers it at about its level, not below the binomial band
    (resampling three seeds without the small-sample widening stays near 0.9)."""
    reps = 120
    low, _ = stats.binom.interval(0.999, reps, 0.95)
    hits = _coverage(n_seeds=3, seed_sd=0.2, reps=reps, n=120)
    assert all(h >= low for h in hits), hits


def test_seed_spread(tmp_path):
    path = tmp_path / "s.sqlite"
    with ResultStore(path) as store:
        for seed in range(3):
            res = make_results(n=40, seed=seed)
            store.record(make_run(seed=seed), res, summarize_with_ci(*res.errors(), res.seconds, n_resamples=1000))
        res = make_results(n=40, seed=7)
        store.record(make_run(method="egfs", seed=4), res,
                     summarize_with_ci(*res.errors(), res.seconds, n_resamples=1000))
        runs = store.latest_runs()
    spread = seed_spread(runs)
    ace = spread[(spread["method"] == "ace") & (spread["figure"] == "median_t_cm")].iloc[0]
    values = runs.loc[runs["method"] == "ace"].sort_values("seed")["median_t_cm"].to_numpy()
    assert ace["n_seeds"] == 3 and ace["seeds"] == (0, 1, 2) and ace["values"] == tuple(values)
    assert ace["mean"] == pytest.approx(values.mean()) and ace["std"] == pytest.approx(values.std(ddof=1))
    assert math.isnan(ace["ci_low"])
    egfs = spread[(spread["method"] == "egfs") & (spread["figure"] == "recall_5cm_5deg_pct")].iloc[0]
    assert egfs["n_seeds"] == 1 and math.isnan(egfs["std"])
    one = runs.loc[runs["method"] == "egfs"].iloc[0]
    assert (egfs["ci_low"], egfs["ci_high"]) == (one["recall_5cm_5deg_pct_ci_low"], one["recall_5cm_5deg_pct_ci_high"])
    assert set(spread["figure"]) == set(NAMES)
    with pytest.raises(ScrbenchError, match="unknown figure"):
        seed_spread(runs, ["nope"])
    assert seed_spread(pd.DataFrame(columns=runs.columns)).empty


def test_intervals_never_leave_what_a_difference_can_be():
    """Three seeds whose recalls differ a lot (0, 50 and 100 % within 5 m / 10 deg), on both sides:
    the seed part, widened for three seeds at 99 %, would reach past +-100 points; the interval of a
    difference of shares stays within [-100, 100]."""
    rng = np.random.default_rng(0)
    n = 20
    sides = []
    for _ in range(2):
        runs = []
        for share in (0.0, 0.5, 1.0):
            good = rng.random(n) < share
            t = np.where(good, rng.uniform(0.01, 1.0, n), rng.uniform(20.0, 40.0, n))
            runs.append((t, np.where(good, 1.0, 30.0)))
        sides.append(runs)
    names, samples = difference_samples(sides[0], sides[1], level=0.99, n_resamples=2000, seed=1)
    low, high = percentile_interval(samples, 0.99)
    for name, lo, hi in zip(names, low, high, strict=True):
        if name.endswith("_pct"):
            assert -100.0 <= lo <= hi <= 100.0, (name, lo, hi)
    assert high[names.index("recall_5m_10deg_pct")] - low[names.index("recall_5m_10deg_pct")] > 20  # still wide
