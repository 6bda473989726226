"""The resampling units of the bootstrap (docs/scoring.md, "Intervals on video"): sequences from
frame names, the Politis-White block length, whole-sequence draws scored as the scorer would, too few
blocks, a non-finite resample that keeps the seed spread, Welch's interval, and what would settle it."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from scrbench.benchmark.scoring.bootstrap import (
    RunErrors,
    difference,
    percentile_interval,
    query_difference,
    settle,
    welch_interval,
)
from scrbench.benchmark.scoring.metrics import summarize
from scrbench.benchmark.scoring.resampling import MIN_BLOCKS, plan, politis_white_block
from scrbench.benchmark.scoring.thresholds import get_thresholds
from scrbench.datasets.sequences import frame_sequences, query_walk_counts


@pytest.mark.parametrize(("ids", "n_sequences", "known", "source"), [
    (["seq-03-frame-000001", "seq-01-frame-000000", "seq-03-frame-000000"], 2, True, "7-Scenes"),
    (["seq1_frame00001", "seq10_frame00002", "seq2_frame00001"], 3, True, "Cambridge"),
    ([f"frame_{i:06d}" for i in range(40, 45)], 2, True, "walk"),
    (["frame-000000", "frame-000001"], 1, True, "12-Scenes"),
    (["000002", "000006"], 1, True, "KITTI"),
    (["image-000001", "image-000007"], 1, True, "Indoor6"),
    (["q0001", "other"], 1, False, "no sequence in the frame names"),
])
def test_sequences_come_from_the_frame_names(ids, n_sequences, known, source):
    seqs = frame_sequences(ids)
    assert seqs.n_sequences == n_sequences and seqs.known is known and source in seqs.source
    # every frame once, each sequence in frame order
    runs = seqs.runs()
    assert sorted(np.concatenate(runs).tolist()) == list(range(len(ids)))
    for run in runs:
        assert list(seqs.position[run]) == sorted(seqs.position[run])


def test_generated_queries_split_as_the_trajectory_places_them():
    first, second = query_walk_counts(5)
    seqs = frame_sequences([f"frame_{i:06d}" for i in range(40, 45)])
    assert (first, second) == (3, 2) and list(seqs.labels) == [0, 0, 0, 1, 1]


def _ar1(rng, n, rho):
    x = np.empty(n)
    x[0] = rng.normal()
    for i in range(1, n):
        x[i] = rho * x[i - 1] + rng.normal() * math.sqrt(1 - rho**2)
    return x


def test_politis_white_block_length_grows_with_the_autocorrelation():
    """Near the theory's optimum for AR(1) (22 frames at rho 0.7, n 1000), and 1 without
    autocorrelation or variance."""
    rng = np.random.default_rng(0)
    assert politis_white_block([rng.normal(size=1000)]) < 3
    lengths = [politis_white_block([_ar1(rng, 1000, 0.7)]) for _ in range(9)]
    assert 12 <= float(np.median(lengths)) <= 35
    assert politis_white_block([np.zeros(100)]) == 1.0


def test_block_draws_keep_each_sequence_and_stay_within_it():
    """A block resample of two sequences keeps each sequence's frame count and draws each frame from
    its own sequence, as runs of consecutive frames."""
    ids = [f"seq-0{s}-frame-{i:06d}" for s in (1, 2) for i in range(50)]
    rng = np.random.default_rng(1)
    how = plan(ids, 100, np.concatenate([_ar1(rng, 50, 0.9), _ar1(rng, 50, 0.9)]))
    assert how.unit == "blocks" and how.block > 1
    counts = how.counts(np.random.default_rng(2), 7)
    assert counts.shape == (101, 7) and (counts[-1] == 0).all()
    assert (counts[:50].sum(axis=0) == 50).all() and (counts[50:100].sum(axis=0) == 50).all()


def test_whole_sequences_are_scored_as_the_scorer_scores_what_was_drawn():
    """Resamples of whole sequences (unequal lengths, so query counts vary): each resample's figures
    equal summarize() of the drawn queries materialised."""
    lengths = [3, 5, 2, 7, 4, 6, 3, 5, 2, 8, 4]
    ids = [f"seq{s + 1}_frame{i:05d}" for s, n in enumerate(lengths) for i in range(n)]
    rng = np.random.default_rng(3)
    t = rng.exponential(0.2, len(ids))
    t[rng.random(len(ids)) < 0.1] = np.inf
    r = rng.exponential(3.0, len(ids))
    how = plan(ids, len(ids))
    assert how.unit == "sequences" and how.varies and how.n_units == len(lengths)
    counts = how.counts(np.random.default_rng(4), 6)
    totals = counts[:-1].sum(axis=0)
    got = RunErrors.of(t, r, get_thresholds()).figures_of_counts(counts, totals=totals)
    names = ["median_t_cm", "median_r_deg", "localized_pct", *(th.column for th in get_thresholds())]
    for row, column in zip(got, counts[:-1].T, strict=True):
        picked = np.repeat(np.arange(len(ids)), column)
        want = summarize(t[picked], r[picked])
        np.testing.assert_allclose(row, [want[n] for n in names], rtol=1e-12)


def test_too_few_blocks_is_said():
    """13 KITTI-like queries in strongly correlated blocks: fewer than 10 blocks, too few."""
    rng = np.random.default_rng(5)
    how = plan([f"{i:06d}" for i in range(13)], 13, np.arange(13.0) + rng.normal(size=13) * 0.01)
    assert how.block > 1 and how.n_units < MIN_BLOCKS and how.too_few and "too few blocks" in how.describe()


def _frame(t, r, ids):
    return pd.DataFrame({"frame_id": ids, "t_err_m": t, "r_err_deg": r})


def test_one_infinite_resample_keeps_the_seed_spread():
    """The issue's case: five seeds whose medians differ widely, one of them near the failure line,
    so that some resamples of its median are infinite. The seed spread is estimated from the finite
    values (the interval stays wide) and the basis says what was left out."""
    n = 41
    ids = [f"frame-{i:06d}" for i in range(n)]
    rng = np.random.default_rng(6)
    new = []
    for k, scale in enumerate((0.1, 0.3, 0.05, 0.4, 0.2)):
        t = rng.exponential(scale, n)
        if k == 4:
            t[: n // 2] = np.inf  # 20 of 41 failed: the median is finite, many resamples are not
        new.append(_frame(t, t * 10, ids))
    base = [_frame(np.full(n, 0.2), np.full(n, 2.0), ids)]
    with_inf = query_difference(base, new, n_resamples=2000, seed=[1], figures=["median_t_cm"])
    finite_new = [new[i] for i in range(4)]
    finite = query_difference(base, finite_new, n_resamples=2000, seed=[1], figures=["median_t_cm"])
    assert "non-finite left out" in with_inf.basis
    lo, _ = with_inf.interval("median_t_cm")
    flo, fhi = finite.interval("median_t_cm")
    # the spread of the four finite seeds is not lost: the interval is at least as wide below
    assert lo <= flo + 1e-9 and (fhi - flo) > 10


def test_welch_interval_matches_the_textbook():
    base, new = [10.0, 12.0, 11.0], [14.0, 15.0, 17.0, 16.0]
    d, lo, hi, df = welch_interval(base, new, 0.95)
    from scipy import stats

    res = stats.ttest_ind(new, base, equal_var=False)
    ci = res.confidence_interval(0.95)
    assert d == pytest.approx(np.mean(new) - np.mean(base))
    assert lo == pytest.approx(ci.low, rel=2e-3) and hi == pytest.approx(ci.high, rel=2e-3)
    assert df == math.floor(res.df)
    assert welch_interval([4.0], [4.5]) == (0.5, 0.5, 0.5, None)  # a size: no width


def test_settle_scales_only_the_seed_part():
    # the seed part is most of the width: more seeds settle it
    assert settle(2.0, 1.0, query_sd=0.2, seed_sd=1.0, n_seeds=3, n_queries=100).seeds is not None
    # the query part alone reaches the line: seeds cannot, queries can
    s = settle(2.0, 1.0, query_sd=1.0, seed_sd=0.1, n_seeds=3, n_queries=100)
    assert s.seeds is None and s.queries is not None and s.queries > 100
    # one seed: never seeds
    s = settle(2.0, 1.0, query_sd=1.0, seed_sd=0.0, n_seeds=1, n_queries=13)
    assert s.seeds is None and s.queries is not None and "queries" in s.text()


def test_paired_seeds_give_exactly_zero_for_identical_runs():
    ids = [f"seq-01-frame-{i:06d}" for i in range(60)]
    rng = np.random.default_rng(7)
    runs = [(rng.exponential(scale, 60), rng.exponential(10 * scale, 60)) for scale in (0.05, 0.2, 0.6)]
    paired = difference(runs, runs, frame_ids=ids, pair_seeds=True, n_resamples=1000)
    assert (paired.samples == 0).all() and paired.seeds_paired
    unpaired = difference(runs, runs, frame_ids=ids, n_resamples=1000)
    lo, hi = percentile_interval(unpaired.samples[:, :1], 0.95)
    assert hi[0] - lo[0] > 0  # the former seeds resampled independently: a wide interval around 0
