"""p-values of interval decisions read off bootstrap samples, and the procedures that adjust a family of them.

``scrbench claims`` decides many things at once: every scene of an ``each`` claim and every pair of a
``best`` claim is one decision read from one interval. At 95 % each, the chance that at least one of
48 decisions is wrong is far above 5 %. So every decision gets a p-value, and the verdicts are read
again after a family-wide procedure (docs/claims.md, "Many claims at once"):

- ``holm`` (Holm 1979, step-down Bonferroni): controls the family-wise error rate, the chance that
  *any* decisive verdict of the family is wrong, under any dependence between the decisions;
- ``bh`` (Benjamini and Hochberg 1995, step-up): controls the false discovery rate, the expected share
  of wrong verdicts among the decisive ones; valid for independent or positively dependent decisions;
- ``none``: each decision at its own level (the verdicts of the intervals alone).

The p-value of a decision is read off the same bootstrap samples its interval comes from: twice the
share of samples that lie on the far side of (or on) the line the decision crosses, with the usual
+1 of a Monte Carlo p-value, ``2 (k + 1) / (N + 1)``, capped at 1. A central percentile interval at
level L excludes the line about when this p-value is below 1 - L, so ``none`` and the interval agree;
the +1 keeps a p-value from being 0 and makes it a little conservative. Its resolution is
``2 / (N + 1)``: with N resamples, a family needs ``N + 1 > 2 m / (1 - L)`` for Holm's first
threshold to be reachable (``holm_floor_ok``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: The procedures ``adjust`` knows, by the name the command line takes.
PROCEDURES = {"holm": "Holm (family-wise error rate)", "bh": "Benjamini-Hochberg (false discovery rate)",
              "none": "none (each decision at its own level)"}


def tail_p(count: int, n: int) -> float:
    """The two-sided Monte Carlo p-value of a line with ``count`` of ``n`` samples on its far side."""
    return min(1.0, 2.0 * (int(count) + 1) / (int(n) + 1))


def p_beyond(advantage: np.ndarray) -> float:
    """p-value of a one-line decision: ``advantage`` are the samples measured from the line, positive on
    the claim's side. The decision is the side the samples lie on; a sample on the line counts against
    either side (a strict exclusion)."""
    adv = np.asarray(advantage, dtype=float)
    adv = adv[~np.isnan(adv)]
    if adv.size == 0:
        return math.nan
    return min(tail_p(int(np.sum(adv <= 0)), adv.size), tail_p(int(np.sum(adv >= 0)), adv.size))


def p_within(samples: np.ndarray, margin: float) -> float:
    """p-value of a two-line decision (within ``[-margin, margin]`` or beyond it), ``samples`` measured
    from the band's centre: the smallest of the three decisions' p-values: inside (both tails outside
    the band small: two one-sided tests), above ``margin``, below ``-margin``."""
    s = np.asarray(samples, dtype=float)
    s = s[~np.isnan(s)]
    if s.size == 0 or not math.isfinite(margin):
        return math.nan
    n = s.size
    inside = tail_p(max(int(np.sum(s >= margin)), int(np.sum(s <= -margin))), n)
    above = tail_p(int(np.sum(s <= margin)), n)
    below = tail_p(int(np.sum(s >= -margin)), n)
    return min(inside, above, below)


def adjust(p_values: Sequence[float], procedure: str) -> list[float]:
    """``p_values`` adjusted by ``procedure`` over the family they form (NaN stays NaN and is not
    counted). Holm: the i-th smallest of m gets ``max_{j <= i} (m - j + 1) p_(j)``; BH: ``min_{j >= i}
    m p_(j) / j``; both capped at 1."""
    if procedure not in PROCEDURES:
        raise ValueError(f"unknown procedure {procedure!r}; known: {', '.join(PROCEDURES)}")
    p = np.asarray(list(p_values), dtype=float)
    out = np.full(p.shape, math.nan)
    idx = np.flatnonzero(~np.isnan(p))
    if procedure == "none" or idx.size == 0:
        out[idx] = p[idx]
        return [float(v) for v in out]
    m = idx.size
    order = idx[np.argsort(p[idx], kind="stable")]
    ranked = p[order]
    if procedure == "holm":
        scaled = np.maximum.accumulate(ranked * (m - np.arange(m)))
    else:
        scaled = np.minimum.accumulate((ranked * m / np.arange(1, m + 1))[::-1])[::-1]
    out[order] = np.minimum(scaled, 1.0)
    return [float(v) for v in out]


def holm_floor_ok(n_decisions: int, n_resamples: int, alpha: float) -> bool:
    """Whether the smallest p-value ``n_resamples`` can give (``2 / (N + 1)``) passes Holm's first
    threshold ``alpha / m``: if not, no decision of the family can be decisive under Holm."""
    return n_decisions == 0 or tail_p(0, n_resamples) < alpha / n_decisions
