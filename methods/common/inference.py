"""Dense prediction for one image: scene coordinates for every grid cell with its pixel centre."""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch

from scrbench.datasets.scene import Frame
from scrbench.methods.base import CoordinateMap
from scrbench.methods.common.backbones import Backbone, cell_centers
from scrbench.methods.common.cache import ResultCache, array_digest, compute_setting, module_fingerprint
from scrbench.methods.common.images import load_frame_image


@torch.no_grad()
def image_features(backbone: Backbone, image: np.ndarray, device: torch.device | str,
                   cache: ResultCache | None = None) -> torch.Tensor:
    """The backbone's (C, h, w) features of one un-augmented ``image`` (H, W) uint8; with ``cache``,
    read from it when an earlier job stored them (float32 features, returned bit for bit)."""
    def compute() -> torch.Tensor:
        tensor = torch.from_numpy(np.ascontiguousarray(image)).to(device=device, dtype=torch.float32)
        return backbone(tensor[None, None] / 255.0)[0]

    if cache is None:
        return compute()
    parts = {"image": array_digest(image), "height": int(image.shape[0]), "backbone": backbone.name,
             "weights": module_fingerprint(backbone), **compute_setting(device)}
    shape = (backbone.feature_dim, *backbone.grid_shape(*image.shape[:2]))
    key, array = cache.lookup("features", parts, shape=shape, dtype=np.float32)
    if array is not None:  # copied into torch's own (aligned) memory: BLAS kernels may pick their
        return torch.from_numpy(array).clone().to(device)  # path by alignment, and must not here
    features = compute()
    if features.dtype == torch.float32:  # another dtype would not come back as it was: not stored
        cache.store("features", key, features.cpu().numpy())
    return features


class CoordinateHead(Protocol):
    """What predicting scene coordinates needs of a head: ACE's ``RegressionHead`` and EGFS's
    ``ConfidenceHead`` (which wraps one) both have it."""

    def trunk(self, features: torch.Tensor) -> torch.Tensor: ...

    def coordinates(self, trunk_out: torch.Tensor) -> torch.Tensor: ...


@torch.no_grad()
def predict_image(backbone: Backbone, head: CoordinateHead, image: np.ndarray, device: torch.device | str,
                  with_trunk: bool = False, cache: ResultCache | None = None,
                  ) -> tuple[np.ndarray, np.ndarray, torch.Tensor | None]:
    """``image`` (H, W) uint8 -> coords (h, w, 3) float32, cell-centre pixels (h, w, 2) float32 and,
    if asked, the head's trunk output (h, w, width) as a tensor (EGFS's confidence branch reads it).
    ``cache`` holds backbone features across jobs (mapping images; queries are timed, so they are
    not cached)."""
    features = image_features(backbone, image, device, cache)   # (C, h, w)
    c, h, w = features.shape
    rows = features.reshape(c, -1).T
    trunk = head.trunk(rows)
    coords = head.coordinates(trunk).float().reshape(h, w, 3).cpu().numpy()
    pixels = cell_centers(h, w, backbone.stride)
    return coords, pixels, (trunk.reshape(h, w, -1) if with_trunk else None)


def coordinate_map(backbone: Backbone, head: CoordinateHead, frame: Frame, height: int,
                   device: torch.device | str) -> CoordinateMap:
    """Dense predictions of one frame with cell centres mapped back to the frame's original pixels, so
    analyses can pair them with ``frame.K`` and the frame's label image."""
    image, K = load_frame_image(frame, height)
    coords, pixels, _ = predict_image(backbone, head, image, device)
    scale = np.array([frame.K[0, 0] / K[0, 0], frame.K[1, 1] / K[1, 1]], dtype=np.float32)
    return CoordinateMap(coords=coords, pixels=pixels * scale)
