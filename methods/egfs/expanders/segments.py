"""The weight-free expander: an over-segmentation of the image, the mask being the segments that hold
a prompt.

SAM grows a prompt into the object under it. Without its weights we approximate "the object" by an
over-segmentation: SLIC superpixels over CIELab (our own vectorised, grid-local implementation, since
``cv2.ximgproc`` is absent from the headless OpenCV wheels), optionally merged into larger regions by
Felzenszwalb-Huttenlocher's graph criterion on the superpixel adjacency graph. A segment is kept when
it holds at least ``min_prompts`` prompts; only its pixels connected to a prompt are kept, so a segment
split into pieces does not drag a far-away piece into the mask. A few tens of milliseconds per
240 x 320 image on one core (SLIC runs on the image resized to about 64 pixels per superpixel);
the segmentation of an image is cached (it does not change between rounds): in memory, and in the
suite's ``ResultCache`` when the method was given one, so other methods and seeds reuse it.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from scrbench.methods.common.cache import ResultCache
from scrbench.methods.egfs.expanders.base import EXPANDERS, ImageCache, MaskExpander, points_to_pixels, to_rgb


def slic_lab(image: np.ndarray, n_segments: int = 300, compactness: float = 10.0,
             iterations: int = 5) -> np.ndarray:
    """SLIC superpixels (Achanta et al. 2012) over CIELab; returns (H, W) int32 labels in [0, K).

    Every pixel only looks at the 3 x 3 seeds around its initial grid cell, which is SLIC's 2S x 2S
    search window, evaluated for all pixels at once. ``compactness`` weighs spatial distance (in units
    of the grid step S) against Lab distance (0..255 scale), as in the paper.
    """
    rgb = to_rgb(image)
    h, w = rgb.shape[:2]
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32).reshape(-1, 3)
    step = max(1.0, math.sqrt(h * w / max(1, n_segments)))
    gy, gx = max(1, round(h / step)), max(1, round(w / step))
    sy, sx = h / gy, w / gx
    # Seeds at grid-cell centres.
    cy = (np.arange(gy, dtype=np.float32) + 0.5) * sy
    cx = (np.arange(gx, dtype=np.float32) + 0.5) * sx
    seed_y, seed_x = np.meshgrid(cy, cx, indexing="ij")
    seed_y, seed_x = seed_y.ravel(), seed_x.ravel()
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    ys, xs = ys.ravel(), xs.ravel()
    seed_lab = lab[(seed_y.astype(np.int64) * w + seed_x.astype(np.int64))].copy()
    # The 9 candidate seeds of every pixel (duplicates at the border are harmless).
    iy = np.minimum((ys / sy).astype(np.int64), gy - 1)
    ix = np.minimum((xs / sx).astype(np.int64), gx - 1)
    cand = []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            cand.append(np.clip(iy + dy, 0, gy - 1) * gx + np.clip(ix + dx, 0, gx - 1))
    candidates = np.stack(cand, axis=1)  # (N, 9)
    spatial = np.float32((compactness / ((sy + sx) / 2)) ** 2)
    k = gy * gx
    labels = candidates[:, 4]
    rows = np.arange(len(ys))
    for _ in range(max(1, iterations)):
        d = ((lab[:, None, :] - seed_lab[candidates]) ** 2).sum(axis=2)
        d += spatial * ((ys[:, None] - seed_y[candidates]) ** 2 + (xs[:, None] - seed_x[candidates]) ** 2)
        labels = candidates[rows, np.argmin(d, axis=1)]
        counts = np.bincount(labels, minlength=k).astype(np.float32)
        filled = counts > 0
        for ch in range(3):
            seed_lab[filled, ch] = (np.bincount(labels, weights=lab[:, ch], minlength=k)[filled]
                                    / counts[filled])
        seed_y[filled] = np.bincount(labels, weights=ys, minlength=k)[filled] / counts[filled]
        seed_x[filled] = np.bincount(labels, weights=xs, minlength=k)[filled] / counts[filled]
    # Compact ids.
    _, labels = np.unique(labels, return_inverse=True)
    return labels.reshape(h, w).astype(np.int32)


def merge_regions(image: np.ndarray, labels: np.ndarray, scale: float) -> np.ndarray:
    """Felzenszwalb-Huttenlocher merging on the region adjacency graph of ``labels``.

    Edge weight: Lab distance of the two regions' mean colours. Two components merge when the edge is
    no heavier than either one's internal difference plus ``scale / size`` (size in regions), so
    uniform areas (a wall, the sky, a car body) become one segment while strong edges survive.
    """
    if scale <= 0:
        return labels
    rgb = to_rgb(image)
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32).reshape(-1, 3)
    flat = labels.ravel()
    n = int(flat.max()) + 1
    counts = np.bincount(flat, minlength=n).astype(np.float32)
    means: np.ndarray = np.stack([np.bincount(flat, weights=lab[:, c], minlength=n) for c in range(3)], 1)
    means /= np.maximum(counts, 1)[:, None]
    pairs = np.concatenate([
        np.stack([labels[:, :-1].ravel(), labels[:, 1:].ravel()], 1),
        np.stack([labels[:-1, :].ravel(), labels[1:, :].ravel()], 1),
    ])
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    pairs = np.unique(np.sort(pairs, axis=1), axis=0)
    weights = np.linalg.norm(means[pairs[:, 0]] - means[pairs[:, 1]], axis=1)
    order = np.argsort(weights, kind="stable")
    parent = list(range(n))
    size = [1] * n
    internal = [0.0] * n

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for e in order.tolist():
        a, b = find(int(pairs[e, 0])), find(int(pairs[e, 1]))
        if a == b:
            continue
        wgt = float(weights[e])
        if wgt <= min(internal[a] + scale / size[a], internal[b] + scale / size[b]):
            if size[a] < size[b]:
                a, b = b, a
            parent[b] = a
            size[a] += size[b]
            internal[a] = max(internal[a], internal[b], wgt)
    roots = np.array([find(i) for i in range(n)])
    _, merged = np.unique(roots, return_inverse=True)
    return merged[labels].astype(np.int32)


@EXPANDERS.register("segments")
class SegmentsExpander(MaskExpander):
    """Union of the over-segmentation's segments that hold prompts (the weight-free default).

    Options: ``n_segments`` (SLIC superpixels per image), ``compactness``, ``iterations``,
    ``merge_scale`` (Felzenszwalb scale on the superpixel graph, in Lab units; 0 keeps superpixels),
    ``min_prompts`` (prompts a segment needs to be kept), ``cache_size`` (segmentations kept).
    """

    name = "segments"

    def __init__(self, n_segments: int = 300, compactness: float = 10.0, iterations: int = 5,
                 merge_scale: float = 30.0, min_prompts: int = 1, cache_size: int = 128):
        self.n_segments = int(n_segments)
        self.compactness = float(compactness)
        self.iterations = int(iterations)
        self.merge_scale = float(merge_scale)
        self.min_prompts = max(1, int(min_prompts))
        self._cache = ImageCache(cache_size)
        self._disk: ResultCache | None = None

    def use_cache(self, cache: ResultCache | None) -> None:
        self._disk = cache

    def segment(self, image: np.ndarray) -> np.ndarray:
        """(H, W) int32 segment ids of ``image`` (cached by content)."""
        key = self._cache.key(image)
        labels = self._cache.get(key)
        if labels is None:
            if self._disk is None:
                labels = self._segment(image)
            else:  # the suite's cache: other methods, seeds and pool workers segmented it already
                parts = {"image": key, "n_segments": self.n_segments, "compactness": self.compactness,
                         "iterations": self.iterations, "merge_scale": self.merge_scale}
                labels = self._disk.fetch("segments", parts, lambda: self._segment(image),
                                          shape=image.shape[:2], dtype=np.int32)
            self._cache.put(key, labels)
        return labels

    def _segment(self, image: np.ndarray) -> np.ndarray:
        """The over-segmentation itself (``segment`` is the cached way to get it)."""
        h, w = image.shape[:2]
        # Segment at about 64 pixels per superpixel: masks only need EGFS's 8 px cell accuracy,
        # and the cost of SLIC grows with the pixel count.
        scale = min(1.0, math.sqrt(64.0 * self.n_segments / (h * w)))
        work = image
        if scale < 1.0:
            size = (max(1, round(w * scale)), max(1, round(h * scale)))
            work = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        labels = slic_lab(work, self.n_segments, self.compactness, self.iterations)
        labels = merge_regions(work, labels, self.merge_scale)
        if scale < 1.0:
            labels = cv2.resize(labels, (w, h), interpolation=cv2.INTER_NEAREST)
        return labels

    def _expand(self, image: np.ndarray, points: np.ndarray) -> np.ndarray:
        labels = self.segment(image)
        rows, cols = points_to_pixels(points, labels.shape)
        hit = labels[rows, cols]
        votes = np.bincount(hit, minlength=int(labels.max()) + 1)
        chosen = votes >= self.min_prompts
        mask = chosen[labels]
        if not mask.any():
            return mask
        # Keep only the parts of the chosen segments that are connected to a kept prompt.
        _, comp = cv2.connectedComponents(mask.astype(np.uint8), connectivity=4)
        keep_rows, keep_cols = rows[chosen[hit]], cols[chosen[hit]]
        good = np.unique(comp[keep_rows, keep_cols])
        good = good[good > 0]
        lookup = np.zeros(int(comp.max()) + 1, dtype=bool)
        lookup[good] = True
        return lookup[comp]

    def clear_cache(self) -> None:
        self._cache.clear()
