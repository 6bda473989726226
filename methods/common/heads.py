"""ACE's scene-specific regression head: 1x1 convolutions (here ``Linear`` layers over cells) with a
homogeneous output, so far points are cheap to represent (small h) and near points stay precise.

The head works on features of shape (B, C) (one row per cell; what training uses) or (B, C, H, W)
(a whole image; returns (B, 3, H, W)). It is saved in fp16 with its constructor arguments, so the
file size is the paper's ("4MB" = 2,103,300 parameters x 2 bytes for the 512-wide head).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TypeVar, cast

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from scrbench.errors import DataError
from scrbench.files import atomic_output, ensure_folder

#: Homogeneous coordinate h = softplus(raw, beta) + H_MIN, clamped at H_MAX (ACE's choice).
H_MIN = 0.25
H_MAX = 100.0
H_BETA = math.log(2) / (1 - H_MIN)  # makes h = 1 for raw = 0


class RegressionHead(nn.Module):
    """Residual block (with a skip that maps ``in_dim`` to ``width``), ``blocks`` more residual blocks,
    then fc1, fc2 (ReLU) and fc3 with 4 outputs (x, y, z, h)."""

    scene_mean: Tensor  # a registered buffer (the scene's mean coordinate)

    def __init__(self, in_dim: int, width: int, blocks: int, scene_mean: Tensor | None = None):
        super().__init__()
        self.in_dim, self.width, self.blocks = int(in_dim), int(width), int(blocks)
        self.head_skip = nn.Identity() if in_dim == width else nn.Linear(in_dim, width)
        self.res3_conv1 = nn.Linear(in_dim, width)
        self.res3_conv2 = nn.Linear(width, width)
        self.res3_conv3 = nn.Linear(width, width)
        self.res_blocks = nn.ModuleList(
            nn.ModuleList([nn.Linear(width, width) for _ in range(3)]) for _ in range(blocks))
        self.fc1 = nn.Linear(width, width)
        self.fc2 = nn.Linear(width, width)
        self.fc3 = nn.Linear(width, 4)
        mean = torch.zeros(3) if scene_mean is None else torch.as_tensor(scene_mean, dtype=torch.float32)
        self.register_buffer("scene_mean", mean.reshape(3).clone())

    @staticmethod
    def _rows(features: Tensor) -> tuple[Tensor, tuple[int, ...] | None]:
        if features.dim() == 4:
            b, c, h, w = features.shape
            return features.permute(0, 2, 3, 1).reshape(-1, c), (b, h, w)
        return features, None

    @staticmethod
    def _grid(rows: Tensor, shape: tuple[int, ...] | None) -> Tensor:
        if shape is None:
            return rows
        b, h, w = shape
        return rows.reshape(b, h, w, -1).permute(0, 3, 1, 2)

    def _trunk_rows(self, x: Tensor) -> Tensor:
        if x.dtype == torch.float16 and not torch.is_autocast_enabled(x.device.type):
            x = x.float()  # buffer features are fp16; outside autocast the weights are fp32
        y = F.relu(self.res3_conv1(x))
        y = F.relu(self.res3_conv2(y))
        y = F.relu(self.res3_conv3(y))
        res = self.head_skip(x) + y
        for c1, c2, c3 in cast("list[nn.ModuleList]", self.res_blocks):  # blocks of three layers
            y = F.relu(c1(res))
            y = F.relu(c2(y))
            y = F.relu(c3(y))
            res = res + y
        return res

    def _coordinate_rows(self, t: Tensor) -> Tensor:
        y = F.relu(self.fc1(t))
        y = F.relu(self.fc2(y))
        # fc3 and the homogeneous division run in fp32 even under autocast: world coordinates of
        # tens of metres would lose decimetres to bf16's 8-bit mantissa.
        with torch.autocast(device_type=y.device.type, enabled=False):
            out = self.fc3(y.float())
            h = (F.softplus(out[:, 3:], beta=H_BETA) + H_MIN).clamp(max=H_MAX)
            return out[:, :3] / h + self.scene_mean

    def trunk(self, features: Tensor) -> Tensor:
        """Everything before fc1: (B, C) -> (B, width) or (B, C, H, W) -> (B, width, H, W)."""
        rows, shape = self._rows(features)
        return self._grid(self._trunk_rows(rows), shape)

    def coordinates(self, trunk_out: Tensor) -> Tensor:
        """fc1..fc3, homogeneous division and scene mean: world xyz, (B, 3) or (B, 3, H, W)."""
        rows, shape = self._rows(trunk_out)
        return self._grid(self._coordinate_rows(rows), shape)

    def forward(self, features: Tensor) -> Tensor:
        rows, shape = self._rows(features)
        return self._grid(self._coordinate_rows(self._trunk_rows(rows)), shape)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


def head_bytes(in_dim: int, width: int, blocks: int) -> int:
    """Size of the head's weights in fp16 (what ``save_head`` writes, less a small header)."""
    return RegressionHead(in_dim, width, blocks).num_parameters() * 2


ACE_HEAD_FORMAT = "scrbench-ace-head/1"


def save_head(head: nn.Module, path: str | Path, fmt: str = ACE_HEAD_FORMAT) -> Path:
    """fp16 weights (fp32 scene mean) plus the constructor arguments; heads that extend ACE's (EGFS's
    confidence head) are stored the same way under their own ``fmt``."""
    path = Path(path)
    ensure_folder(path.parent)
    state = {k: (v.detach().half() if not k.endswith("scene_mean") else v.detach().float()).cpu()
             for k, v in head.state_dict().items()}
    with atomic_output(path) as tmp:  # the same file name: torch.save's bytes depend on it
        torch.save({"format": fmt, "in_dim": head.in_dim, "width": head.width,
                    "blocks": head.blocks, "state_dict": state}, tmp)
    return path


#: A head class ``load_head_file`` rebuilds (``RegressionHead``, EGFS's ``ConfidenceHead``).
HeadT = TypeVar("HeadT", bound=nn.Module)


def load_head_file(path: str | Path, cls: type[HeadT], device: torch.device | str | None = None,
                   fmt: str | None = None, what: str = "scrbench head") -> HeadT:
    """Rebuild a head saved by ``save_head``; ``fmt`` (when given) must match the file's format."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, f"{what} file not found")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
        if fmt is not None and data.get("format") != fmt:
            raise ValueError(f"format {data.get('format')!r}, expected {fmt!r}")
        head = cls(data["in_dim"], data["width"], data["blocks"])
        head.load_state_dict({k: v.float() for k, v in data["state_dict"].items()})
    except Exception as exc:
        article = "an" if what[0].lower() in "aeiou" else "a"
        raise DataError(path, f"not {article} {what} file ({type(exc).__name__}: {exc})".splitlines()[0]) from None
    return head.to(device or "cpu").eval()


def load_head(path: str | Path, device: torch.device | str | None = None) -> RegressionHead:
    return load_head_file(path, RegressionHead, device)
