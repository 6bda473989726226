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
_LOW, _HIGH = "_ci_low", "_ci_high"
_STREAM = 0x5C2B0075

SeedLike = int | Sequence[int] | None


def ci_keys(figure: str) -> tuple[str, str]:
    """The summary keys of a figure's interval: (``{figure}_ci_low``, ``{figure}_ci_high``)."""
    return figure + _LOW, figure + _HIGH


def is_interval_key(key: str) -> bool:
    """True for the keys ``summarize_with_ci`` adds (they describe a figure; they are not figures)."""
    return key.endswith((_LOW, _HIGH)) or key in (LEVEL_KEY, RESAMPLES_KEY)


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


def _kth_rank(counts: np.ndarray, order: np.ndarray, k: int, chunk: int) -> np.ndarray:
    """Per resample (column of ``counts``), the rank of its k-th smallest drawn value (0-based): the
    first rank at which the drawn counts, summed in rank order, exceed ``k``. Found in two passes
    (the chunk where the running sum crosses ``k``, then the rank inside it): the same order
    statistic as a partition of the drawn ranks, without materialising or partitioning the draws."""
    resamples = counts.shape[1]
    in_order = counts[order].reshape(-1, chunk, resamples)  # (chunks, chunk, resamples), in rank order
    totals = np.cumsum(in_order.sum(axis=1, dtype=np.int32), axis=0)
    j = np.argmax(totals > k, axis=0)  # per resample, the chunk holding the k-th smallest
    col = np.arange(resamples)
    before = np.where(j > 0, totals[j - 1, col], 0)
    inside = np.cumsum(in_order[j, :, col], axis=1, dtype=np.int32) + before[:, None]  # (resamples, chunk)
    return j * chunk + np.argmax(inside > k, axis=1)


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

    def figures_of_counts(self, counts: np.ndarray, columns: Sequence[int] | None = None) -> np.ndarray:
        """``figures`` of resamples given by their draw counts (``draw_counts``)."""
        n = len(self)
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
                      seed: SeedLike = DEFAULT_SEED) -> tuple[list[str], np.ndarray]:
    """(figure names, ``(n_resamples, figures)`` bootstrap samples) of one run's queries."""
    chosen = _resolve_thresholds(thresholds)
    run = RunErrors.of(t_err_m, r_err_deg, chosen)
    names = accuracy_figures(chosen)
    n = len(run)
    if n == 0:
        return names, np.full((int(n_resamples), len(names)), np.nan)
    rng = _rng(seed)
    parts = []
    for size in _blocks(int(n_resamples), n):
        parts.append(run.figures(_resample(rng, n, size)))
    return names, np.concatenate(parts)


def summary_intervals(t_err_m: np.ndarray, r_err_deg: np.ndarray,
                      thresholds: Iterable[Threshold | str] | None = None, *, level: float = DEFAULT_LEVEL,
                      n_resamples: int = DEFAULT_RESAMPLES, seed: SeedLike = DEFAULT_SEED) -> dict[str, float]:
    """Flat interval keys of one run: ``{figure}_ci_low`` / ``_ci_high`` per accuracy figure, and the
    ``ci_level`` and ``ci_resamples`` they were computed with (NaN bounds for a run without queries)."""
    _check_settings(level, n_resamples)
    names, samples = bootstrap_figures(t_err_m, r_err_deg, thresholds, n_resamples=n_resamples, seed=seed)
    low, high = percentile_interval(samples, level)
    out: dict[str, float] = {}
    for name, lo, hi in zip(names, low, high, strict=True):
        key_lo, key_hi = ci_keys(name)
        out[key_lo], out[key_hi] = float(lo), float(hi)
    out[LEVEL_KEY] = float(level)
    out[RESAMPLES_KEY] = float(int(n_resamples))
    return out


def summarize_with_ci(t_err_m: np.ndarray, r_err_deg: np.ndarray, query_seconds: np.ndarray | None = None,
                      thresholds: Iterable[Threshold | str] | None = None, *, level: float = DEFAULT_LEVEL,
                      n_resamples: int = DEFAULT_RESAMPLES, seed: SeedLike = DEFAULT_SEED) -> dict[str, float]:
    """``metrics.summarize`` plus its bootstrap intervals (``summary_intervals``): what a run stores.
    The fixed default seed makes a re-scored run reproduce its intervals exactly."""
    out = summarize(t_err_m, r_err_deg, query_seconds, thresholds)
    out.update(summary_intervals(t_err_m, r_err_deg, thresholds, level=level, n_resamples=n_resamples, seed=seed))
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


def _side_samples(runs: Sequence[RunErrors], query_samples: np.ndarray, rng: np.random.Generator,
                  level: float, columns: Sequence[int] | None = None) -> np.ndarray:
    """``(resamples, figures)`` of a side's mean over seeds, from each seed's figures under the query
    resamples (``query_samples``: ``(resamples, seeds, figures)``, the figures ``columns`` of
``accuracy_figures``: None, all) and a resample of the seeds.

    Resampling seeds and queries both would count twice the query noise that makes one seed's figure
    differ from another's (it is in the query resamples and in the observed spread of the seeds). So,
    as in the two-stage bootstrap of Davison & Hinkley (1997, section 3.8), the seeds' deviations from
    their mean are shrunk to the spread that the query noise does not explain, and inflated by
    S / (S - 1) (the bootstrap's shortfall on S values), before they are resampled. A spread estimated
    from a handful of seeds is itself uncertain, which a resample of S values cannot show: the seed
    part is widened by the ratio of the t quantile with S - 1 degrees of freedom to the normal one
    (x2.2 for 3 seeds at 95 %, x1.4 for 5), which brings the interval's coverage back to its level.
    """
    b, n_seeds, _ = query_samples.shape
    if n_seeds == 1:
        with np.errstate(invalid="ignore"):
            return query_samples.mean(axis=1)
    observed = np.stack([run.figures(np.arange(len(run))[None])[0] for run in runs])  # the runs as they are
    if columns is not None:
        # the seed part's matrix product at the width of every figure, the figures not asked for
        # standing still (their observed values): BLAS sums a column in an order that depends on the
        # matrix's shape, and one figure must come out bit for bit as it does among all of them
        full = np.broadcast_to(observed[None], (b, *observed.shape)).copy()
        full[:, :, list(columns)] = query_samples
        return _side_samples(runs, full, rng, level)[:, list(columns)]
    with np.errstate(invalid="ignore"):
        query_part = query_samples.mean(axis=1)
    finite = np.isfinite(observed).all(axis=0) & np.isfinite(query_samples).all(axis=(0, 1))
    dev = np.where(finite, observed - observed.mean(axis=0), 0.0)  # (seeds, figures)
    spread = dev.var(axis=0, ddof=1)
    with np.errstate(invalid="ignore"):
        noise = np.where(finite, query_samples - observed[None], 0.0).var(axis=1, ddof=1).mean(axis=0)
    seed_var = np.maximum(spread - noise, 0.0)
    shrink = np.sqrt(np.divide(n_seeds / (n_seeds - 1) * seed_var, spread, out=np.zeros_like(spread),
                               where=spread > 0))
    q = 1.0 - (1.0 - level) / 2.0
    shrink *= t_quantile(q, n_seeds - 1) / NormalDist().inv_cdf(q)
    weights = _multiplicities(rng, n_seeds, b) / n_seeds  # (resamples, seeds)
    return query_part + (weights @ dev) * shrink


def _feasible(names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the values each figure can take: errors from 0 up, shares (``*_pct``) within
    0-100. The seed part of ``_side_samples`` (widened for few seeds) can push a side's resampled
    mean past them, which would make an interval claim a difference no two runs could show (a
    recall that moves by 190 points)."""
    low = np.zeros(len(names))
    high = np.array([100.0 if name.endswith("_pct") else np.inf for name in names])
    return low, high


def difference_samples(base: Sequence[tuple[np.ndarray, np.ndarray]], new: Sequence[tuple[np.ndarray, np.ndarray]],
                       thresholds: Iterable[Threshold | str] | None = None, *, paired: bool = True,
                       level: float = DEFAULT_LEVEL, n_resamples: int = DEFAULT_RESAMPLES,
                       seed: SeedLike = DEFAULT_SEED, figures: Sequence[str] | None = None
                       ) -> tuple[list[str], np.ndarray]:
    """Bootstrap distribution of NEW - BASE for each accuracy figure (``figures``: only these, in
    ``accuracy_figures`` order; a figure's samples do not depend on which others are computed, so
    asking for one gives that column of all of them); a side's figure is the mean over its seeds (one
    ``(t_err_m, r_err_deg)`` pair per seed).

    ``paired``: every run holds the same queries in the same order, and each resample draws one set
    of query indices for all runs of both sides (its draw counts are made once, for every run).
    Otherwise each run's queries are resampled on their own. Seeds are resampled on each side
    independently (seed ``i`` of BASE has nothing to do with seed ``i`` of NEW; see ``_side_samples``).
    Where both sides' figure is infinite in a resample (a median of mostly failed queries on both)
    the difference is 0. ``level`` is the one the interval
    will be read at (it sets the small-sample widening of the seed part).
    """
    _check_settings(level, n_resamples)
    if not base or not new:
        raise ScrbenchError("a bootstrap difference needs at least one run on each side")
    chosen = _resolve_thresholds(thresholds)
    names = accuracy_figures(chosen)
    columns = None
    if figures is not None:
        unknown = sorted(set(figures) - set(names))
        if unknown:
            raise ScrbenchError(f"unknown bootstrap figure(s) {', '.join(unknown)}; known: {', '.join(names)}")
        columns = [i for i, name in enumerate(names) if name in set(figures)]
        names = [names[i] for i in columns]
    runs_b = [RunErrors.of(t, r, chosen) for t, r in base]
    runs_n = [RunErrors.of(t, r, chosen) for t, r in new]
    sizes = {len(x) for x in runs_b + runs_n}
    if 0 in sizes:
        return names, np.full((int(n_resamples), len(names)), np.nan)
    if paired and len(sizes) != 1:
        raise ScrbenchError(f"a paired bootstrap needs the same queries in every run, got sizes {sorted(sizes)}")
    rng = _rng(seed)
    largest = max(sizes)
    parts_b, parts_n = [], []
    for size in _blocks(int(n_resamples), largest):
        if paired:
            counts = draw_counts(_resample(rng, largest, size), largest)
            parts_b.append(np.stack([run.figures_of_counts(counts, columns) for run in runs_b], axis=1))
            parts_n.append(np.stack([run.figures_of_counts(counts, columns) for run in runs_n], axis=1))
        else:
            parts_b.append(np.stack([run.figures(_resample(rng, len(run), size), columns) for run in runs_b],
                                    axis=1))
            parts_n.append(np.stack([run.figures(_resample(rng, len(run), size), columns) for run in runs_n],
                                    axis=1))
    bounds = _feasible(names)
    side_b = np.clip(_side_samples(runs_b, np.concatenate(parts_b), rng, level, columns), *bounds)
    side_n = np.clip(_side_samples(runs_n, np.concatenate(parts_n), rng, level, columns), *bounds)
    with np.errstate(invalid="ignore"):
        delta = side_n - side_b
    return names, np.where(np.isnan(delta), 0.0, delta)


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
    figures)`` in ``names`` order), whether it was paired, and ``basis``, the sentence rows print."""

    names: list[str]
    samples: np.ndarray
    paired: bool
    basis: str

    def interval(self, figure: str, level: float = DEFAULT_LEVEL) -> tuple[float, float]:
        lo, hi = percentile_interval(self.samples[:, self.names.index(figure)], level)
        return float(lo), float(hi)

    def intervals(self, level: float = DEFAULT_LEVEL) -> dict[str, tuple[float, float]]:
        low, high = percentile_interval(self.samples, level)
        return {n: (float(lo), float(hi)) for n, lo, hi in zip(self.names, low, high, strict=True)}

    def to_bytes(self) -> bytes:
        """The distribution as bytes (a JSON line of names, pairing, basis and shape, then the samples
        as little-endian float64): what the store keeps of it (``ResultStore.store_derived``), read
        back bit for bit by ``from_bytes``."""
        samples = np.ascontiguousarray(self.samples, dtype="<f8")
        head = json.dumps({"names": list(self.names), "paired": bool(self.paired), "basis": self.basis,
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
            return cls([str(n) for n in meta["names"]], samples, bool(meta["paired"]), str(meta["basis"]))
        except (ValueError, KeyError, TypeError, RecursionError):  # RecursionError: JSON nested too deep
            return None


def query_difference(base: Sequence[pd.DataFrame], new: Sequence[pd.DataFrame], *, level: float = DEFAULT_LEVEL,
                     n_resamples: int = DEFAULT_RESAMPLES, seed: SeedLike = DEFAULT_SEED,
                     same_scene: bool = True, figures: Sequence[str] | None = None) -> RunDifference:
    """``difference_samples`` of stored runs, one per-query table (``frame_id``, ``t_err_m``,
    ``r_err_deg``, sorted by frame) per seed. Paired when every run holds the same frames of the same
    scene (``same_scene``: False when two runs of different scenes are compared); otherwise each run's
    queries are resampled on their own and the basis says so. ``figures``: only these (as
    ``difference_samples``)."""
    tables = [*base, *new]
    frames = [q["frame_id"].to_numpy(dtype=object) for q in tables]  # compared as arrays, not per element in Python
    paired = same_scene and bool(tables) and all(len(f) == len(frames[0]) and bool((f == frames[0]).all())
                                                 for f in frames[1:])
    names, samples = difference_samples([(q["t_err_m"].to_numpy(), q["r_err_deg"].to_numpy()) for q in base],
                                        [(q["t_err_m"].to_numpy(), q["r_err_deg"].to_numpy()) for q in new],
                                        paired=paired, level=level, n_resamples=n_resamples, seed=seed,
                                        figures=figures)
    sizes = sorted({len(q) for q in [*base, *new]})
    queries = f"{sizes[0]} queries" if len(sizes) == 1 else f"{sizes[0]}-{sizes[-1]} queries"
    kind = "paired bootstrap" if paired else "unpaired bootstrap (the runs' queries differ)"
    basis = f"{kind}, {queries}, {len(base)} vs {len(new)} seeds"
    if min(len(base), len(new)) == 1:
        basis += f" ({ONE_SEED_NOTE})"
    return RunDifference(names, samples, paired, basis)


def seed_difference_samples(base: Sequence[float], new: Sequence[float], *, n_resamples: int = DEFAULT_RESAMPLES,
                            seed: SeedLike = DEFAULT_SEED) -> np.ndarray:
    """``(resamples,)`` bootstrap of mean(NEW) - mean(BASE) for a figure a run has once, without
    per-query values (model size, mapping time): each side's seeds resampled on their own. With one
    seed a side contributes its value alone, so a deterministic figure (a size) gets a zero-width
    interval, which is what it has."""
    rng = _rng(seed)
    sides = []
    for values in (np.asarray(base, dtype=np.float64), np.asarray(new, dtype=np.float64)):
        if values.size == 0:
            raise ScrbenchError("a bootstrap difference needs at least one run on each side")
        weights = _multiplicities(rng, values.size, int(n_resamples)) / values.size
        sides.append(weights @ values)
    return sides[1] - sides[0]


def seeds_to_clear(half_width: float, room: float, n_seeds: int) -> int | None:
    """Seeds per side at which an interval of ``half_width`` around an estimate that lies ``room``
    inside (or outside) the line it must clear would clear it, if it narrows as 1 / sqrt(seeds)
    around the same estimate; None where no count would (the estimate sits on the line, or the
    interval has no width to lose). At least one more than ``n_seeds``: the data at hand did not."""
    if not (room > 0 and half_width > 0) or not (math.isfinite(room) and math.isfinite(half_width)):
        return None
    n = max(int(n_seeds), 1)
    return max(math.ceil(n * (half_width / room) ** 2), n + 1)
