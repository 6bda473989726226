"""ACE's training loss: tanh-clamped L1 reprojection error with a falling clamp (the "circle"
schedule), and an L1 pull towards a point 10 m along the pixel's ray for invalid predictions."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from scrbench.methods.common.geometry import project, to_camera
from scrbench.methods.common.pixels import CLAMP_MIN_PX, pixel_scale, scaled_px

if TYPE_CHECKING:
    from scrbench.methods.common.buffer import Batch
    from scrbench.methods.profiles import Profile


def reprojection_tau(t: float, profile: Profile) -> float:
    """Clamp for progress ``t`` in [0, 1]: (1 - w) * tau_max + 1 with w = 1 - sqrt(1 - t^2) (51 -> 1 px
    at 480 px; both ends scale with the image height, ``methods.common.pixels``)."""
    t = min(max(float(t), 0.0), 1.0)
    w = 1.0 - math.sqrt(1.0 - t * t)
    return (1.0 - w) * scaled_px(profile, "repro_tau_max") + CLAMP_MIN_PX * pixel_scale(profile)


def dummy_target_camera(batch: Batch, depth: float) -> Tensor:
    """The point at ``depth`` on each pixel's ray, in camera coordinates (B, 3)."""
    ones = torch.ones_like(batch.pixels[:, :1])
    rays = torch.einsum("bij,bj->bi", batch.K_inv, torch.cat([batch.pixels, ones], dim=1))
    return rays * (depth / rays[:, 2:3])


def dummy_target(batch: Batch, depth: float) -> Tensor:
    """The point at ``depth`` on each pixel's ray, in world coordinates (B, 3)."""
    cam = dummy_target_camera(batch, depth)
    R = batch.world_to_cam[:, :3, :3]
    t = batch.world_to_cam[:, :3, 3]
    return torch.einsum("bji,bj->bi", R, cam - t)


def validity(error: Tensor, depth: Tensor, profile: Profile) -> Tensor:
    """A prediction is valid when it lies 0.1-1000 m in front of the camera and reprojects within 1000 px
    (at 480 px; scaled with the image height)."""
    limit = scaled_px(profile, "max_repro_error")
    return (depth >= profile.min_depth) & (depth <= profile.max_depth) & (error <= limit)


def ace_terms(coords_world: Tensor, batch: Batch, tau: float, profile: Profile) -> tuple[Tensor, Tensor, Tensor]:
    """Per-row clamped reprojection error, per-row dummy-point distance (L1, metres) and validity.

    Runs in fp32 with autocast off: coordinates and projections need the precision.
    """
    with torch.autocast(device_type=coords_world.device.type, enabled=False):
        xyz_cam = to_camera(coords_world.float(), batch.world_to_cam)
        error = (project(xyz_cam, batch.K) - batch.pixels).abs().sum(dim=1)
        valid = validity(error, xyz_cam[:, 2], profile)
        clamped = tau * torch.tanh(error / tau)
        dummy = (xyz_cam - dummy_target_camera(batch, profile.dummy_depth)).abs().sum(dim=1)
        return clamped, dummy, valid


def ace_loss(coords_world: Tensor, batch: Batch, tau: float, profile: Profile) -> tuple[Tensor, Tensor]:
    """(sum of clamped errors of valid rows + sum of dummy distances of invalid rows) / batch size."""
    clamped, dummy, valid = ace_terms(coords_world, batch, tau, profile)
    loss = torch.where(valid, clamped, dummy).sum() / coords_world.shape[0]
    return loss, valid
