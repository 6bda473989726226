"""The typed record that every method's estimates pass through on their way to the scorer and store.

Checking shapes, dtypes and ground-truth rotations here, once, means a runner bug (a transposed
array, an estimate list out of step with the frames) is a clear error at the boundary, not a silently
wrong median later.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from scrbench.benchmark.scoring.metrics import pose_errors, summarize
from scrbench.benchmark.scoring.thresholds import Threshold
from scrbench.datasets.poses import rigid_mask
from scrbench.errors import ScrbenchError


def _float_array(x: Any, shape_tail: tuple[int, ...], what: str) -> np.ndarray:
    a = np.asarray(x)
    if a.dtype.kind not in "fiu":
        raise ScrbenchError(f"QueryResults: {what} must be numeric, got dtype {a.dtype}")
    a = a.astype(np.float64, copy=False)
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail:
        want = "(N, " + ", ".join(map(str, shape_tail)) + ")" if shape_tail else "(N,)"
        raise ScrbenchError(f"QueryResults: {what} must have shape {want}, got {a.shape}")
    return a


@dataclass
class QueryResults:
    """Per-query estimates of one run, aligned with ``frame_ids``.

    ``est_c2w`` rows of NaN are failed queries; ``gt_c2w`` must be finite rotations + translations.
    ``inliers`` are integer counts, ``seconds`` the localization time per query. ``dcre_mean_px`` and
    ``dcre_max_px`` (``scoring.dcre``) are the mean and max dense correspondence reprojection error
    in pixels, None for a run scored without depth (NaN for a query without valid depth, +inf for a
    failed one): optional, because only scenes with depth maps have them.
    """

    frame_ids: list[str]
    est_c2w: np.ndarray
    gt_c2w: np.ndarray
    inliers: np.ndarray
    seconds: np.ndarray
    dcre_mean_px: np.ndarray | None = None
    dcre_max_px: np.ndarray | None = None
    _errors: tuple[np.ndarray, np.ndarray] | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.frame_ids = [str(f) for f in self.frame_ids]
        n = len(self.frame_ids)
        if len(set(self.frame_ids)) != n:
            seen: set[str] = set()
            dup = next(f for f in self.frame_ids if f in seen or seen.add(f))  # type: ignore[func-returns-value]
            raise ScrbenchError(f"QueryResults: duplicate frame id {dup!r}")
        self.est_c2w = _float_array(self.est_c2w, (4, 4), "est_c2w")
        self.gt_c2w = _float_array(self.gt_c2w, (4, 4), "gt_c2w")
        inl = np.asarray(self.inliers)
        if inl.dtype.kind == "f" and np.all(np.isfinite(inl)) and np.all(inl == np.round(inl)):
            inl = inl.astype(np.int64)
        if inl.dtype.kind not in "iu" or inl.ndim != 1:
            raise ScrbenchError(f"QueryResults: inliers must be a 1-D integer array, got {inl.dtype} {inl.shape}")
        self.inliers = inl.astype(np.int64, copy=False)
        self.seconds = _float_array(self.seconds, (), "seconds")
        if (self.dcre_mean_px is None) != (self.dcre_max_px is None):
            raise ScrbenchError("QueryResults: dcre_mean_px and dcre_max_px come together (both or neither)")
        dcre: tuple[tuple[str, np.ndarray], ...] = ()
        if self.dcre_mean_px is not None and self.dcre_max_px is not None:
            self.dcre_mean_px = _float_array(self.dcre_mean_px, (), "dcre_mean_px")
            self.dcre_max_px = _float_array(self.dcre_max_px, (), "dcre_max_px")
            dcre = (("dcre_mean_px", self.dcre_mean_px), ("dcre_max_px", self.dcre_max_px))
        for what, arr in (("est_c2w", self.est_c2w), ("gt_c2w", self.gt_c2w),
                          ("inliers", self.inliers), ("seconds", self.seconds), *dcre):
            if len(arr) != n:
                raise ScrbenchError(f"QueryResults: {n} frame ids but {len(arr)} rows in {what}")
        self._check_gt()
        self._check_est()

    def _check_gt(self) -> None:
        bad = ~rigid_mask(self.gt_c2w)
        if bad.any():
            i = int(np.argmax(bad))
            T = self.gt_c2w[i]
            if not np.isfinite(T).all():
                raise ScrbenchError(f"QueryResults: ground-truth pose of {self.frame_ids[i]!r} is not finite")
            R = T[:3, :3]
            raise ScrbenchError(
                f"QueryResults: ground-truth pose of {self.frame_ids[i]!r} is not a rigid transform "
                f"(max |R^T R - I| = {np.abs(R.T @ R - np.eye(3)).max():.2g}, det = {np.linalg.det(R):.4g})")

    def _check_est(self) -> None:
        finite = np.isfinite(self.est_c2w)
        partial = finite.any(axis=(1, 2)) & ~finite.all(axis=(1, 2))
        if partial.any():
            raise ScrbenchError(
                f"QueryResults: estimate of {self.frame_ids[int(np.argmax(partial))]!r} is partly NaN/inf "
                "(a failed query must be all NaN)"
            )

    def __len__(self) -> int:
        return len(self.frame_ids)

    @property
    def failed(self) -> np.ndarray:
        """Boolean mask of the queries without an estimate."""
        return ~np.isfinite(self.est_c2w).all(axis=(1, 2))

    def errors(self) -> tuple[np.ndarray, np.ndarray]:
        """(translation error in m, rotation error in deg) per query; failures are +inf."""
        if self._errors is None:
            self._errors = pose_errors(self.est_c2w, self.gt_c2w)
        return self._errors

    @property
    def has_dcre(self) -> bool:
        return self.dcre_max_px is not None

    def dcre_columns(self) -> tuple[np.ndarray, np.ndarray]:
        """(mean, max) DCRE per query in px; all NaN when the run has none (the store's NULL)."""
        if self.dcre_mean_px is None or self.dcre_max_px is None:
            nan = np.full(len(self), np.nan)
            return nan, nan
        return self.dcre_mean_px, self.dcre_max_px

    def summary(self, thresholds: Iterable[Threshold | str] | None = None) -> dict[str, float]:
        t, r = self.errors()
        return summarize(t, r, self.seconds, thresholds)

    @classmethod
    def from_estimates(cls, frame_ids: Sequence[str], gt_c2w: np.ndarray, estimates: Sequence[Any]) -> QueryResults:
        """The one conversion from estimates to the scorer's record, for methods' estimates and
        imported poses alike: objects with ``frame_id``, ``cam_to_world`` (None = failed), ``inliers``
        and ``seconds`` (``scrbench.methods.base.Estimate``; duck-typed so scoring does not import
        methods), matched to ``frame_ids`` by id. A frame without an estimate, and an estimate that is
        not a finite rigid transform (NaN, inf, a scaled or reflected rotation), count as failed
        queries: scoring them would give a meaningless error for a pose that does not exist. Two
        estimates for one frame, or one for an unknown frame, are errors."""
        by_id = {}
        for e in estimates:
            if e.frame_id in by_id:
                raise ScrbenchError(f"QueryResults: two estimates for frame {e.frame_id!r}")
            by_id[e.frame_id] = e
        extra = sorted(set(by_id) - set(frame_ids))
        if extra:
            raise ScrbenchError(f"QueryResults: estimate for unknown frame {extra[0]!r}")
        index = {fid: i for i, fid in enumerate(frame_ids)}
        chosen = list(by_id.values())
        poses = np.full((len(chosen), 4, 4), np.nan)
        for row, e in enumerate(chosen):
            if e.cam_to_world is not None and np.shape(e.cam_to_world) == (4, 4):
                poses[row] = e.cam_to_world
        return cls.from_arrays(frame_ids, gt_c2w, np.array([index[e.frame_id] for e in chosen], dtype=np.int64),
                               poses, np.array([int(e.inliers) for e in chosen], dtype=np.int64),
                               np.array([float(e.seconds) for e in chosen], dtype=np.float64))

    @classmethod
    def from_arrays(cls, frame_ids: Sequence[str], gt_c2w: np.ndarray, rows: np.ndarray, est_c2w: np.ndarray,
                    inliers: np.ndarray, seconds: np.ndarray) -> QueryResults:
        """``from_estimates`` on columns: estimate ``k`` (pose ``est_c2w[k]``, NaN = failed) is of frame
        ``frame_ids[rows[k]]``; frames no row names failed, as does a pose that is not a finite rigid
        transform. Vectorised: a file of 5,000 estimates converts in a millisecond."""
        n = len(frame_ids)
        rows = np.asarray(rows, dtype=np.int64)
        est = np.full((n, 4, 4), np.nan)
        est[rows] = est_c2w
        est[~rigid_mask(est)] = np.nan  # NaN rows are not rigid either: they stay failed
        inl = np.zeros(n, dtype=np.int64)
        inl[rows] = inliers
        sec = np.zeros(n)
        sec[rows] = seconds
        return cls(list(frame_ids), est, np.asarray(gt_c2w, dtype=np.float64), inl, sec)
