"""What the bootstrap resamples: whole sequences, or blocks of consecutive frames within each sequence.

Why: the test queries of 7-Scenes, 12-Scenes, Cambridge, Indoor6 and KITTI are video. Neighbouring
frames have alike errors (the per-query difference of two published 7-Scenes methods has a median
lag-1 autocorrelation of 0.70), so a bootstrap that draws single queries treats a few hundred
correlated frames as a few hundred independent ones and its 95 % intervals cover far less than 95 %.
The one rule here (docs/scoring.md, "Intervals on video"):

- a scene with at least ``WHOLE_SEQUENCES`` sequences: whole sequences are drawn with replacement
  (the cluster bootstrap; a resample's query count then varies, and the figures are taken over what
  was drawn);
- otherwise, within each sequence, a circular block bootstrap (Politis & Romano 1992): blocks of
  ``block`` consecutive frames starting anywhere in the sequence (wrapping at its end) until the
  sequence's length is filled, so every resample keeps each sequence's frame count. The block length
  is chosen from the data by the automatic rule of Politis & White (2004) with the correction of
  Patton, Politis & White (2009) for the circular bootstrap, applied to the per-query series the
  caller gives (the compare and claims series: the paired difference of the two sides'
  error ranks), the autocovariances pooled over the sequences. Without autocorrelation the rule
  gives 1, which is the ordinary bootstrap of queries, stratified by sequence;
- fewer than ``MIN_BLOCKS`` units in all (blocks, or sequences) is too little to resample: the
  plan says ``too_few`` and a verdict is inconclusive, "too few blocks".

Paired use: one plan and one draw serve every run of both sides (the runs hold the same frames), so
the pairing over queries is kept. Draws are vectorised (one ``(resamples, frames)`` index matrix per
sequence, or a ``(resamples, sequences)`` multiplicity matrix), no Python loop per resample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from scrbench.datasets.sequences import FrameSequences, frame_sequences

#: Fewer resampling units (blocks or sequences) than this: "too few blocks", no verdict.
MIN_BLOCKS = 10
#: Sequences from which whole sequences are resampled. The issue's "say 8" would leave 8 or 9 units,
#: under ``MIN_BLOCKS``; blocks within sequences give more units and stay valid there.
WHOLE_SEQUENCES = MIN_BLOCKS


def _flat_top(t: np.ndarray) -> np.ndarray:
    """The trapezoidal flat-top lag window of Politis & Romano (1995): 1 up to |t| = 1/2, then down
    to 0 at |t| = 1."""
    a = np.abs(t)
    return np.where(a <= 0.5, 1.0, np.where(a <= 1.0, 2.0 * (1.0 - a), 0.0))


def politis_white_block(parts: Sequence[np.ndarray]) -> float:
    """The automatic block length of the circular block bootstrap for the mean of a series
    (Politis & White 2004, corrected by Patton, Politis & White 2009), from ``parts``: one series per
    sequence, their autocovariances pooled (each demeaned within its sequence, summed over lags that
    stay inside a sequence). At least 1, at most ``min(3 sqrt(n), n / 3)``.

    The rule: the autocorrelations are significant at lag k when above ``1.96 sqrt(log10(n) / n)``;
    ``m`` is the smallest lag after which ``K_n = max(5, sqrt(log10 n))`` lags in a row are not; the
    flat-top window of width ``M = 2 m`` estimates ``G = sum lambda(k/M) |k| R(k)`` and the long-run
    variance ``g = sum lambda(k/M) R(k)``; ``b = (2 G^2 / D)^(1/3) n^(1/3)`` with ``D = 4/3 g^2``."""
    xs = [np.asarray(p, dtype=np.float64) for p in parts if len(p)]
    xs = [x - x.mean() for x in xs]
    n = sum(x.size for x in xs)
    if n < 4:
        return 1.0
    r0 = sum(float(x @ x) for x in xs) / n
    if not r0 > 0 or not math.isfinite(r0):
        return 1.0
    kn = max(5, math.ceil(math.sqrt(math.log10(n))))
    mmax = math.ceil(math.sqrt(n)) + kn
    bmax = math.ceil(min(3.0 * math.sqrt(n), n / 3.0))
    acov = np.array([sum(float(x[: x.size - k] @ x[k:]) for x in xs if x.size > k) / n for k in range(mmax + 1)])
    rho = acov[1:] / r0  # lags 1 .. mmax
    quiet = np.abs(rho) < 1.96 * math.sqrt(math.log10(n) / n)
    mhat = next((m for m in range(mmax - kn + 1) if quiet[m: m + kn].all()), None)
    if mhat is None:  # never kn quiet lags in a row: the last significant lag
        mhat = int(np.flatnonzero(~quiet)[-1]) + 1
    width = min(2 * mhat, mmax)
    if width == 0:
        return 1.0
    k = np.arange(-width, width + 1)
    lam = _flat_top(k / width)
    r = acov[np.abs(k)]
    g_sum = float((lam * np.abs(k) * r).sum())
    long_run = float((lam * r).sum())
    if long_run <= 0 or g_sum == 0:
        return 1.0
    b = (2.0 * g_sum**2 / (4.0 / 3.0 * long_run**2)) ** (1.0 / 3.0) * n ** (1.0 / 3.0)
    return float(min(max(b, 1.0), bmax))


@dataclass(frozen=True)
class Resampling:
    """How one set of queries is resampled (module docstring): per sequence, its frames' indices in
    frame order (``runs``), the unit (``"sequences"`` or ``"blocks"``), the block length and how the
    sequences were found (``source``, ``known``: the frame names said)."""

    n: int
    runs: tuple[np.ndarray, ...]
    unit: str
    block: int
    source: str
    known: bool

    @property
    def n_units(self) -> int:
        """Resampling units in all: sequences, or blocks (``ceil(length / block)`` per sequence)."""
        if self.unit == "sequences":
            return len(self.runs)
        return sum(-(-r.size // min(self.block, r.size)) for r in self.runs if r.size)

    @property
    def too_few(self) -> bool:
        return self.n_units < MIN_BLOCKS

    @property
    def varies(self) -> bool:
        """Whether a resample's query count varies (whole sequences of unequal lengths)."""
        return self.unit == "sequences" and len({r.size for r in self.runs}) > 1

    def describe(self) -> str:
        """The resampling unit, as a verdict's basis names it."""
        if self.unit == "sequences":
            return f"whole sequences resampled ({len(self.runs)}; {self.source})"
        what = "single frames" if self.block == 1 else f"blocks of {self.block} consecutive frames"
        text = (f"{what} within each sequence ({self.n_units} blocks; {self.source}; "
                f"block length by Politis-White 2004/2009)")
        return text + (f"; too few blocks (under {MIN_BLOCKS})" if self.too_few else "")

    def counts(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """``(n + 1, size)`` draw counts of ``size`` resamples (``bootstrap.draw_counts``' layout: one row
        per query and a last row of zeros)."""
        dtype = np.int32 if self.n > np.iinfo(np.int16).max else np.int16
        if self.unit == "sequences":
            out = np.zeros((self.n + 1, size), dtype=dtype)
            s = len(self.runs)
            picks = rng.integers(0, s, size=(size, s)) + (np.arange(size) * s)[:, None]
            mult = np.bincount(picks.ravel(), minlength=size * s).reshape(size, s).T.astype(dtype)  # (seqs, size)
            for i, run in enumerate(self.runs):
                out[run] = mult[i]
            return out
        idx = np.empty((size, self.n), dtype=np.int64)  # query indices, one resample per row
        if len(self.runs) == 1 and self.block == 1:  # single frames of one sequence: a plain draw
            idx[:] = self.runs[0][rng.integers(0, self.n, size=(size, self.n))]
        else:
            at = 0
            for run in self.runs:
                length = run.size
                block = min(self.block, length)
                k = -(-length // block)
                starts = rng.integers(0, length, size=(size, k, 1))
                pos = run.take(starts + np.arange(block), mode="wrap")  # circular: wraps at the sequence's end
                idx[:, at: at + length] = pos.reshape(size, k * block)[:, :length]
                at += length
        idx *= size
        idx += np.arange(size, dtype=np.int64)[:, None]
        out = np.bincount(idx.ravel(), minlength=size * (self.n + 1)).reshape(self.n + 1, size).astype(dtype)
        return out


def plan(frame_ids: Sequence[str] | np.ndarray | None, n: int, series: np.ndarray | None = None) -> Resampling:
    """The resampling of ``n`` queries named ``frame_ids`` (None: one sequence in table order), the
    block length chosen on ``series`` (one value per query, in the same order; None or a series
    without variance: 1)."""
    if frame_ids is None:
        seqs = FrameSequences(np.zeros(n, dtype=np.int64), np.arange(n, dtype=np.int64),
                              "no frame names: one sequence in table order", False)
    else:
        seqs = frame_sequences(frame_ids)
        if seqs.labels.size != n:
            raise ValueError(f"{seqs.labels.size} frame names for {n} queries")
    runs = tuple(seqs.runs())
    if len(runs) >= WHOLE_SEQUENCES:
        return Resampling(n, runs, "sequences", 0, seqs.source, seqs.known)
    block = 1
    if series is not None and n:
        values = np.asarray(series, dtype=np.float64)
        block = max(1, math.ceil(politis_white_block([values[r] for r in runs]) - 1e-9))
    return Resampling(n, runs, "blocks", block, seqs.source, seqs.known)


def rank_series(*columns: np.ndarray) -> np.ndarray:
    """The mean over ``columns`` (errors; +inf for a failure) of each query's rank within its column,
    scaled to 0-1 (ties get their average rank, so a run of failures is flat, not a ramp): the
    per-query series the block length is chosen on. Ranks, because errors span orders of magnitude
    and failures are infinite."""
    out = np.zeros(columns[0].size if columns else 0)
    for col in columns:
        x = np.where(np.isnan(col), np.inf, np.asarray(col, dtype=np.float64))
        s = np.sort(x)
        out += (np.searchsorted(s, x, "left") + np.searchsorted(s, x, "right") - 1) / 2.0 / max(x.size - 1, 1)
    return out / max(len(columns), 1)
