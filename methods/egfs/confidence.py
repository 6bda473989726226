"""EGFS's head: ACE's regression head plus a confidence branch, and the confidence-weighted loss.

The confidence branch replaces ACE's last three 1x1 convs (fc1..fc3) with two (width -> width, ReLU,
width -> 1, sigmoid) reading the same trunk, so both outputs share everything before fc1. With ACE's
512-wide head that is 263,169 more parameters, 0.5 MiB in fp16: 4.5 MiB in all, the paper's size.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from scrbench.methods.common.heads import RegressionHead, load_head_file, save_head
from scrbench.methods.common.losses import ace_terms
from scrbench.methods.egfs.config import FAMILY

if TYPE_CHECKING:
    from scrbench.methods.common.buffer import Batch
    from scrbench.methods.profiles import Profile

HEAD_FORMAT = "scrbench-egfs-head/1"


class ConfidenceHead(nn.Module):
    """``trunk`` / ``coordinates`` as ACE's head (so shared inference code works), plus
    ``confidence_logits`` / ``confidence`` on the trunk output; ``forward`` gives coordinates."""

    def __init__(self, in_dim: int, width: int, blocks: int, scene_mean: Tensor | None = None):
        super().__init__()
        self.regression = RegressionHead(in_dim, width, blocks, scene_mean)
        self.in_dim, self.width, self.blocks = self.regression.in_dim, self.regression.width, blocks
        self.conf1 = nn.Linear(width, width)
        self.conf2 = nn.Linear(width, 1)

    @property
    def scene_mean(self) -> Tensor:
        return self.regression.scene_mean

    def trunk(self, features: Tensor) -> Tensor:
        return self.regression.trunk(features)

    def coordinates(self, trunk_out: Tensor) -> Tensor:
        return self.regression.coordinates(trunk_out)

    def confidence_logits(self, trunk_out: Tensor) -> Tensor:
        """Logits (the loss takes logs of them stably). (B, width, H, W) -> (B, H, W), channel-first as
        the head's grid form; any other shape has the width last: (..., width) -> (...)."""
        if trunk_out.dim() == 4:
            b, c, h, w = trunk_out.shape
            rows = trunk_out.permute(0, 2, 3, 1).reshape(-1, c)
            return self.conf2(F.relu(self.conf1(rows)))[:, 0].reshape(b, h, w)
        return self.conf2(F.relu(self.conf1(trunk_out)))[..., 0]

    def confidence(self, trunk_out: Tensor) -> Tensor:
        """Per-cell confidence in (0, 1)."""
        return torch.sigmoid(self.confidence_logits(trunk_out).float())

    def forward(self, features: Tensor) -> Tensor:
        return self.regression(features)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


def confidence_bytes(in_dim: int, width: int, blocks: int) -> int:
    """fp16 weight bytes of the whole EGFS head (regression + confidence branch)."""
    return ConfidenceHead(in_dim, width, blocks).num_parameters() * 2


def egfs_terms(coords: Tensor, logits: Tensor, batch: Batch, tau: float, profile: Profile,
               alpha: float) -> tuple[Tensor, Tensor]:
    """Per-row EGFS loss and validity.

    valid: c * r_hat - alpha * log(c); invalid: |y - y_bar| - alpha * log(1 - c), where r_hat is ACE's
    tanh-clamped reprojection error and y_bar the dummy point at ``profile.dummy_depth`` (distance
    as in ACE's loss). The logs come from ``logsigmoid`` of the logits (no log(0) at saturation).
    """
    clamped, dummy, valid = ace_terms(coords, batch, tau, profile)
    with torch.autocast(device_type=logits.device.type, enabled=False):
        logits = logits.float()
        log_c = F.logsigmoid(logits)
        log_not_c = F.logsigmoid(-logits)
        per_row = torch.where(valid, log_c.exp() * clamped - alpha * log_c, dummy - alpha * log_not_c)
    return per_row, valid


def egfs_loss(head: ConfidenceHead, batch: Batch, tau: float, profile: Profile,
              alpha: float | None = None) -> tuple[Tensor, Tensor]:
    """HeadTrainer loss: (sum of per-row terms) / batch size, as ACE normalises its loss."""
    alpha = profile.of(FAMILY).alpha if alpha is None else float(alpha)
    trunk = head.trunk(batch.features)
    per_row, valid = egfs_terms(head.coordinates(trunk), head.confidence_logits(trunk), batch, tau,
                                profile, alpha)
    return per_row.sum() / per_row.shape[0], valid


def save_confidence_head(head: ConfidenceHead, path: str | Path) -> Path:
    """fp16 weights (fp32 scene mean) plus constructor arguments, as ACE's heads are stored."""
    return save_head(head, path, HEAD_FORMAT)


def load_confidence_head(path: str | Path, device: torch.device | str | None = None) -> ConfidenceHead:
    return load_head_file(path, ConfidenceHead, device, fmt=HEAD_FORMAT, what="EGFS head")
