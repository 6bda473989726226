"""Projection of world points into posed pinhole cameras, batched, in torch (used by the losses)."""

from __future__ import annotations

import torch
from torch import Tensor

#: Depth below which a point is not projected (avoids dividing by ~0 for points behind/at the camera).
MIN_PROJECTION_DEPTH = 1e-4


def to_camera(xyz_world: Tensor, world_to_cam: Tensor) -> Tensor:
    """(B,3) world points -> (B,3) camera coordinates; ``world_to_cam`` is (B,4,4) or (B,3,4)."""
    R = world_to_cam[:, :3, :3]
    t = world_to_cam[:, :3, 3]
    return torch.einsum("bij,bj->bi", R, xyz_world) + t


def project(xyz_cam: Tensor, K: Tensor) -> Tensor:
    """(B,3) camera points -> (B,2) pixels; depths are clamped at ``MIN_PROJECTION_DEPTH``."""
    uvw = torch.einsum("bij,bj->bi", K, xyz_cam)
    return uvw[:, :2] / uvw[:, 2:3].clamp(min=MIN_PROJECTION_DEPTH)


def reprojection_error(xyz_world: Tensor, world_to_cam: Tensor, K: Tensor,
                       pixels: Tensor) -> tuple[Tensor, Tensor]:
    """L1 reprojection error in pixels (|dx| + |dy|, shape (B,)) and the camera depth z (B,)."""
    xyz_cam = to_camera(xyz_world, world_to_cam)
    error = (project(xyz_cam, K) - pixels).abs().sum(dim=1)
    return error, xyz_cam[:, 2]
