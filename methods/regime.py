"""A run's regime and budget: did its head converge on its own mapping images, and how long did it train.

Why a check of the mapping, not of the queries: a verdict kept only for runs whose queries came out
well would select runs by their result and bias every comparison built on them. So the checks read
only what the head did on the mapping images it trained on (docs/profiles.md, "The regime check",
gives each threshold's origin):

- ``clamp_mid``: more than half of the sampled training rows are valid and reproject within the
  loss's tanh clamp at mid-training (``clamp_share_mid > 0.5``). ACE's clamp is a curriculum: wide
  early, narrow late. A row outside it sits where tanh is flat and gives almost no gradient, so a
  head with most rows outside the clamp at mid-training is gated by it, not taught.
- ``mapping_median``: the median reprojection residual of the un-augmented mapping images is at
  most one cell of the head's output grid (``mapping_median_cells <= 1``; 8 px at stride 8).
- ``mapping_inliers``: at least 30 % of those images' cells lie within the pose solver's inlier
  threshold (``mapping_inlier_share >= 0.3``).

The figures a method measures are a ``RegimeFigures`` (what ``Method.mapping_regime`` returns); the
runner adds the query figures shown beside the verdict (median inliers, share within 5 deg), which
are never part of it, and stores ``regime_record``'s dict as ``runs.extra["regime"]``. A method that
cannot measure them returns None: its regime is unknown (``ok`` null), never a pass.

A run's budget is a ``TrainingBudget`` (``Method.training_budget``), stored as
``runs.extra["budget"]``; ``scrbench.benchmark.results.regime`` compares budgets with the paper's
ratio (EGFS 20 epochs to ACE's 16 over the same buffer, a head of an ensemble counting singly).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from scrbench.errors import ScrbenchError

#: The checks, in the order they are reported: name -> (figure, comparison, threshold).
CHECKS: dict[str, tuple[str, str, float]] = {
    "clamp_mid": ("clamp_share_mid", ">", 0.5),
    "mapping_median": ("mapping_median_cells", "<=", 1.0),
    "mapping_inliers": ("mapping_inlier_share", ">=", 0.3),
}
#: The name in ``failed`` of a run that ended before its figures were measured.
INCOMPLETE = "incomplete"
#: Mapping images measured per head: evenly spaced over the mapping sequence, so the figures are
#: deterministic and cost a few backbone forwards, not a pass over every image.
MAPPING_IMAGES = 16
#: Buffer rows read for each clamp share (every ``len(buffer) // PROBE_ROWS``-th row).
PROBE_ROWS = 8192


def _share(name: str, value: Any) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not 0.0 <= float(value) <= 1.0:
        raise ScrbenchError(f"regime figure {name} is {value!r}; it must be a share in [0, 1] or None")
    return float(value)


def _length(name: str, value: Any) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or math.isnan(float(value)) or float(value) < 0:
        raise ScrbenchError(f"regime figure {name} is {value!r}; it must be a number >= 0 (inf allowed) or None")
    return float(value)


@dataclass(frozen=True)
class RegimeFigures:
    """What a method measured of its mapping (None: not measured). Shares are in [0, 1]; residuals
    are L1 pixels (ACE's training residual) in the images the head works at, and cells of its output
    grid; the inlier share uses the pose solver's test (Euclidean error within its threshold).
    An invalid prediction (ACE's validity: depth 0.1-1000 m, error under its limit) counts as an
    infinite residual, so a median is infinite when more than half the cells are invalid."""

    clamp_share_mid: float | None = None
    clamp_share_end: float | None = None
    clamp_px_mid: float | None = None        # the clamp's value (px) when the share was taken
    clamp_px_end: float | None = None
    mapping_median_px: float | None = None
    mapping_median_cells: float | None = None
    mapping_inlier_share: float | None = None
    mapping_valid_share: float | None = None
    inlier_threshold_px: float | None = None
    mapping_images: int = 0
    mapping_cells: int = 0
    heads: int = 1

    def __post_init__(self) -> None:
        for name in ("clamp_share_mid", "clamp_share_end", "mapping_inlier_share", "mapping_valid_share"):
            object.__setattr__(self, name, _share(name, getattr(self, name)))
        for name in ("clamp_px_mid", "clamp_px_end", "mapping_median_px", "mapping_median_cells",
                     "inlier_threshold_px"):
            object.__setattr__(self, name, _length(name, getattr(self, name)))

    def as_dict(self) -> dict[str, Any]:
        """The figures as JSON values (an infinite median is None; ``mapping_valid_share`` says why)."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in dataclasses.asdict(self).items()}


def clamp_share(errors: np.ndarray, valid: np.ndarray, tau: float) -> float:
    """Share of rows whose prediction is valid and reprojects within the clamp ``tau`` (``e < tau``):
    an invalid row is never inside the clamp."""
    errors, valid = np.asarray(errors, dtype=np.float64).ravel(), np.asarray(valid, dtype=bool).ravel()
    if errors.shape != valid.shape:
        raise ScrbenchError(f"clamp_share: {errors.size} errors for {valid.size} validity flags")
    if errors.size == 0:
        raise ScrbenchError("clamp_share: no rows to measure")
    return float(np.mean(valid & (errors < tau)))


def residual_figures(l1: np.ndarray, l2: np.ndarray, threshold_px: float, stride: int) -> dict[str, float]:
    """The mapping figures of pooled cells: median L1 residual (px and cells of ``stride`` px), the
    share with a Euclidean error within ``threshold_px`` and the share of valid cells. ``l1`` and
    ``l2`` hold +inf where a prediction is invalid. The median is the upper one (element n // 2 of the
    sorted residuals, as the scoring's medians: docs/scoring.md)."""
    l1 = np.asarray(l1, dtype=np.float64).ravel()
    l2 = np.asarray(l2, dtype=np.float64).ravel()
    if l1.shape != l2.shape:
        raise ScrbenchError(f"residual_figures: {l1.size} L1 residuals for {l2.size} Euclidean ones")
    if l1.size == 0:
        raise ScrbenchError("residual_figures: no cells to measure")
    if stride <= 0 or not threshold_px > 0:
        raise ScrbenchError(f"residual_figures: stride {stride} and threshold {threshold_px} must be > 0")
    l1 = np.where(np.isnan(l1), np.inf, l1)
    median = float(np.sort(l1)[l1.size // 2])
    return {"mapping_median_px": median, "mapping_median_cells": median / stride,
            "mapping_inlier_share": float(np.mean(l2 < threshold_px)),
            "mapping_valid_share": float(np.mean(np.isfinite(l1))), "mapping_cells": int(l1.size)}


def regime_frames(n_frames: int, k: int = MAPPING_IMAGES) -> list[int]:
    """Indices of ``k`` mapping frames evenly spaced over ``n_frames`` (all of them when fewer)."""
    if n_frames <= 0:
        return []
    return sorted({int(i) for i in np.linspace(0, n_frames - 1, min(k, n_frames)).round()})


def combine(heads: Sequence[RegimeFigures]) -> RegimeFigures:
    """An ensemble's figures: each the worst over its heads (lowest share, largest residual), so the
    ensemble is in regime only when every head is; a figure any head lacks is missing."""
    if not heads:
        raise ScrbenchError("combine: no heads")

    def worst(name: str, pick) -> float | None:
        values = [getattr(h, name) for h in heads]
        return None if any(v is None for v in values) else pick(values)

    lows = ("clamp_share_mid", "clamp_share_end", "mapping_inlier_share", "mapping_valid_share")
    highs = ("mapping_median_px", "mapping_median_cells")
    same = ("clamp_px_mid", "clamp_px_end", "inlier_threshold_px")
    return RegimeFigures(**{n: worst(n, min) for n in lows}, **{n: worst(n, max) for n in highs},
                         **{n: worst(n, max) for n in same},
                         mapping_images=sum(h.mapping_images for h in heads),
                         mapping_cells=sum(h.mapping_cells for h in heads), heads=sum(h.heads for h in heads))


def judge(figures: RegimeFigures) -> tuple[bool, list[str], list[str]]:
    """(ok, the checks failed, those of them failed because their figure is missing)."""
    failed, missing = [], []
    for name, (figure, op, threshold) in CHECKS.items():
        value = getattr(figures, figure)
        if value is None:
            failed.append(name)
            missing.append(name)
            continue
        passed = value > threshold if op == ">" else (value <= threshold if op == "<=" else value >= threshold)
        if not passed:
            failed.append(name)
    return not failed, failed, missing


def describe_checks() -> dict[str, str]:
    """name -> ``clamp_share_mid > 0.5``: what each check asks, as stored with every record."""
    return {name: f"{figure} {op} {threshold:g}" for name, (figure, op, threshold) in CHECKS.items()}


def query_figures(inliers: Sequence[int], r_err_deg: Sequence[float] | np.ndarray) -> dict[str, float | None]:
    """The queries' figures shown beside the verdict, never part of it: median inliers (upper
    median) and the share (%) of queries within 5 deg (a failed query, infinite error, is outside)."""
    inl = np.asarray(list(inliers), dtype=np.int64)
    r = np.asarray(r_err_deg, dtype=np.float64).ravel()
    return {"median_inliers": float(np.sort(inl)[inl.size // 2]) if inl.size else None,
            "within_5deg_pct": float(100.0 * np.mean(r < 5.0)) if r.size else None}


def regime_record(figures: RegimeFigures | None, note: str = "",
                  query: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """``runs.extra["regime"]``: ``ok`` (None: unknown), ``failed`` (the checks' names), ``note``, the
    figures, ``checks`` (what each asks) and ``query`` (shown beside it, not part of it)."""
    out: dict[str, Any]
    if figures is None:
        out = {"ok": None, "failed": [], "note": note or "the method reports no regime figures"}
    else:
        ok, failed, missing = judge(figures)
        notes = [note] if note else []
        if missing:
            notes.append("not measured: " + ", ".join(missing))
        if figures.mapping_median_px is not None and not math.isfinite(figures.mapping_median_px):
            notes.append("median residual infinite: more than half the cells' predictions are invalid")
        out = {"ok": ok, "failed": failed, "note": "; ".join(notes), **figures.as_dict()}
    out["checks"] = describe_checks()
    if query:
        out["query"] = dict(query)
    return out


def incomplete_record(reason: str, figures: RegimeFigures | None = None) -> dict[str, Any]:
    """The regime of a run that ended before it was measured (or scored): not ok, whatever figures
    exist kept beside ``failed`` = the checks they fail plus ``incomplete``."""
    out = regime_record(figures) if figures is not None else {"checks": describe_checks()}
    failed = [f for f in out.get("failed", []) if f != INCOMPLETE] + [INCOMPLETE]
    return {**out, "ok": False, "failed": failed, "note": reason}


@dataclass(frozen=True)
class TrainingBudget:
    """What a run's training cost, per head: ``schedule`` is whose paper budget its training follows
    (``ace``: one buffer, ACE's epochs; ``egfs``: EGFS's epochs in rounds), ``epochs`` its passes
    over the buffer, ``steps_per_head`` the optimisation steps one head took, ``heads`` the heads,
    ``presentations_per_frame`` the training samples a head drew per mapping frame of its own
    (steps x batch / frames), ``views_per_frame`` the augmented views its buffers held per mapping
    frame (every refill counted)."""

    schedule: str
    epochs: int
    steps_per_head: int
    heads: int
    presentations_per_frame: float
    views_per_frame: float
    batch_size: int
    buffer_size: int

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def combine_budgets(heads: Sequence[TrainingBudget]) -> TrainingBudget:
    """An ensemble's budget: ``heads`` counted, the per-head figures the mean over its heads (each
    head trains on its own cluster: its presentations per frame are per frame of that cluster)."""
    if not heads:
        raise ScrbenchError("combine_budgets: no heads")
    first = heads[0]
    return TrainingBudget(first.schedule, first.epochs, round(float(np.mean([h.steps_per_head for h in heads]))),
                          sum(h.heads for h in heads), float(np.mean([h.presentations_per_frame for h in heads])),
                          float(np.mean([h.views_per_frame for h in heads])), first.batch_size, first.buffer_size)
