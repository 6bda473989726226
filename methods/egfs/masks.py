"""EGFS's mask steps on one image: prompts from the error map, confidence refinement, quantile masks,
and the per-label statistics the benchmark reports.

Cell maps are (h, w) at the backbone's stride (cell (i, j) covers pixels [8i, 8i+8) x [8j, 8j+8));
pixel masks are (H, W) at the mapping image's size. ``fill_buffer`` samples cells by their centre
pixel, so a pixel mask decides cell by cell in the end.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from scrbench.datasets.labels import LABEL_NAMES

# q of the quantile-threshold baselines: named in the catalog, which the tables read without this module
from scrbench.methods.catalog import QUANTILES as QUANTILES


def select_prompts(errors: np.ndarray, pixels: np.ndarray, fraction: float,
                   image_shape: tuple[int, int] | None = None) -> np.ndarray:
    """The ``fraction`` lowest-error cells (of all cells in the image) as (P, 2) pixel x, y, best first.

    Cells with a non-finite error (invalid predictions) are never prompts, so an image whose head
    output is mostly invalid gets fewer prompts, not bad ones. Cells whose centre lies outside
    ``image_shape`` (the partial last row/column of the grid) are skipped.
    """
    errors = np.asarray(errors, dtype=np.float64)
    pix = np.asarray(pixels, dtype=np.float32).reshape(-1, 2)
    flat = errors.ravel()
    ok = np.isfinite(flat)
    if image_shape is not None:
        ok &= (pix[:, 0] < image_shape[1]) & (pix[:, 1] < image_shape[0])
    count = min(int(ok.sum()), max(1, math.ceil(fraction * flat.size)))
    if count <= 0:
        return np.zeros((0, 2), dtype=np.float32)
    candidates = np.flatnonzero(ok)
    order = candidates[np.argsort(flat[candidates], kind="stable")[:count]]
    return pix[order]


def cells_to_pixels(cells: np.ndarray, shape: tuple[int, int], stride: int = 8) -> np.ndarray:
    """Nearest upsampling of a cell map to an (H, W) pixel map."""
    up = np.repeat(np.repeat(np.asarray(cells), stride, axis=0), stride, axis=1)
    h, w = shape
    if up.shape[0] < h or up.shape[1] < w:
        up = np.pad(up, ((0, max(0, h - up.shape[0])), (0, max(0, w - up.shape[1]))), mode="edge")
    return up[:h, :w]


def confidence_threshold(confidence: np.ndarray, quantile: float = 0.5) -> float:
    """sigma: the image's ``quantile`` confidence over its cells (EGFS: the median)."""
    return float(np.quantile(np.asarray(confidence, dtype=np.float64), quantile))


def refine_mask(mask: np.ndarray, confidence: np.ndarray, stride: int = 8,
                quantile: float = 0.5) -> np.ndarray:
    """Drop the mask's pixels whose cell confidence is below sigma (that image's median confidence)."""
    sigma = confidence_threshold(confidence, quantile)
    keep = cells_to_pixels(np.asarray(confidence) >= sigma, mask.shape, stride)
    return mask & keep


def quantile_mask(errors: np.ndarray, q: float) -> np.ndarray:
    """The error-mask table's baseline: cells with r < Q_q(R), R being all of the image's cell errors
    (invalid cells count as larger than every valid one)."""
    errors = np.asarray(errors, dtype=np.float64)
    finite = np.isfinite(errors)
    if not finite.any():
        return np.zeros(errors.shape, dtype=bool)
    big = errors[finite].max() + 1.0
    filled = np.where(finite, errors, big)
    return (errors < np.quantile(filled, q)) & finite


def label_keep_fractions(mask: np.ndarray, labels: np.ndarray) -> dict[str, float]:
    """Fraction of each label class's pixels inside ``mask`` (labels resized nearest to the mask),
    plus "all"; classes absent from the image are left out."""
    if labels.shape != mask.shape:
        labels = cv2.resize(labels, (mask.shape[1], mask.shape[0]), interpolation=cv2.INTER_NEAREST)
    out = {"all": float(mask.mean())}
    for value, name in LABEL_NAMES.items():
        where = labels == value
        if where.any():
            out[name] = float(mask[where].mean())
    return out


def label_pixel_counts(mask: np.ndarray, labels: np.ndarray) -> dict[str, tuple[int, int]]:
    """Per class (kept pixels, class pixels), so fractions can be pooled over images correctly."""
    if labels.shape != mask.shape:
        labels = cv2.resize(labels, (mask.shape[1], mask.shape[0]), interpolation=cv2.INTER_NEAREST)
    out = {"all": (int(mask.sum()), int(mask.size))}
    for value, name in LABEL_NAMES.items():
        where = labels == value
        n = int(where.sum())
        if n:
            out[name] = (int(mask[where].sum()), n)
    return out
