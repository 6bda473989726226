"""ACE's training buffer: backbone features of augmented mapping images, sampled from valid cells.

Each augmented *view* of a mapping frame is one warp of the (cached, profile-height) image by
H = K' Rz K^-1: a scale (focal scaled with it) and an in-plane rotation about the principal point,
which is exactly a camera rotation about its optical axis, so the view's pose is Rz times the
frame's world-to-camera. Brightness and contrast are jittered. Cells whose centre falls outside
the warped image (or outside the caller's mask) are never sampled. The loader cycles over the
frames, re-augmenting each time, until the fixed budget of features is reached.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch import Tensor
from tqdm import tqdm

from datasets.scene import Frame
from methods.common.backbones import Backbone, cell_centers
from methods.common.images import load_frame_image
from methods.profiles import Profile


@dataclass
class TrainingBuffer:
    """Rows are features; per-view arrays are indexed by ``view``."""

    features: Tensor        # (N, C) float16, on the training device
    pixels: Tensor          # (N, 2) float32, cell centre in its augmented view
    view: Tensor            # (N,) int64
    world_to_cam: Tensor    # (V, 4, 4) float32
    K: Tensor               # (V, 3, 3) float32
    K_inv: Tensor           # (V, 3, 3) float32
    source_frame: Tensor    # (V,) int64: mapping frame each view was augmented from

    def __len__(self) -> int:
        return int(self.features.shape[0])

    @property
    def num_views(self) -> int:
        return int(self.world_to_cam.shape[0])

    def bytes_per_feature(self) -> int:
        """Per-row bytes (feature, pixel, view index); per-view arrays are negligible."""
        row = lambda t: t.element_size() * (t[0].numel() if t.dim() > 1 else 1)  # noqa: E731
        return row(self.features) + row(self.pixels) + row(self.view)


def bytes_per_feature(feature_dim: int) -> int:
    """fp16 feature + float32 (x, y) pixel + int64 view index."""
    return 2 * feature_dim + 8 + 8


def _rotation_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class AugmentedView:
    image: np.ndarray       # (h, w) float32 in [0, 1]
    valid: np.ndarray       # (h, w) bool: inside the original image (and the mask)
    K: np.ndarray           # (3, 3)
    rotation: np.ndarray    # (3, 3) Rz: new camera = Rz @ old camera


def augment(image: np.ndarray, K: np.ndarray, profile: Profile, rng: np.random.Generator,
            mask: np.ndarray | None = None) -> AugmentedView:
    """One random view: scale, in-plane rotation (as a camera roll), brightness/contrast jitter."""
    h, w = image.shape
    scale = rng.uniform(profile.aug_scale_min, profile.aug_scale_max)
    angle = math.radians(rng.uniform(-profile.aug_rotation_deg, profile.aug_rotation_deg))
    out_h, out_w = max(8, round(h * scale)), max(8, round(w * scale))
    K_new = K.copy()
    K_new[0] *= out_w / w
    K_new[1] *= out_h / h
    K_new[2] = (0.0, 0.0, 1.0)
    Rz = _rotation_z(angle)
    H = K_new @ Rz @ np.linalg.inv(K)
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    warped = cv2.warpPerspective(image, H, (out_w, out_h), flags=interp, borderMode=cv2.BORDER_CONSTANT)
    inside = np.full((h, w), 255, np.uint8) if mask is None else mask.astype(np.uint8) * 255
    valid = cv2.warpPerspective(inside, H, (out_w, out_h), flags=cv2.INTER_NEAREST,
                                borderMode=cv2.BORDER_CONSTANT) > 0
    img = warped.astype(np.float32) * (1.0 / 255.0)
    brightness = rng.uniform(1 - profile.aug_brightness, 1 + profile.aug_brightness)
    contrast = rng.uniform(1 - profile.aug_contrast, 1 + profile.aug_contrast)
    img *= brightness
    mean = float(img[valid].mean()) if valid.any() else 0.0
    img = np.clip((img - mean) * contrast + mean, 0.0, 1.0)
    return AugmentedView(img, valid, K_new, Rz)


def _resize_mask(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    mask = np.asarray(mask).astype(np.uint8)
    if mask.shape != shape:
        mask = cv2.resize(mask, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
    return mask > 0


def fill_buffer(frames: Sequence[Frame], backbone: Backbone, profile: Profile, device: torch.device | str,
                seed: int, masks: Mapping[int, np.ndarray] | None = None, progress: bool = True,
                images: Sequence[tuple[np.ndarray, np.ndarray]] | None = None) -> TrainingBuffer:
    """Fill ``profile.buffer_size`` features (fewer if the frames have fewer valid cells in total).

    ``masks[i]`` (bool, any resolution) limits frame ``i``'s samples to its cells; ``images`` may
    pass the already loaded ``load_frame_image`` results (EGFS refills the buffer several times).
    """
    device = torch.device(device)
    rng = np.random.default_rng(seed)
    masks = masks or {}
    if images is None:
        images = [load_frame_image(f, profile.image_height) for f in frames]
    frame_masks = {i: _resize_mask(m, images[i][0].shape) for i, m in masks.items()}
    budget = int(profile.buffer_size)
    C = backbone.feature_dim
    features = torch.empty((budget, C), dtype=torch.float16, device=device)
    pixels = torch.empty((budget, 2), dtype=torch.float32)
    view_index = torch.empty(budget, dtype=torch.int64)
    poses, Ks, sources = [], [], []
    filled = 0
    empty_cycles = 0
    bar = tqdm(total=budget, desc="buffer", unit="feat", unit_scale=True, disable=not progress, leave=False)
    backbone_device = next(backbone.parameters()).device
    with torch.no_grad():
        while filled < budget:
            filled_before = filled
            for i in rng.permutation(len(frames)):
                if filled >= budget:
                    break
                image, K = images[i]
                view = augment(image, K, profile, rng, frame_masks.get(int(i)))
                hc, wc = backbone.grid_shape(*view.image.shape)
                centers = cell_centers(hc, wc, backbone.stride)
                cy = np.minimum(centers[..., 1].astype(int), view.image.shape[0] - 1)
                cx = np.minimum(centers[..., 0].astype(int), view.image.shape[1] - 1)
                cells = np.flatnonzero(view.valid[cy, cx])
                take = min(profile.samples_per_image, cells.size, budget - filled)
                if take == 0:
                    continue
                chosen = rng.choice(cells, size=take, replace=False)
                tensor = torch.from_numpy(view.image)[None, None].to(backbone_device)
                grid = backbone(tensor)[0].reshape(C, -1)
                rows = torch.from_numpy(chosen).to(backbone_device)
                features[filled:filled + take] = grid[:, rows].T.to(device=device, dtype=torch.float16)
                pixels[filled:filled + take] = torch.from_numpy(centers.reshape(-1, 2)[chosen])
                view_index[filled:filled + take] = len(poses)
                w2c = frames[i].world_to_cam.copy()
                w2c[:3] = view.rotation @ w2c[:3]
                poses.append(w2c)
                Ks.append(view.K)
                sources.append(int(i))
                filled += take
                bar.update(take)
            empty_cycles = empty_cycles + 1 if filled == filled_before else 0
            if empty_cycles >= 3:  # masks leave nothing to sample: stop short rather than spin
                break
    bar.close()
    Ks_np = np.stack(Ks) if Ks else np.zeros((0, 3, 3))
    as_tensor = lambda a, dt=torch.float32: torch.as_tensor(np.asarray(a), dtype=dt, device=device)  # noqa: E731
    return TrainingBuffer(
        features=features[:filled],
        pixels=pixels[:filled].to(device),
        view=view_index[:filled].to(device),
        world_to_cam=as_tensor(np.stack(poses) if poses else np.zeros((0, 4, 4))),
        K=as_tensor(Ks_np),
        K_inv=as_tensor(np.linalg.inv(Ks_np) if Ks else Ks_np),
        source_frame=as_tensor(sources, torch.int64),
    )
