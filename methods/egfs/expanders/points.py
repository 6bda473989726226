"""The no-expansion expander (ablations): the prompts themselves, dilated to discs."""

from __future__ import annotations

import cv2
import numpy as np

from scrbench.methods.egfs.expanders.base import EXPANDERS, MaskExpander, points_to_pixels


@EXPANDERS.register("points")
class PointsExpander(MaskExpander):
    """Each prompt becomes a disc of ``radius`` pixels (default 4: half of ACE's 8 px cell, so a
    prompt at a cell centre covers its cell)."""

    name = "points"

    def __init__(self, radius: int = 4):
        self.radius = max(0, int(radius))

    def _expand(self, image: np.ndarray, points: np.ndarray) -> np.ndarray:
        mask: np.ndarray = np.zeros(image.shape[:2], dtype=np.uint8)
        rows, cols = points_to_pixels(points, mask.shape)
        mask[rows, cols] = 1
        if self.radius > 0:
            k = 2 * self.radius + 1
            disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
            mask = cv2.dilate(mask, disc)
        return mask.astype(bool)
