"""Dense prediction for one image: scene coordinates for every grid cell with its pixel centre."""

from __future__ import annotations

import numpy as np
import torch

from methods.common.backbones import Backbone, cell_centers
from methods.common.heads import RegressionHead


@torch.no_grad()
def predict_image(backbone: Backbone, head: RegressionHead, image: np.ndarray, device: torch.device | str,
                  with_trunk: bool = False) -> tuple[np.ndarray, np.ndarray, torch.Tensor | None]:
    """``image`` (H, W) uint8 -> coords (h, w, 3) float32, cell-centre pixels (h, w, 2) float32 and,
    if asked, the head's trunk output (h, w, width) as a tensor (EGFS's confidence branch reads it)."""
    tensor = torch.from_numpy(np.ascontiguousarray(image)).to(device=device, dtype=torch.float32)
    features = backbone(tensor[None, None] / 255.0)[0]           # (C, h, w)
    c, h, w = features.shape
    rows = features.reshape(c, -1).T
    trunk = head.trunk(rows)
    coords = head.coordinates(trunk).float().reshape(h, w, 3).cpu().numpy()
    pixels = cell_centers(h, w, backbone.stride)
    return coords, pixels, (trunk.reshape(h, w, -1) if with_trunk else None)
