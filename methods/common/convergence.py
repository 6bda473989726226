"""The shared SCR core's regime figures (``methods.regime``): residuals of the un-augmented mapping
images under their own poses, and a run's training budget.

The clamp shares are taken by the trainer while it trains (``HeadTrainer.probe_clamp``); what is
here runs after mapping, on the head as it was saved (fp16 on disk, the head that localizes), on a
few evenly spaced mapping images (``regime.regime_frames``): no random draw, no change to the model.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from scrbench.methods.common.geometry import project, to_camera
from scrbench.methods.common.losses import validity
from scrbench.methods.regime import TrainingBudget

if TYPE_CHECKING:
    from scrbench.methods.common.trainer import HeadTrainer
    from scrbench.methods.profiles import Profile


def mapping_residuals(coords: np.ndarray, pixels: np.ndarray, world_to_cam: np.ndarray, K: np.ndarray,
                      profile: Profile) -> tuple[np.ndarray, np.ndarray]:
    """coords (..., 3) world points and their cells' pixels (..., 2) under the frame's pose ->
    (L1, Euclidean) reprojection residuals in px, flat, +inf where the prediction is invalid by
    ACE's rule (``losses.validity``) or not finite. L1 is the training loss's residual; the
    Euclidean one is what the pose solver's inlier test reads."""
    xyz = torch.from_numpy(np.ascontiguousarray(np.asarray(coords).reshape(-1, 3), dtype=np.float32))
    px = torch.from_numpy(np.ascontiguousarray(np.asarray(pixels).reshape(-1, 2), dtype=np.float32))
    n = xyz.shape[0]
    pose = torch.as_tensor(np.asarray(world_to_cam), dtype=torch.float32)[None].expand(n, 4, 4)
    cam_K = torch.as_tensor(np.asarray(K), dtype=torch.float32)[None].expand(n, 3, 3)
    cam = to_camera(xyz, pose)
    delta = project(cam, cam_K) - px
    l1, l2 = delta.abs().sum(dim=1), delta.norm(dim=1)
    ok = validity(l1, cam[:, 2], profile) & torch.isfinite(l1)
    inf = torch.full_like(l1, float("inf"))
    return torch.where(ok, l1, inf).numpy(), torch.where(ok, l2, inf).numpy()


def clamp_figures(probes: Any) -> dict[str, float | None]:
    """``RegimeFigures``' clamp fields from the trainer's probes as a model's meta holds them."""
    probes = probes if isinstance(probes, dict) else {}
    out: dict[str, float | None] = {}
    for when in ("mid", "end"):
        probe = probes.get(when) if isinstance(probes.get(when), dict) else {}
        out[f"clamp_share_{when}"] = probe.get("share")
        out[f"clamp_px_{when}"] = probe.get("tau_px")
    return out


def training_budget(schedule: str, epochs: int, trainer: HeadTrainer, frames: int,
                    views: Sequence[int] | int) -> TrainingBudget:
    """The budget of one head trained by ``trainer`` on ``frames`` mapping frames, its buffer fills
    holding ``views`` augmented views (one count per fill)."""
    frames = max(1, int(frames))
    total_views = sum(views) if not isinstance(views, int) else views
    return TrainingBudget(schedule=schedule, epochs=int(epochs), steps_per_head=int(trainer.iteration), heads=1,
                          presentations_per_frame=trainer.iteration * trainer.batch_size / frames,
                          views_per_frame=total_views / frames, batch_size=int(trainer.batch_size),
                          buffer_size=int(trainer.profile.buffer_size))
