"""Uncertainty of the scorer's figures: percentile bootstrap intervals over queries (and seeds).

Why: a median over a few hundred queries moves by more than any fixed tolerance between two equally
good runs, so a figure without its spread cannot tell noise from change (docs/compare.md).

Every resampled figure uses the scorer's own definitions (``metrics``): the upper median
``sorted(x)[n // 2]``, strict-``<`` recalls, failed queries as ``+inf`` errors. Resampling is
vectorised: each block draws a ``(resamples, queries)`` index matrix and evaluates all resamples of
the block at once (a block holds about a million entries); there is no Python loop per resample.
Medians partition small integer ranks instead of floats, and the recall flags travel packed into
bytes: both several times faster than the plain gather.

Four uses:

- ``summarize_with_ci``: ``summarize`` plus flat interval keys (``median_t_cm_ci_low``,
  ``median_t_cm_ci_high``, ``recall_5cm_5deg_pct_ci_low``, ..., ``ci_level``, ``ci_resamples``), so
  the store's key-value summaries hold them unchanged;
- ``difference_samples``: the bootstrap distribution of NEW - BASE for every figure, resampling
  queries jointly for both sides when they ran on the same queries (the pairing removes the part of
  the spread that comes from which queries happen to be hard) and seeds on each side;
- ``query_difference``: that distribution between two sets of stored runs (their per-query tables), paired
  when every run holds the same frames, with the sentence that says how it was made; the one both
  ``compare`` (a method across two runs) and ``claims`` (two methods within one suite) decide with, so
  their intervals mean the same thing. ``seeds_to_clear`` says how many seeds would settle one;
- ``seed_spread``: mean, standard deviation and per-seed values of each figure over seeds.
"""

from __future__ import annotations

import json
import math
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np
import pandas as pd

from scrbench.benchmark.scoring.metrics import summarize
from scrbench.benchmark.scoring.resampling import Resampling, plan, rank_series
from scrbench.benchmark.scoring.thresholds import Threshold, get_thresholds
from scrbench.errors import ScrbenchError

DEFAULT_LEVEL = 0.95
DEFAULT_RESAMPLES = 2000
DEFAULT_SEED = 0
MIN_RESAMPLES = 1000
#: Resamples x queries evaluated at once: large enough to vectorise, small enough to stay in cache.
_BLOCK_ENTRIES = 1 << 20

#: Flat summary keys of the interval settings.
LEVEL_KEY = "ci_level"
RESAMPLES_KEY = "ci_resamples"
#: The block length a run's intervals were drawn with (0: whole sequences), and the units in all.
BLOCK_KEY = "ci_block"
UNITS_KEY = "ci_units"
_LOW, _HIGH = "_ci_low", "_ci_high"
_STREAM = 0x5C2B0075

SeedLike = int | Sequence[int] | None


def ci_keys(figure: str) -> tuple[str, str]:
    """The summary keys of a figure's interval: (``{figure}_ci_low``, ``{figure}_ci_high``)."""
    return figure + _LOW, figure + _HIGH


def is_interval_key(key: str) -> bool:
    """True for the keys ``summarize_with_ci`` adds (they describe a figure; they are not figures)."""
    return key.endswith((_LOW, _HIGH)) or key in (LEVEL_KEY, RESAMPLES_KEY, BLOCK_KEY, UNITS_KEY)


def _resolve_thresholds(thresholds: Iterable[Threshold | str] | None) -> list[Threshold]:
    if thresholds is None:
        return get_thresholds()
    items = list(thresholds)
    lookup = {th.name: th for th in get_thresholds([x for x in items if isinstance(x, str)])}
    return [lookup[x] if isinstance(x, str) else x for x in items]


def accuracy_figures(thresholds: Iterable[Threshold | str] | None = None) -> list[str]:
    """The figures the bootstrap resamples, in order: medians, localized share, then each recall."""
    return ["median_t_cm", "median_r_deg", "localized_pct", *(th.column for th in _resolve_thresholds(thresholds))]


def _check_settings(level: float, n_resamples: int) -> None:
    if not (0.0 < level < 1.0):
        raise ScrbenchError(f"confidence level must lie strictly between 0 and 1, got {level}")
    if int(n_resamples) < MIN_RESAMPLES:
        raise ScrbenchError(f"at least {MIN_RESAMPLES} bootstrap resamples are needed, got {n_resamples}")


def _rank_order(x: np.ndarray, chunk: int) -> tuple[np.ndarray, np.ndarray]:
    """(sorted values, the queries in rank order): rank ``p`` is query ``order[p]``. The order is
    padded to a whole number of ``chunk``s with the index of the counts' zero column (``n``), so a
    gather in rank order reshapes into chunks without a copy."""
    order = np.argsort(x, kind="stable")
    padded = np.full(-(-x.size // chunk) * chunk, x.size, dtype=np.intp)
    padded[: x.size] = order
    return x[order], padded


def _chunk(n: int) -> int:
    """Ranks summed at once by the order statistic: about sqrt(n), so the coarse and the fine pass
    cost about the same."""
    return max(8, math.isqrt(max(n, 1)))


def draw_counts(idx: np.ndarray, n: int) -> np.ndarray:
    """``(n + 1, resamples)``: how often each of ``n`` queries is drawn in each resample (row) of
    ``idx`` (rows of query indices), and a last row of zeros (what ``_rank_order``'s padding
    gathers). A resample's figures depend on these counts alone, so one count matrix serves every
    run of a paired bootstrap. Queries are rows so that a gather in rank order copies whole rows."""
    rows = idx.shape[0]
    flat = idx.astype(np.int64) * rows + np.arange(rows, dtype=np.int64)[:, None]
    counts = np.bincount(flat.ravel(), minlength=rows * (n + 1)).reshape(n + 1, rows)
    return counts.astype(np.int32 if n > np.iinfo(np.int16).max else np.int16)


def _kth_rank(counts: np.ndarray, order: np.ndarray, k: int | np.ndarray, chunk: int) -> np.ndarray:
    """Per resample (column of ``counts``), the rank of its k-th smallest drawn value (0-based): the
    first rank at which the drawn counts, summed in rank order, exceed ``k``. Found in two passes
    (the chunk where the running sum crosses ``k``, then the rank inside it): the same order
    statistic as a partition of the drawn ranks, without materialising or partitioning the draws.
    ``k`` is one rank for all resamples, or one per resample (resamples of whole sequences, whose
    query counts differ)."""
    resamples = counts.shape[1]
    k = np.asarray(k)
    in_order = counts[order].reshape(-1, chunk, resamples)  # (chunks, chunk, resamples), in rank order
    totals = np.cumsum(in_order.sum(axis=1, dtype=np.int32), axis=0)
    j = np.argmax(totals > k, axis=0)  # per resample, the chunk holding the k-th smallest
    col = np.arange(resamples)
    before = np.where(j > 0, totals[j - 1, col], 0)
    inside = np.cumsum(in_order[j, :, col], axis=1, dtype=np.int32) + before[:, None]  # (resamples, chunk)
    return j * chunk + np.argmax(inside > (k[:, None] if k.ndim else k), axis=1)


@dataclass(frozen=True)
class RunErrors:
    """Per-query errors of one run, prepared for resampling (NaN counts as a failure, +inf).

    A resample is evaluated from its draw counts (``draw_counts``): the upper medians are order
    statistics found by summing the counts in rank order (``order_t``, ``order_r``), and the
    localized share and each recall are the sums of the counts of the queries flagged (``flagged``:
    per flag, localized then each threshold, the indices of the queries it holds for). Both are exact
    (integer counts) and several times faster than gathering and partitioning each resample's errors."""

    sorted_t: np.ndarray
    order_t: np.ndarray
    sorted_r: np.ndarray
    order_r: np.ndarray
    flagged: tuple[np.ndarray, ...]
    chunk: int

    @classmethod
    def of(cls, t_err_m: np.ndarray, r_err_deg: np.ndarray, thresholds: Sequence[Threshold]) -> RunErrors:
        t = np.asarray(t_err_m, dtype=np.float64).ravel()
        r = np.asarray(r_err_deg, dtype=np.float64).ravel()
        if t.shape != r.shape:
            raise ScrbenchError(f"{t.size} translation errors but {r.size} rotation errors")
        t = np.where(np.isnan(t), np.inf, t)
        r = np.where(np.isnan(r), np.inf, r)
        flags = [np.isfinite(t) & np.isfinite(r)] + [(t < th.t_m) & (r < th.r_deg) for th in thresholds]
        chunk = _chunk(t.size)
        return cls(*_rank_order(t, chunk), *_rank_order(r, chunk), tuple(np.flatnonzero(f) for f in flags), chunk)

    def __len__(self) -> int:
        return self.sorted_t.size

    @property
    def n_figures(self) -> int:
        return 2 + len(self.flagged)

    def figures(self, idx: np.ndarray, columns: Sequence[int] | None = None) -> np.ndarray:
        """``(resamples, figures)`` of the resamples ``idx`` (rows of query indices), in
        ``accuracy_figures`` order (``columns``: only those), by the scorer's definitions."""
        return self.figures_of_counts(draw_counts(idx, len(self)), columns)

    def figures_of_counts(self, counts: np.ndarray, columns: Sequence[int] | None = None,
                          totals: np.ndarray | None = None) -> np.ndarray:
        """``figures`` of resamples given by their draw counts (``draw_counts``). ``totals``: each
        resample's query count where it is not this run's (whole sequences drawn, ``resampling``)."""
        n = len(self) if totals is None else np.maximum(totals, 1)
        wanted = list(range(self.n_figures)) if columns is None else list(columns)
        out = np.empty((counts.shape[1], len(wanted)))
        for i, column in enumerate(wanted):
            # upper median of each resample: its (n // 2)-th smallest value, as metrics.upper_median
            if column == 0:
                out[:, i] = 100.0 * self.sorted_t[_kth_rank(counts, self.order_t, n // 2, self.chunk)]
            elif column == 1:
                out[:, i] = self.sorted_r[_kth_rank(counts, self.order_r, n // 2, self.chunk)]
            else:
                # localized share and recalls: the resampled queries within (strict <), as a percentage
                out[:, i] = counts[self.flagged[column - 2]].sum(axis=0, dtype=np.int64)
                out[:, i] *= 100.0 / n
        return out


def _index_dtype(n: int) -> type:
    return np.int16 if n <= np.iinfo(np.int16).max else np.int32


def _rng(seed: SeedLike) -> np.random.Generator:
    """The bootstrap's random stream: ``seed`` mixed with a constant of this module, so that a
    bootstrap seeded 0 never replays the draws of data that were generated with seed 0."""
    if seed is None:
        return np.random.default_rng()
    tail = [int(seed)] if isinstance(seed, (int, np.integer)) else [int(s) for s in seed]
    return np.random.default_rng([_STREAM, *tail])


def _blocks(n_resamples: int, n_queries: int) -> Iterable[int]:
    rows = max(1, _BLOCK_ENTRIES // max(n_queries, 1))
    done = 0
    while done < n_resamples:
        size = min(rows, n_resamples - done)
        yield size
        done += size


def _resample(rng: np.random.Generator, n: int, size: int) -> np.ndarray:
    """A ``(size, n)`` matrix of indices drawn with replacement: one resample per row."""
    return rng.integers(0, n, size=(size, n), dtype=_index_dtype(n))


def _multiplicities(rng: np.random.Generator, n: int, size: int) -> np.ndarray:
    """``(size, n)``: how often each of ``n`` items is drawn in each of ``size`` resamples."""
    idx = rng.integers(0, n, size=(size, n)) + (np.arange(size) * n)[:, None]  # row b: bins b*n .. b*n+n-1
    return np.bincount(idx.ravel(), minlength=size * n).reshape(size, n).astype(np.float64)


def percentile_interval(samples: np.ndarray, level: float = DEFAULT_LEVEL) -> tuple[np.ndarray, np.ndarray]:
    """Percentile interval along axis 0: order statistics without interpolation, so infinite samples
    (a median of mostly failed queries) stay exact instead of turning into NaN."""
    s = np.sort(np.asarray(samples, dtype=np.float64), axis=0)
    b = s.shape[0]
    alpha = 1.0 - level
    # the (alpha/2)-th and (1 - alpha/2)-th order statistics; the 1e-9 keeps 0.975 * 2000 at 1950
    lo = min(max(math.floor(alpha / 2 * b + 1e-9), 0), b - 1)
    hi = min(max(math.ceil((1 - alpha / 2) * b - 1e-9) - 1, 0), b - 1)
    return s[lo], s[hi]


def bootstrap_figures(t_err_m: np.ndarray, r_err_deg: np.ndarray,
                      thresholds: Iterable[Threshold | str] | None = None, *, n_resamples: int = DEFAULT_RESAMPLES,
                      seed: SeedLike = DEFAULT_SEED, frame_ids: Sequence[str] | None = None,
                      resampling: Resampling | None = None) -> tuple[list[str], np.ndarray]:
    """(figure names, ``(n_resamples, figures)`` bootstrap samples) of one run's queries, resampled
    as ``resampling`` says (default: ``run_resampling`` of these errors and ``frame_ids``)."""
    chosen = _resolve_thresholds(thresholds)
    run = RunErrors.of(t_err_m, r_err_deg, chosen)
    names = accuracy_figures(chosen)
    n = len(run)
    if n == 0:
        return names, np.full((int(n_resamples), len(names)), np.nan)
    how = resampling or run_resampling(t_err_m, r_err_deg, frame_ids)
    rng = _rng(seed)
    parts = []
    for size in _blocks(int(n_resamples), n):
        counts = how.counts(rng, size)
        parts.append(run.figures_of_counts(counts, totals=_totals(how, counts)))
    return names, np.concatenate(parts)


def run_resampling(t_err_m: np.ndarray, r_err_deg: np.ndarray, frame_ids: Sequence[str] | None = None) -> Resampling:
    """How one run's queries are resampled (``resampling.plan``): by the sequences its frame names
    give (None: one sequence in table order), the block length chosen on its error ranks."""
    t = np.asarray(t_err_m, dtype=np.float64).ravel()
    r = np.asarray(r_err_deg, dtype=np.float64).ravel()
    return plan(frame_ids, t.size, rank_series(t, r))


def _totals(how: Resampling, counts: np.ndarray) -> np.ndarray | None:
    """Each resample's query count where it varies (whole sequences), else None (every resample has
    the run's)."""
    return counts[:-1].sum(axis=0, dtype=np.int64) if how.varies else None


def summary_intervals(t_err_m: np.ndarray, r_err_deg: np.ndarray,
                      thresholds: Iterable[Threshold | str] | None = None, *, level: float = DEFAULT_LEVEL,
                      n_resamples: int = DEFAULT_RESAMPLES, seed: SeedLike = DEFAULT_SEED,
                      frame_ids: Sequence[str] | None = None) -> dict[str, float]:
    """Flat interval keys of one run: ``{figure}_ci_low`` / ``_ci_high`` per accuracy figure, and the
    ``ci_level``, ``ci_resamples``, ``ci_block`` (the block length; 0 where whole sequences were
    drawn) and ``ci_units`` (blocks or sequences in all) they were computed with (NaN bounds for a
    run without queries). ``frame_ids`` name the queries, whose sequences the resampling follows
    (``resampling``); without them the queries are one sequence in the order given."""
    _check_settings(level, n_resamples)
    how = run_resampling(t_err_m, r_err_deg, frame_ids)
    names, samples = bootstrap_figures(t_err_m, r_err_deg, thresholds, n_resamples=n_resamples, seed=seed,
                                       resampling=how)
    low, high = percentile_interval(samples, level)
    out: dict[str, float] = {}
    for name, lo, hi in zip(names, low, high, strict=True):
        key_lo, key_hi = ci_keys(name)
        out[key_lo], out[key_hi] = float(lo), float(hi)
    out[LEVEL_KEY] = float(level)
    out[RESAMPLES_KEY] = float(int(n_resamples))
    out[BLOCK_KEY] = float(how.block)
    out[UNITS_KEY] = float(how.n_units)
    return out


def summarize_with_ci(t_err_m: np.ndarray, r_err_deg: np.ndarray, query_seconds: np.ndarray | None = None,
                      thresholds: Iterable[Threshold | str] | None = None, *, level: float = DEFAULT_LEVEL,
                      n_resamples: int = DEFAULT_RESAMPLES, seed: SeedLike = DEFAULT_SEED,
                      frame_ids: Sequence[str] | None = None) -> dict[str, float]:
    """``metrics.summarize`` plus its bootstrap intervals (``summary_intervals``): what a run stores.
    The fixed default seed makes a re-scored run reproduce its intervals exactly."""
    out = summarize(t_err_m, r_err_deg, query_seconds, thresholds)
    out.update(summary_intervals(t_err_m, r_err_deg, thresholds, level=level, n_resamples=n_resamples, seed=seed,
                                 frame_ids=frame_ids))
    return out


# -- differences between two sets of runs --------------------------------------------------------------


def _t_cdf(t: float, df: int) -> float:
    """P(T <= t) of Student's t with an integer ``df`` >= 1, in closed form (Abramowitz & Stegun
    26.7.3-4: a finite series in cos(theta), theta = atan(t / sqrt(df)))."""
    theta = math.atan(abs(t) / math.sqrt(df))
    c2, term, series = math.cos(theta) ** 2, 1.0, 1.0
    if df % 2:  # odd: A = 2/pi (theta + sin cos (1 + 2/3 cos^2 + 2*4/(3*5) cos^4 + ...))
        for k in range(1, (df - 1) // 2):
            term *= c2 * (2 * k) / (2 * k + 1)
            series += term
        inside = 2 / math.pi * (theta + (math.sin(theta) * math.cos(theta) * series if df > 1 else 0.0))
    else:  # even: A = sin (1 + 1/2 cos^2 + 1*3/(2*4) cos^4 + ...)
        for k in range(1, df // 2):
            term *= c2 * (2 * k - 1) / (2 * k)
            series += term
        inside = math.sin(theta) * series
    return 0.5 + math.copysign(inside / 2, t)


def t_quantile(q: float, df: int) -> float:
    """The ``q`` quantile (0.5 <= q < 1) of Student's t with an integer ``df`` >= 1, by bisection of
    ``_t_cdf`` to double precision. Here rather than scipy.stats, whose import (seconds) would be most
    of ``scrbench compare``'s time on a small store."""
    if not 0.5 <= q < 1 or int(df) != df or df < 1:
        raise ValueError(f"t quantile needs 0.5 <= q < 1 and an integer df >= 1, got q={q}, df={df}")
    low, high = 0.0, 1.0
    while _t_cdf(high, int(df)) < q:
        low, high = high, 2 * high
    for _ in range(200):
        mid = (low + high) / 2
        if mid in (low, high):
            break
        low, high = (mid, high) if _t_cdf(mid, int(df)) < q else (low, mid)
    return high


def _seed_part(observed: np.ndarray, query_samples: np.ndarray, rng: np.random.Generator,
               level: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(``(resamples, figures)`` of the mean over seeds, its seed part alone, and per figure the
    count of values left out as non-finite), from each seed's observed figures (``observed``:
    ``(seeds, figures)``) and its figures under the query resamples (``query_samples``:
    ``(resamples, seeds, figures)``), and a resample of the seeds.

    Resampling seeds and queries both would count twice the query noise that makes one seed's figure
    differ from another's (it is in the query resamples and in the observed spread of the seeds). So,
    as in the two-stage bootstrap of Davison & Hinkley (1997, section 3.8), the seeds' deviations from
    their mean are shrunk to the spread that the query noise does not explain, and inflated by
    S / (S - 1) (the bootstrap's shortfall on S values), before they are resampled. A spread estimated
    from a handful of seeds is itself uncertain, which a resample of S values cannot show: the seed
    part is widened by the ratio of the t quantile with S - 1 degrees of freedom to the normal one
    (x2.2 for 3 seeds at 95 %, x1.4 for 5), which brings the interval's coverage back to its level.

    Non-finite values (a median over mostly failed queries is infinite) are left out of the spread
    and the noise: both are estimated from the finite values (at least two seeds), and the count
    left out is returned, for the basis to say. A seed whose own figure is infinite deviates by 0.
    The sums over seeds run in seed order per figure, so a figure's samples are the same whichever
    other figures are computed beside it.
    """
    b, n_seeds, n_fig = query_samples.shape
    with np.errstate(invalid="ignore"):
        query_part = query_samples.mean(axis=1)
    if n_seeds == 1:
        return query_part, np.zeros((b, n_fig)), np.zeros(n_fig, dtype=np.int64)
    finite_obs = np.isfinite(observed)  # (seeds, figures)
    n_finite = finite_obs.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        kept = np.where(finite_obs, observed, np.nan)
        mean = np.where(n_finite > 0, np.nansum(kept, axis=0) / np.maximum(n_finite, 1), 0.0)
        dev = np.where(finite_obs, observed - mean, 0.0)
        spread = np.where(n_finite >= 2, (dev**2).sum(axis=0) / np.maximum(n_finite - 1, 1), 0.0)
        moved = query_samples - observed[None]
        finite_q = np.isfinite(moved)
        count_q = finite_q.sum(axis=0)  # (seeds, figures)
        moved = np.where(finite_q, moved, 0.0)
        centre = moved.sum(axis=0) / np.maximum(count_q, 1)
        var_q = np.where(count_q >= 2, ((moved - centre) ** 2 * finite_q).sum(axis=0) / np.maximum(count_q - 1, 1),
                         np.nan)
        noise = np.where(np.isfinite(var_q).any(axis=0), np.nanmean(np.where(np.isfinite(var_q), var_q, np.nan),
                                                                     axis=0), 0.0)
    dropped = (~finite_q).sum(axis=(0, 1)) + (~finite_obs).sum(axis=0)
    seed_var = np.maximum(spread - np.nan_to_num(noise), 0.0)
    shrink = np.sqrt(np.divide(n_seeds / (n_seeds - 1) * seed_var, spread, out=np.zeros_like(spread),
                               where=spread > 0))
    q = 1.0 - (1.0 - level) / 2.0
    shrink *= t_quantile(q, n_seeds - 1) / NormalDist().inv_cdf(q)
    weights = _multiplicities(rng, n_seeds, b) / n_seeds  # (resamples, seeds)
    seed_part = np.zeros((b, n_fig))
    for i in range(n_seeds):  # in seed order: the same sum whatever the figures' number
        seed_part += weights[:, i: i + 1] * dev[i]
    seed_part *= shrink
    return query_part + seed_part, seed_part, dropped.astype(np.int64)


def _feasible(names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the values each figure can take: errors from 0 up, shares (``*_pct``) within
    0-100. The seed part of ``_seed_part`` (widened for few seeds) can push a side's resampled
    mean past them, which would make an interval claim a difference no two runs could show (a
    recall that moves by 190 points)."""
    low = np.zeros(len(names))
    high = np.array([100.0 if name.endswith("_pct") else np.inf for name in names])
    return low, high


def _minus(new: np.ndarray, base: np.ndarray) -> np.ndarray:
    """NEW - BASE where two infinite values of one sign (a median of mostly failed queries on both)
    differ by 0."""
    with np.errstate(invalid="ignore"):
        delta = new - base
    return np.where(np.isnan(delta) & ~(np.isnan(new) | np.isnan(base)), 0.0, delta)


@dataclass(frozen=True)
class Difference:
    """The bootstrap distribution of NEW - BASE (``samples``: ``(resamples, figures)`` in ``names``
    order) and how it was made: the resampling of the queries (``resampling``: one plan for a paired
    bootstrap, one per run otherwise), whether seeds were paired, the standard deviation of the
    query part and of the seed part per figure (what "would settle it" scales), and per figure the
    non-finite values left out of the seed spread."""

    names: list[str]
    samples: np.ndarray
    resampling: tuple[Resampling, ...]
    seeds_paired: bool
    query_sd: np.ndarray
    seed_sd: np.ndarray
    dropped: np.ndarray

    @property
    def too_few(self) -> bool:
        return any(how.too_few for how in self.resampling)

    def describe(self) -> str:
        """The resampling unit(s), once each."""
        return "; ".join(dict.fromkeys(how.describe() for how in self.resampling))


def _sd(x: np.ndarray) -> np.ndarray:
    """Per column, the standard deviation of the finite values (0 with fewer than two)."""
    finite = np.isfinite(x)
    count = finite.sum(axis=0)
    v = np.where(finite, x, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        centre = v.sum(axis=0) / np.maximum(count, 1)
        var = ((v - centre) ** 2 * finite).sum(axis=0) / np.maximum(count - 1, 1)
    return np.where(count >= 2, np.sqrt(var), 0.0)


def difference(base: Sequence[tuple[np.ndarray, np.ndarray]], new: Sequence[tuple[np.ndarray, np.ndarray]],
               thresholds: Iterable[Threshold | str] | None = None, *, paired: bool = True,
               level: float = DEFAULT_LEVEL, n_resamples: int = DEFAULT_RESAMPLES, seed: SeedLike = DEFAULT_SEED,
               figures: Sequence[str] | None = None, frame_ids: Sequence[str] | None = None,
               base_frames: Sequence[Sequence[str]] | None = None, new_frames: Sequence[Sequence[str]] | None = None,
               pair_seeds: bool = False) -> Difference:
    """Bootstrap distribution of NEW - BASE for each accuracy figure (``figures``: only these, in
    ``accuracy_figures`` order; a figure's samples do not depend on which others are computed, so
    asking for one gives that column of all of them); a side's figure is the mean over its seeds (one
    ``(t_err_m, r_err_deg)`` pair per seed).

    Queries are resampled as ``resampling.plan`` says: whole sequences, or blocks of consecutive
    frames within each sequence, their block length chosen from the data. ``paired``: every run holds
    the same queries in the same order (named ``frame_ids``), one plan serves every run of both sides
    (its block length chosen on the paired difference of the two sides' error ranks) and each
    resample's draw counts are made once, for every run. Otherwise each run's queries are resampled
    on their own (named ``base_frames`` / ``new_frames``, one list per run; None: one sequence in
    table order), each with its own plan.

    Seeds: with ``pair_seeds`` (both sides ran the same method with the same seeds on the same
    queries, a regression check across versions: seed ``i`` of BASE and of NEW mean the same
    model when nothing changed), the interval is over the per-seed differences, paired by seed and by
    query within a seed, so identical inputs give exactly 0 with zero width. Otherwise the seeds of
    each side are resampled independently (``_seed_part``). Where both sides' figure is infinite in a
    resample the difference is 0. ``level`` is the one the interval will be read at (it sets the
    small-sample widening of the seed part).
    """
    _check_settings(level, n_resamples)
    if not base or not new:
        raise ScrbenchError("a bootstrap difference needs at least one run on each side")
    if pair_seeds and len(base) != len(new):
        raise ScrbenchError(f"seeds paired across sides need as many runs on each, got {len(base)} and {len(new)}")
    chosen = _resolve_thresholds(thresholds)
    names = accuracy_figures(chosen)
    columns = list(range(len(names)))
    if figures is not None:
        unknown = sorted(set(figures) - set(names))
        if unknown:
            raise ScrbenchError(f"unknown bootstrap figure(s) {', '.join(unknown)}; known: {', '.join(names)}")
        columns = [i for i, name in enumerate(names) if name in set(figures)]
        names = [names[i] for i in columns]
    runs_b = [RunErrors.of(t, r, chosen) for t, r in base]
    runs_n = [RunErrors.of(t, r, chosen) for t, r in new]
    sizes = {len(x) for x in runs_b + runs_n}
    width = len(names)
    if 0 in sizes:
        nothing = np.zeros(width)
        return Difference(names, np.full((int(n_resamples), width), np.nan), (), False, nothing, nothing,
                          np.zeros(width, dtype=np.int64))
    if paired and len(sizes) != 1:
        raise ScrbenchError(f"a paired bootstrap needs the same queries in every run, got sizes {sorted(sizes)}")
    pair_seeds = pair_seeds and paired
    rng = _rng(seed)
    if paired:
        n = sizes.pop()
        with np.errstate(invalid="ignore"):
            series = (np.mean([rank_series(t, r) for t, r in new], axis=0)
                      - np.mean([rank_series(t, r) for t, r in base], axis=0))
        plans: tuple[Resampling, ...] = (plan(frame_ids, n, series),)
    else:
        frames_b = list(base_frames) if base_frames is not None else [None] * len(base)
        frames_n = list(new_frames) if new_frames is not None else [None] * len(new)
        plans = tuple(run_resampling(t, r, f) for (t, r), f in zip([*base, *new], [*frames_b, *frames_n],
                                                                     strict=True))
    parts_b, parts_n = [], []
    for size in _blocks(int(n_resamples), max(len(x) for x in runs_b + runs_n)):
        if paired:
            counts = plans[0].counts(rng, size)
            totals = _totals(plans[0], counts)
            parts_b.append(np.stack([run.figures_of_counts(counts, columns, totals) for run in runs_b], axis=1))
            parts_n.append(np.stack([run.figures_of_counts(counts, columns, totals) for run in runs_n], axis=1))
        else:
            drawn = []
            for run, how in zip([*runs_b, *runs_n], plans, strict=True):
                counts = how.counts(rng, size)
                drawn.append(run.figures_of_counts(counts, columns, _totals(how, counts)))
            parts_b.append(np.stack(drawn[: len(runs_b)], axis=1))
            parts_n.append(np.stack(drawn[len(runs_b):], axis=1))
    query_b, query_n = np.concatenate(parts_b), np.concatenate(parts_n)
    observed_b = np.stack([run.figures(np.arange(len(run))[None], columns)[0] for run in runs_b])
    observed_n = np.stack([run.figures(np.arange(len(run))[None], columns)[0] for run in runs_n])
    low, high = _feasible(names)
    if pair_seeds:
        samples, seed_part, dropped = _seed_part(_minus(observed_n, observed_b), _minus(query_n, query_b), rng, level)
        samples = np.clip(samples, -high, high)
        with np.errstate(invalid="ignore"):
            query_only = _minus(query_n, query_b).mean(axis=1)
    else:
        side_b, seed_b, dropped_b = _seed_part(observed_b, query_b, rng, level)
        side_n, seed_n, dropped_n = _seed_part(observed_n, query_n, rng, level)
        samples = _minus(np.clip(side_n, low, high), np.clip(side_b, low, high))
        seed_part, dropped = seed_n - seed_b, dropped_b + dropped_n
        with np.errstate(invalid="ignore"):
            query_only = _minus(query_n.mean(axis=1), query_b.mean(axis=1))
    samples = np.where(np.isnan(samples), 0.0, samples)
    return Difference(names, samples, plans, pair_seeds, _sd(query_only), _sd(seed_part), dropped)


def difference_samples(base: Sequence[tuple[np.ndarray, np.ndarray]], new: Sequence[tuple[np.ndarray, np.ndarray]],
                       thresholds: Iterable[Threshold | str] | None = None, *, paired: bool = True,
                       level: float = DEFAULT_LEVEL, n_resamples: int = DEFAULT_RESAMPLES,
                       seed: SeedLike = DEFAULT_SEED, figures: Sequence[str] | None = None,
                       frame_ids: Sequence[str] | None = None, pair_seeds: bool = False
                       ) -> tuple[list[str], np.ndarray]:
    """(names, samples) of ``difference``: the bootstrap distribution of NEW - BASE per figure."""
    diff = difference(base, new, thresholds, paired=paired, level=level, n_resamples=n_resamples, seed=seed,
                      figures=figures, frame_ids=frame_ids, pair_seeds=pair_seeds)
    return diff.names, diff.samples


# -- spread over seeds ----------------------------------------------------------------------------------


def seed_spread(runs: pd.DataFrame, figures: Sequence[str] | None = None) -> pd.DataFrame:
    """Per (method, scene, figure): mean and sample standard deviation over seeds, ``n_seeds``, the
    per-seed values (``seeds`` and ``values``, aligned tuples) and, for a single seed, that run's
    bootstrap interval (``ci_low`` / ``ci_high``, NaN otherwise or when it was not stored).

    ``runs`` is ``ResultStore.latest_runs()`` output (one run per method, scene, seed); ``figures``
    defaults to the accuracy figures present. Standard deviation is NaN below two seeds, and where a
    value is infinite (a median of mostly failed queries).
    """
    if figures is None:
        figures = [f for f in accuracy_figures() if f in runs.columns]
    missing = [f for f in figures if f not in runs.columns]
    if missing:
        raise ScrbenchError(f"unknown figure(s) {', '.join(missing)} in these runs")
    rows = []
    for (method, scene), group in runs.sort_values("seed").groupby(["method", "scene"], sort=True):
        for figure in figures:
            present = group[group[figure].notna()]
            values = present[figure].to_numpy(np.float64)
            n = values.size
            finite = bool(np.isfinite(values).all())
            row = {"method": method, "scene": scene, "figure": figure, "n_seeds": n,
                   "mean": float(values.mean()) if n else math.nan,
                   "std": float(values.std(ddof=1)) if n >= 2 and finite else math.nan,
                   "seeds": tuple(int(s) for s in present["seed"]), "values": tuple(float(v) for v in values),
                   "ci_low": math.nan, "ci_high": math.nan}
            key_lo, key_hi = ci_keys(figure)
            if n == 1 and key_lo in present.columns and key_hi in present.columns:
                row["ci_low"], row["ci_high"] = float(present[key_lo].iloc[0]), float(present[key_hi].iloc[0])
            rows.append(row)
    columns = ["method", "scene", "figure", "mean", "std", "n_seeds", "seeds", "values", "ci_low", "ci_high"]
    return pd.DataFrame(rows, columns=columns)


# -- differences between stored runs (shared by compare and claims) -------------------------------------

#: The note a difference over one seed on either side carries: its interval covers query noise only.
ONE_SEED_NOTE = "1 seed: query noise only; seed-to-seed variance not covered"


def stream_seed(seed: int, *key: str) -> list[int]:
    """One random stream per key (a method and scene, or a pair of methods and a scene), so that one
    row's interval does not depend on which other rows were computed, or in which order."""
    return [int(seed), zlib.crc32("\x00".join(key).encode())]


@dataclass(frozen=True)
class RunDifference:
    """The bootstrap distribution of NEW - BASE per accuracy figure (``samples``: ``(resamples,
    figures)`` in ``names`` order), whether it was paired over queries, and ``basis``, the sentence
    rows print (it names the resampling unit). ``too_few``: too few blocks or sequences to resample
    (a verdict is inconclusive); ``seeds_paired``: the interval is over per-seed differences;
    ``query_sd`` / ``seed_sd``: per figure, the spread of the query part and of the seed part (what
    ``settle`` scales); ``n_seeds`` (the fewer of the two sides) and ``n_queries``."""

    names: list[str]
    samples: np.ndarray
    paired: bool
    basis: str
    too_few: bool = False
    seeds_paired: bool = False
    query_sd: tuple[float, ...] = ()
    seed_sd: tuple[float, ...] = ()
    n_seeds: int = 1
    n_queries: int = 0
    n_units: int = 0
    same_errors: bool = False

    def interval(self, figure: str, level: float = DEFAULT_LEVEL) -> tuple[float, float]:
        lo, hi = percentile_interval(self.samples[:, self.names.index(figure)], level)
        return float(lo), float(hi)

    def intervals(self, level: float = DEFAULT_LEVEL) -> dict[str, tuple[float, float]]:
        low, high = percentile_interval(self.samples, level)
        return {n: (float(lo), float(hi)) for n, lo, hi in zip(self.names, low, high, strict=True)}

    def identical(self, figure: str) -> bool:
        """Seeds paired, every seed's per-query errors the same on both sides (``same_errors``), and so
        every resample of ``figure`` exactly 0."""
        return (self.seeds_paired and self.same_errors
                and bool((self.samples[:, self.names.index(figure)] == 0.0).all()))

    def parts(self, figure: str) -> tuple[float, float]:
        """(query part, seed part) standard deviations of ``figure`` (0, 0 when not recorded)."""
        i = self.names.index(figure)
        q = self.query_sd[i] if i < len(self.query_sd) else 0.0
        sd = self.seed_sd[i] if i < len(self.seed_sd) else 0.0
        return float(q), float(sd)

    def to_bytes(self) -> bytes:
        """The distribution as bytes (a JSON line of names, pairing, basis, the fields above and the
        shape, then the samples as little-endian float64): what the store keeps of it
        (``ResultStore.store_derived``), read back bit for bit by ``from_bytes``."""
        samples = np.ascontiguousarray(self.samples, dtype="<f8")
        head = json.dumps({"names": list(self.names), "paired": bool(self.paired), "basis": self.basis,
                           "too_few": bool(self.too_few), "seeds_paired": bool(self.seeds_paired),
                           "query_sd": [float(x) for x in self.query_sd], "seed_sd": [float(x) for x in self.seed_sd],
                           "n_seeds": int(self.n_seeds), "n_queries": int(self.n_queries),
                           "n_units": int(self.n_units), "same_errors": bool(self.same_errors),
                           "shape": list(samples.shape)})
        return head.encode() + b"\n" + samples.tobytes()

    @classmethod
    def from_bytes(cls, data: bytes) -> RunDifference | None:
        """The distribution ``to_bytes`` wrote; None for bytes that are not one (a damaged cache
        entry is recomputed, never believed)."""
        try:
            head, _, body = data.partition(b"\n")
            meta = json.loads(head)
            shape = tuple(int(n) for n in meta["shape"])
            if (len(shape) != 2 or min(shape) < 1 or shape[1] != len(meta["names"])
                    or len(body) != 8 * shape[0] * shape[1]):
                return None
            samples = np.frombuffer(body, dtype="<f8").reshape(shape).astype(np.float64)
            return cls([str(n) for n in meta["names"]], samples, bool(meta["paired"]), str(meta["basis"]),
                       bool(meta.get("too_few", False)), bool(meta.get("seeds_paired", False)),
                       tuple(float(x) for x in meta.get("query_sd", ())),
                       tuple(float(x) for x in meta.get("seed_sd", ())), int(meta.get("n_seeds", 1)),
                       int(meta.get("n_queries", 0)), int(meta.get("n_units", 0)),
                       bool(meta.get("same_errors", False)))
        except (ValueError, KeyError, TypeError, RecursionError):  # RecursionError: JSON nested too deep
            return None


def query_difference(base: Sequence[pd.DataFrame], new: Sequence[pd.DataFrame], *, level: float = DEFAULT_LEVEL,
                     n_resamples: int = DEFAULT_RESAMPLES, seed: SeedLike = DEFAULT_SEED,
                     same_scene: bool = True, figures: Sequence[str] | None = None,
                     pair_seeds: bool = False) -> RunDifference:
    """``difference`` of stored runs, one per-query table (``frame_id``, ``t_err_m``, ``r_err_deg``,
    sorted by frame) per seed: the one interval engine of ``compare``, ``claims`` and the tables'
    marks. Paired over queries when every run holds the same frames of the same scene
    (``same_scene``: False when two runs of different scenes are compared); otherwise each run's
    queries are resampled on their own and the basis says so. The frames' sequences come from their
    ids (``datasets.sequences``). ``pair_seeds``: the caller knows both sides ran one method with the
    same seeds (``difference``); it applies only where the queries pair too, and the basis says
    which was used. ``figures``: only these (as ``difference``)."""
    tables = [*base, *new]
    frames = [q["frame_id"].to_numpy(dtype=object) for q in tables]  # compared as arrays, not per element in Python
    paired = same_scene and bool(tables) and all(len(f) == len(frames[0]) and bool((f == frames[0]).all())
                                                 for f in frames[1:])
    pair_seeds = pair_seeds and paired and len(base) == len(new)
    diff = difference([(q["t_err_m"].to_numpy(), q["r_err_deg"].to_numpy()) for q in base],
                      [(q["t_err_m"].to_numpy(), q["r_err_deg"].to_numpy()) for q in new],
                      paired=paired, level=level, n_resamples=n_resamples, seed=seed, figures=figures,
                      frame_ids=frames[0] if paired and frames else None,
                      base_frames=frames[: len(base)], new_frames=frames[len(base):], pair_seeds=pair_seeds)
    sizes = sorted({len(q) for q in [*base, *new]})
    queries = f"{sizes[0]} queries" if len(sizes) == 1 else f"{sizes[0]}-{sizes[-1]} queries"
    kind = "paired bootstrap" if paired else "unpaired bootstrap (the runs' queries differ)"
    seeds = f"{len(base)} vs {len(new)} seeds"
    if pair_seeds:
        seeds += " (same seed)" if len(base) == 1 else " paired by seed (same method, same seeds)"
    elif min(len(base), len(new)) > 1 or max(len(base), len(new)) > 1:
        seeds += " (seeds unpaired)"
    basis = f"{kind}, {queries}, {seeds}"
    if min(len(base), len(new)) == 1:
        basis += f" ({ONE_SEED_NOTE})"
    if diff.resampling:
        basis += f"; {diff.describe()}"
    dropped = int(diff.dropped.sum())
    if dropped:
        basis += f"; seed spread from the finite values ({dropped} non-finite left out)"
    return RunDifference(diff.names, diff.samples, paired, basis, diff.too_few, diff.seeds_paired,
                         tuple(float(x) for x in diff.query_sd), tuple(float(x) for x in diff.seed_sd),
                         min(len(base), len(new)), sizes[0],
                         min((how.n_units for how in diff.resampling), default=0),
                         pair_seeds and all(_same_errors(b, n) for b, n in zip(base, new, strict=True)))


def _same_errors(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    """Whether two runs' per-query errors are the same, bit for bit (NaN and inf alike)."""
    return all(np.array_equal(a[c].to_numpy(np.float64), b[c].to_numpy(np.float64), equal_nan=True)
               for c in ("t_err_m", "r_err_deg"))


def welch_interval(base: Sequence[float] | np.ndarray, new: Sequence[float] | np.ndarray, level: float = DEFAULT_LEVEL
                   ) -> tuple[float, float, float, int | None]:
    """(mean(NEW) - mean(BASE), low, high, degrees of freedom) of Welch's t interval, for a figure a
    run has once (a time, a size). The Welch-Satterthwaite degrees of freedom are rounded down (a
    slightly wider interval: the t quantile of an integer df). A side with one value contributes no
    variance (none can be estimated): with one value on both, the interval has no width and df is
    None. The t quantile at the real-valued Welch-Satterthwaite df is interpolated in 1 / df between
    the integer ones (``t_quantile``; within 0.1 % of the exact one); the df returned is rounded down.
    Coverage on normal data is about the level (``tests/test_calibration.py``), where a bootstrap over
    2-5 seeds per side covers 0.67-0.89."""
    b = np.asarray(base, dtype=np.float64)
    n = np.asarray(new, dtype=np.float64)
    if b.size == 0 or n.size == 0:
        raise ScrbenchError("a difference needs at least one run on each side")
    d = float(n.mean() - b.mean())
    terms = [(x.var(ddof=1) / x.size, x.size) for x in (b, n) if x.size >= 2]
    se2 = sum(v for v, _ in terms)
    if not terms or not se2 > 0 or not math.isfinite(se2):
        return d, d, d, None
    df_real = max(se2**2 / sum(v**2 / (k - 1) for v, k in terms if v > 0), 1.0)
    half = _t_quantile_real(1.0 - (1.0 - level) / 2.0, df_real) * math.sqrt(se2)
    return d, d - half, d + half, math.floor(df_real + 1e-9)


def _t_quantile_real(q: float, df: float) -> float:
    """``t_quantile`` at a real ``df`` >= 1: linear in 1 / df between the two integers around it."""
    low = math.floor(df + 1e-12)
    if df - low < 1e-12:
        return t_quantile(q, low)
    w = (1.0 / df - 1.0 / (low + 1)) / (1.0 / low - 1.0 / (low + 1))
    return w * t_quantile(q, low) + (1.0 - w) * t_quantile(q, low + 1)


def seed_difference_samples(base: Sequence[float], new: Sequence[float], *, n_resamples: int = DEFAULT_RESAMPLES,
                            seed: SeedLike = DEFAULT_SEED) -> np.ndarray:
    """``(resamples,)`` draws of mean(NEW) - mean(BASE) for a figure a run has once, without per-query
    values (model size, mapping time): from Welch's t distribution (``welch_interval``: the
    difference plus its standard error times Student's t with the Welch degrees of freedom), so their
    percentile interval is Welch's, which keeps its level with 2-5 seeds where a bootstrap over the
    seeds does not. With one value on both sides, the difference alone: a deterministic figure (a
    size) gets a zero-width interval, which is what it has."""
    b, n = np.asarray(base, dtype=np.float64), np.asarray(new, dtype=np.float64)
    d, _, _, df = welch_interval(b, n)
    if df is None:
        return np.full(int(n_resamples), d)
    terms = [(x.var(ddof=1) / x.size, x.size) for x in (b, n) if x.size >= 2]
    se2 = sum(v for v, _ in terms)
    df_real = max(se2**2 / sum(v**2 / (k - 1) for v, k in terms if v > 0), 1.0)
    return d + math.sqrt(se2) * _rng(seed).standard_t(df_real, size=int(n_resamples))


@dataclass(frozen=True)
class Settle:
    """What would settle an inconclusive interval: about ``seeds`` per side, or about ``queries``
    (None: no count would, or more seeds cannot be sized)."""

    seeds: int | None = None
    queries: int | None = None

    def text(self) -> str:
        if self.seeds is not None:
            return f"~{self.seeds} seeds/side would settle it"
        if self.queries is not None:
            return f"~{self.queries} queries would settle it (more seeds cannot: the query part is too wide)"
        return ""


def settle(half_width: float, room: float, query_sd: float, seed_sd: float, n_seeds: int, n_queries: int,
           level: float = DEFAULT_LEVEL) -> Settle:
    """How many seeds per side, or else queries, would make an interval of ``half_width`` clear a line
    ``room`` away from its estimate, if it keeps its centre. The half-width is split into its query
    and seed parts in the ratio of their spreads (``query_sd``, ``seed_sd``); more seeds shrink only
    the seed part (as sqrt(S / S') and with the t factor of S' - 1 degrees of freedom): the query
    part comes from which queries the scene has, and every seed sees the same ones. Where the query
    part alone reaches the line, more queries (the query part shrinking as sqrt(Q / Q')) are what
    would settle it. A one-seed row measured no seed spread: never seeds."""
    if not (room > 0 and half_width > 0 and math.isfinite(room) and math.isfinite(half_width)):
        return Settle()
    total = math.hypot(query_sd, seed_sd)
    if not total > 0:
        return Settle()
    hq, hs = half_width * query_sd / total, half_width * seed_sd / total
    s = max(int(n_seeds), 1)
    if s >= 2 and hs > 0 and hq < room:
        q = 1.0 - (1.0 - level) / 2.0
        base_t = t_quantile(q, s - 1)
        for more in range(s + 1, 10_001):
            if hq**2 + (hs * math.sqrt(s / more) * t_quantile(q, more - 1) / base_t) ** 2 < room**2:
                return Settle(seeds=more)
        return Settle()
    if n_queries > 0 and hs < room and hq > 0:
        return Settle(queries=max(math.ceil(n_queries * hq**2 / (room**2 - hs**2)), n_queries + 1))
    return Settle()


def seeds_to_clear(half_width: float, room: float, n_seeds: int) -> int | None:
    """Seeds per side at which an interval of ``half_width`` around an estimate that lies ``room``
    inside (or outside) the line it must clear would clear it, if all of it narrowed as
    1 / sqrt(seeds) around the same estimate; None where no count would (the estimate sits on the
    line, or the interval has no width to lose). At least one more than ``n_seeds``: the data at hand
    did not. ``settle`` is the finer estimate, which scales only the seed part."""
    if not (room > 0 and half_width > 0) or not (math.isfinite(room) and math.isfinite(half_width)):
        return None
    n = max(int(n_seeds), 1)
    return max(math.ceil(n * (half_width / room) ** 2), n + 1)


# -- shares at a floor or a ceiling -----------------------------------------------------------------------


def at_bound(figure: str, *values: float) -> str | None:
    """``"floor"`` or ``"ceiling"`` when ``figure`` is a share (``*_pct``) and any of ``values`` sits at
    0 or 100 %, else None. There the percentile bootstrap pins that end of the interval (no resample
    of 0 of n successes has one), whatever the true rate: the verdict needs a score interval
    (``newcombe_interval``) instead."""
    if not figure.endswith("_pct"):
        return None
    finite = [v for v in values if math.isfinite(v)]
    if any(v <= 0.0 for v in finite):
        return "floor"
    if any(v >= 100.0 for v in finite):
        return "ceiling"
    return None


def _wilson(p: float, m: float, z: float) -> tuple[float, float]:
    """Wilson's score interval for a proportion ``p`` out of ``m`` trials."""
    centre = (p + z * z / (2 * m)) / (1 + z * z / m)
    half = z / (1 + z * z / m) * math.sqrt(max(p * (1 - p) / m + z * z / (4 * m * m), 0.0))
    return centre - half, centre + half


def newcombe_interval(new_pct: float, base_pct: float, n_new: float, n_base: float,
                      level: float = DEFAULT_LEVEL) -> tuple[float, float]:
    """Newcombe's hybrid score interval (1998, method 10) for NEW - BASE of two shares (in percentage
    points), from each side's share and its effective count of independent trials. It stays
    informative at 0 and 100 % (0 of n against 1 of n straddles 0), where the percentile bootstrap
    collapses. The callers give as effective count the resampling units (blocks or sequences) of the
    run's queries, not the queries: consecutive frames are not independent trials (a design-effect
    deflation, as Rao & Scott's), so the interval is the wider for it."""
    if not (n_new > 0 and n_base > 0):
        return -100.0, 100.0
    z = NormalDist().inv_cdf(1.0 - (1.0 - level) / 2.0)
    p1, p2 = min(max(new_pct / 100.0, 0.0), 1.0), min(max(base_pct / 100.0, 0.0), 1.0)
    l1, u1 = _wilson(p1, float(n_new), z)
    l2, u2 = _wilson(p2, float(n_base), z)
    d = p1 - p2
    low = d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2)
    high = d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)
    return 100.0 * low, 100.0 * high
