"""DCRE, the dense correspondence reprojection error ("On the Limits of Pseudo Ground Truth", ICCV 2021).

A pose error in cm and degrees says little about how wrong an image looks; DCRE measures it in the
image: the query's depth map is back-projected with the ground-truth pose, the 3D points are
re-projected with the estimated pose, and the per-pixel distances between the two positions are
reduced to their mean and their max, in pixels of the RGB image. Recall is the share of queries
whose max DCRE is under a pixel threshold: 10 px for a 640 px wide image by default, scaled with the
image width (the same tolerance, as a fraction of the image, at any resolution).

Conventions (the release's, docs/scoring.md): depth in metres, valid in [0.3 m, 10 m]; the depth
map is aligned with the RGB image (the ACE layout stores it at the RGB image's size; 7-Scenes' own
depth is registered to the RGB camera by ``scrbench prepare 7scenes --depth --calibrated-poses`` or
with ``--poses``), so its pixels use the frame's K, principal point included (the release assumes
the image centre, which is what 7-Scenes' and 12-Scenes' K hold). A failed query has an infinite
DCRE (it fails every threshold); a query whose depth map holds no valid pixel has none (NaN) and
counts as not recalled.

Numerics: per query, the rigid transform ``T = est_c2w^-1 @ gt_c2w`` maps ground-truth camera
coordinates to estimated camera coordinates, so the reprojection is one 3x3 multiply-add per point.
A point that lands behind the estimated camera (z <= 0) has no image position: its error is infinite,
as is the query's max then.

Bounds: before any map is decoded, every query's depth header is checked against its image as
``scrbench check`` does (``datasets.check.inspect_map``: another size or bit depth is refused naming
the file), and a map above ``MAX_DEPTH_PIXELS`` is refused. A map is then reprojected
``CHUNK_PIXELS`` points at a time, so the memory of one query is its decoded map (4 bytes a pixel)
plus under 100 MB, whatever its size (two 8000x6000 maps took 7.3 GB when the whole map was one
array of points).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

from scrbench.benchmark.scoring.metrics import upper_median
from scrbench.datasets.ace_layout import image_size
from scrbench.datasets.check import inspect_map
from scrbench.datasets.images import load_depth
from scrbench.datasets.poses import invert_pose
from scrbench.errors import DataError

MIN_DEPTH_M = 0.3
MAX_DEPTH_M = 10.0
#: The default recall threshold: this many pixels of an image ``REFERENCE_WIDTH_PX`` wide.
DEFAULT_THRESHOLD_PX = 10.0
REFERENCE_WIDTH_PX = 640.0
#: The largest depth map DCRE reads: 100 megapixels (12,000 x 8,000); decoded, 400 MB of float32.
MAX_DEPTH_PIXELS = 100_000_000
#: Depth pixels reprojected at a time: about 160 bytes of temporaries each, so at most ~85 MB per query
#: beyond the decoded map (measured with tracemalloc on a 4000x3000 map, docs/measurements.md).
CHUNK_PIXELS = 1 << 19


def threshold_px(width: float, at_reference: float = DEFAULT_THRESHOLD_PX) -> float:
    """The pixel threshold for an image ``width`` px wide: ``at_reference`` px at 640 px, scaled."""
    return float(at_reference) * float(width) / REFERENCE_WIDTH_PX


def recall_key(at_reference: float = DEFAULT_THRESHOLD_PX) -> str:
    """``recall_dcre_10px_pct``: the summary figure of the recall at a threshold (named at 640 px)."""
    return f"recall_dcre_{at_reference:g}px_pct".replace(".", "p")


def dcre(depth_m: np.ndarray, K: np.ndarray, gt_c2w: np.ndarray, est_c2w: np.ndarray,
         stride: int = 1) -> tuple[float, float]:
    """(mean, max) DCRE in px of one query: ``depth_m`` (H x W metres, aligned with the image of ``K``),
    the ground-truth and the estimated camera-to-world poses. ``stride`` > 1 uses every stride-th
    pixel in each direction (faster, and the max can only be smaller). NaN when no pixel has a valid
    depth; inf for a failed (non-finite) estimate."""
    if not np.isfinite(est_c2w).all():
        return np.inf, np.inf
    depth = np.asarray(depth_m)[::stride, ::stride]  # a view: no copy of the whole map
    fx, fy, cx, cy, skew = K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]
    # ground-truth camera -> world -> estimated camera, in one transform
    T = invert_pose(np.asarray(est_c2w, dtype=np.float64)) @ np.asarray(gt_c2w, dtype=np.float64)
    total, count, top = 0.0, 0, -np.inf
    band = max(1, CHUNK_PIXELS // max(1, depth.shape[1]))  # rows per chunk
    for first in range(0, depth.shape[0], band):
        block = np.asarray(depth[first:first + band], dtype=np.float64)
        rows, cols = np.nonzero((block >= MIN_DEPTH_M) & (block <= MAX_DEPTH_M))
        if not len(rows):
            continue
        z = block[rows, cols]
        # pixel centres of the sampled pixels, in the full image's coordinates
        u = (cols * stride + 0.5).astype(np.float64)
        v = ((rows + first) * stride + 0.5).astype(np.float64)
        # back-project: camera coordinates under the ground-truth pose
        y_cam = (v - cy) / fy * z
        x_cam = ((u - cx) - skew * (y_cam / z)) / fx * z
        moved = T[:3, :3] @ np.stack([x_cam, y_cam, z]) + T[:3, 3:4]  # 3 x N, in the estimated camera
        zs = moved[2]
        front = zs > 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            pu = fx * moved[0] / zs + skew * moved[1] / zs + cx
            pv = fy * moved[1] / zs + cy
            err = np.hypot(pu - u, pv - v)
        err = np.where(front, err, np.inf)  # behind the estimated camera: no position in its image
        total += float(err.sum())
        count += len(err)
        top = max(top, float(err.max()))
    if not count:
        return np.nan, np.nan
    return total / count, top


def dcre_per_query(depths: list[Callable[[], np.ndarray] | None], Ks: list[np.ndarray], gt_c2w: np.ndarray,
                   est_c2w: np.ndarray, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(mean, max) arrays over queries; ``depths[i]`` loads query i's depth map (None: it has none, NaN).
    A failed query is not loaded at all (its DCRE is inf)."""
    n = len(Ks)
    mean, top = np.full(n, np.nan), np.full(n, np.nan)
    for i in range(n):
        if not np.isfinite(est_c2w[i]).all():
            mean[i] = top[i] = np.inf
            continue
        load = depths[i]
        if load is None:
            continue
        mean[i], top[i] = dcre(load(), Ks[i], gt_c2w[i], est_c2w[i], stride)
    return mean, top


def dcre_summary(mean_px: np.ndarray, max_px: np.ndarray, widths: np.ndarray,
                 at_reference: float = DEFAULT_THRESHOLD_PX) -> dict[str, float]:
    """The DCRE figures of a run: recall at the threshold (``recall_dcre_10px_pct``: the share of queries
    whose max DCRE is under ``threshold_px`` of their own image width; NaN counts as not recalled) and
    the upper medians of the max and mean DCRE (NaN and failures sort last, as infinite)."""

    mean_px, max_px = np.asarray(mean_px, dtype=np.float64), np.asarray(max_px, dtype=np.float64)
    limits = np.array([threshold_px(w, at_reference) for w in widths], dtype=np.float64)
    n = len(max_px)
    under = np.nan_to_num(max_px, nan=np.inf) < limits
    return {
        recall_key(at_reference): 100.0 * float(np.count_nonzero(under)) / n if n else float("nan"),
        "median_dcre_max_px": upper_median(max_px),
        "median_dcre_mean_px": upper_median(mean_px),
    }


def scene_dcre(scene, results, stride: int = 1,
               where: str | Path | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, max, image widths) per query of ``results`` on ``scene`` (a ``datasets.scene.Scene``) from
    the queries' depth maps; a DataError naming ``where`` (the poses file) when the scene has no depth."""

    frames = {f.id: f for f in scene.queries}
    queries = [frames[fid] for fid in results.frame_ids]
    if not any(f.depth is not None for f in queries):
        raise DataError(where if where is not None else scene.root,
                        f"DCRE needs depth maps, and scene {scene.name!r} has none (prepare it with --depth; "
                        "7-Scenes: scrbench prepare 7scenes --depth --calibrated-poses)")
    sizes = [image_size(f.image) for f in queries]
    for frame, (width, height) in zip(queries, sizes, strict=True):  # every header before any decoding
        if frame.depth is None:
            continue
        problem = inspect_map("depth", frame.depth, (width, height))
        if problem is not None:
            raise problem
        if width * height > MAX_DEPTH_PIXELS:
            raise DataError(frame.depth, f"depth map is {width}x{height}, above the {MAX_DEPTH_PIXELS:,} pixels "
                                         "DCRE reads (scoring.dcre.MAX_DEPTH_PIXELS)")
    depths: list[Callable[[], np.ndarray] | None] = [
        partial(load_depth, f.depth) if f.depth is not None else None for f in queries]
    mean, top = dcre_per_query(depths, [f.K for f in queries], results.gt_c2w, results.est_c2w, stride)
    widths = np.array([w for w, _ in sizes], dtype=np.float64)
    return mean, top, widths
