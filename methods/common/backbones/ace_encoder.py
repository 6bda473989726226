"""The ACE encoder (Brachmann et al., CVPR 2023): the architecture, and loading of the official weights.

The weights (``ace_encoder_pretrained.pt``, a plain state dict) come from the user; they cannot be
downloaded here. A file that is not that state dict is rejected with one line naming the file and
the keys that are missing, unexpected or of the wrong shape, instead of a torch traceback.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from scrbench.defaults import ACE_ENCODER_ENV
from scrbench.errors import DataError
from scrbench.methods.common.backbones.base import Backbone

#: ACE normalises grayscale input with these (ScanNet statistics).
MEAN, STD = 0.4, 0.25


def _conv(cin: int, cout: int, k: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, k, stride=stride, padding=k // 2)


class AceEncoder(Backbone):
    """Four convolutions down to stride 8, then two residual blocks (256 and 512 channels)."""

    name = "ace"
    feature_dim = 512
    weights_path: str  # the file the weights were read from (set by the loader)

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = _conv(1, 32, 3)
        self.conv2 = _conv(32, 64, 3, 2)
        self.conv3 = _conv(64, 128, 3, 2)
        self.conv4 = _conv(128, 256, 3, 2)
        self.res1_conv1 = _conv(256, 256, 3)
        self.res1_conv2 = _conv(256, 256, 1)
        self.res1_conv3 = _conv(256, 256, 3)
        self.res2_conv1 = _conv(256, 512, 3)
        self.res2_conv2 = _conv(512, 512, 1)
        self.res2_conv3 = _conv(512, 512, 3)
        self.res2_skip = _conv(256, 512, 1)

    def forward(self, images: Tensor) -> Tensor:
        x = (images - MEAN) / STD
        x = F.relu(self.conv1(x))
        x = F.relu(self.conv2(x))
        x = F.relu(self.conv3(x))
        res = F.relu(self.conv4(x))
        x = F.relu(self.res1_conv1(res))
        x = F.relu(self.res1_conv2(x))
        x = F.relu(self.res1_conv3(x))
        res = res + x
        x = F.relu(self.res2_conv1(res))
        x = F.relu(self.res2_conv2(x))
        x = F.relu(self.res2_conv3(x))
        return self.res2_skip(res) + x


def _summarise(keys: list[str], limit: int = 4) -> str:
    shown = ", ".join(keys[:limit])
    return shown + (f" (+{len(keys) - limit} more)" if len(keys) > limit else "")


def load_ace_encoder(path: str | Path | None = None, device: torch.device | str | None = None) -> AceEncoder:
    """Build the encoder and load the official weights from ``path`` (or ``$SCRBENCH_ACE_ENCODER``)."""
    path = path or os.environ.get(ACE_ENCODER_ENV)
    if not path:
        raise DataError(None, "the ace backbone needs ace_encoder_pretrained.pt: pass its path or set "
                              f"{ACE_ENCODER_ENV}")
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "ACE encoder weights not found")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated zip, not a torch file, pickled code: all one message
        raise DataError(path, f"cannot read ACE encoder weights ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else 'no detail'})") from None
    if not isinstance(state, dict) or not all(isinstance(v, Tensor) for v in state.values()):
        raise DataError(path, f"not a state dict of tensors (got {type(state).__name__})")
    encoder = AceEncoder()
    expected = encoder.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    mismatched = sorted(k for k in set(expected) & set(state) if state[k].shape != expected[k].shape)
    problems = []
    if missing:
        problems.append(f"missing keys: {_summarise(missing)}")
    if unexpected:
        problems.append(f"unexpected keys: {_summarise(unexpected)}")
    if mismatched:
        problems.append("wrong shapes: " + _summarise(
            [f"{k} {tuple(state[k].shape)} != {tuple(expected[k].shape)}" for k in mismatched]))
    if problems:
        raise DataError(path, "not an ACE encoder state dict; " + "; ".join(problems))
    encoder.load_state_dict({k: v.float() for k, v in state.items()})
    encoder.weights_path = str(path)
    return encoder.to(device or "cpu").eval().requires_grad_(False)
