"""ACE's training buffer: backbone features of augmented mapping images, sampled from valid cells.

Each augmented *view* of a mapping frame is one warp of the (cached, profile-height) image by
H = K' Rz K^-1: a scale (focal scaled with it) and an in-plane rotation about the principal point,
which is exactly a camera rotation about its optical axis, so the view's pose is Rz times the
frame's world-to-camera. Brightness and contrast are jittered as torchvision's ColorJitter does it
(random order, the whole image's mean), before the warp. As in ACE's augmentation, the image
is padded by reflection where the rotation leaves its frame (the backbone sees no black corners),
while validity comes from the source image and the caller's mask (padded with zeros): a cell whose
centre falls outside either is never sampled. Each view contributes ``samples_per_image`` cells
drawn uniformly *with replacement* from its valid cells, as ACE samples, so an image with a small
mask still contributes its full share. The loader cycles over the frames, re-augmenting each time,
until the fixed budget of features is reached; views go through the backbone ``profile.fill_batch``
at a time (the views of a batch share their scale draw; ``paper`` has 1: every view its own scale).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import torch
from torch import Tensor

from scrbench.core_seconds import timed_phase
from scrbench.datasets.scene import Frame
from scrbench.methods.common.backbones import Backbone, cell_centers
from scrbench.methods.common.images import load_frame_image
from scrbench.methods.profiles import Profile
from scrbench.progress import progress_bar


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


@dataclass
class Batch:
    features: Tensor        # (B, C)
    pixels: Tensor          # (B, 2)
    world_to_cam: Tensor    # (B, 4, 4)
    K: Tensor               # (B, 3, 3)
    K_inv: Tensor           # (B, 3, 3)
    index: Tensor           # (B,) rows of the buffer


def gather_batch(buffer: TrainingBuffer, index: Tensor) -> Batch:
    """The rows ``index`` of the buffer with their views' geometry (index_select: ~25 % faster
    than advanced indexing here, and the gather is most of what a step adds to the bare loop)."""
    view = buffer.view.index_select(0, index)
    return Batch(buffer.features.index_select(0, index), buffer.pixels.index_select(0, index),
                 buffer.world_to_cam.index_select(0, view), buffer.K.index_select(0, view),
                 buffer.K_inv.index_select(0, view), index)


def bytes_per_feature(feature_dim: int) -> int:
    """fp16 feature + float32 (x, y) pixel + int64 view index."""
    return 2 * feature_dim + 8 + 8


def _rotation_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class AugmentedView:
    image: np.ndarray             # (h, w) float32 in [0, 1]
    K: np.ndarray                 # (3, 3)
    rotation: np.ndarray          # (3, 3) Rz: new camera = Rz @ old camera
    homography: np.ndarray        # (3, 3) source pixel -> view pixel
    source_mask: np.ndarray | None  # (H, W) bool over the source image; None: all of it
    source_shape: tuple[int, int]   # (H, W) of the source image

    def valid_at(self, xy: np.ndarray) -> np.ndarray:
        """Whether view pixels ``xy`` (N, 2) come from inside the source image (and its mask).

        Mapping the few cell centres back through the homography is much cheaper than warping a
        full-resolution validity image per view, and gives the same nearest-pixel answer.
        """
        src = np.linalg.inv(self.homography) @ np.vstack([xy.T, np.ones(len(xy))])
        with np.errstate(divide="ignore", invalid="ignore"):
            sx = np.rint(src[0] / src[2])
            sy = np.rint(src[1] / src[2])
        h, w = self.source_shape
        inside = (src[2] > 0) & (sx >= 0) & (sx < w) & (sy >= 0) & (sy < h)
        if self.source_mask is not None:
            inside[inside] = self.source_mask[sy[inside].astype(int), sx[inside].astype(int)]
        return inside

    @property
    def valid(self) -> np.ndarray:
        """(h, w) bool: per-pixel :meth:`valid_at` (for tests and pictures; the buffer uses cells)."""
        h, w = self.image.shape
        ys, xs = np.mgrid[0:h, 0:w]
        return self.valid_at(np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float64)).reshape(h, w)


#: torchvision's ColorJitter draws a random order of its four adjustments (brightness, contrast,
#: saturation, hue); ACE sets only the first two, so the draw decides which of them goes first.
JITTER_ADJUSTMENTS = ("brightness", "contrast", "saturation", "hue")


def color_jitter(image: np.ndarray, brightness: float, contrast: float,
                 order: Sequence[int] | np.ndarray) -> np.ndarray:
    """ACE's photometric augmentation, torchvision's ``ColorJitter(brightness, contrast)`` on a
    grayscale image: in the drawn ``order``, brightness ``clip(b x)`` and contrast
    ``clip(c x + (1 - c) mean(x))``, the mean over the *whole* image as it is at that point (after
    brightness when that came first). Both clip to [0, 1], which is why the order matters: without
    clipping the two commute. ``image`` is uint8 (or [0, 255]); the result is float32 in [0, 1].

    Saturation and hue do nothing to a grayscale image (ACE leaves them unset). PIL, which ACE's
    loader hands ColorJitter, also rounds to uint8 after each step and the mean to an integer; that
    rounding (at most half a grey level) is not reproduced.
    """
    out = np.asarray(image, dtype=np.float32) * np.float32(1.0 / 255.0)
    for index in order:
        name = JITTER_ADJUSTMENTS[int(index)]
        if name == "brightness":
            out *= np.float32(brightness)
        elif name == "contrast":
            mean = float(out.mean(dtype=np.float64))
            out *= np.float32(contrast)
            out += np.float32((1.0 - contrast) * mean)
        else:
            continue
        np.clip(out, 0.0, 1.0, out=out)
    return out


def augment(image: np.ndarray, K: np.ndarray, profile: Profile, rng: np.random.Generator,
            mask: np.ndarray | None = None, scale: float | None = None) -> AugmentedView:
    """One random view: scale, in-plane rotation (as a camera roll), brightness/contrast jitter.

    ``scale`` fixes the scale instead of drawing it (views that share one stack into a batch).
    The jitter is torchvision's ColorJitter as ACE uses it (:func:`color_jitter`), applied to the
    whole source image before the warp, as ACE jitters before it rotates; ``mask`` only limits where
    cells may be sampled (the jitter's mean is the whole image's, never the EGFS mask's).
    """
    h, w = image.shape
    if scale is None:
        scale = rng.uniform(profile.aug_scale_min, profile.aug_scale_max)
    angle = math.radians(rng.uniform(-profile.aug_rotation_deg, profile.aug_rotation_deg))
    # ColorJitter.get_params' draws, in its order: the permutation, then the brightness and contrast factors
    order = rng.permutation(len(JITTER_ADJUSTMENTS))
    brightness = rng.uniform(1 - profile.aug_brightness, 1 + profile.aug_brightness)
    contrast = rng.uniform(1 - profile.aug_contrast, 1 + profile.aug_contrast)
    out_h, out_w = max(8, round(h * scale)), max(8, round(w * scale))
    K_new = K.copy()
    K_new[0] *= out_w / w
    K_new[1] *= out_h / h
    K_new[2] = (0.0, 0.0, 1.0)
    Rz = _rotation_z(angle)
    H = K_new @ Rz @ np.linalg.inv(K)
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    jittered = color_jitter(image, brightness, contrast, order)
    # REFLECT_101 (edge pixel not repeated) is the reflection ACE's rotation pads with; interpolating
    # values in [0, 1] keeps them there
    warped = cv2.warpPerspective(jittered, H, (out_w, out_h), flags=interp, borderMode=cv2.BORDER_REFLECT_101)
    return AugmentedView(warped, K_new, Rz, H, mask, (h, w))


def _resize_mask(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    mask = np.asarray(mask).astype(np.uint8)
    if mask.shape != shape:
        mask = cv2.resize(mask, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
    return mask > 0


@dataclass
class _PlannedView:
    """One augmented view with the cells to sample from it, ready for the backbone."""

    frame: int
    view: AugmentedView
    centers: np.ndarray     # (hc * wc, 2) cell centres in the view
    chosen: np.ndarray      # flat indices of the sampled cells


def _plan_views(images: Sequence[tuple[np.ndarray, np.ndarray]], frame_masks: Mapping[int, np.ndarray],
                backbone: Backbone, profile: Profile, budget: int,
                rng: np.random.Generator) -> Iterator[list[_PlannedView]]:
    """Batches of views in fill order until ``budget`` cells are chosen.

    The views of one batch share one scale draw (each has its own rotation and jitter), so they
    have one shape and go through the backbone together: batching four 320x240 views runs xfeat
    1.6x faster per image on 2 cores than one at a time. Every random draw happens here, in
    order, so the buffer is a function of the seed alone.
    """
    batch_size = max(1, int(profile.fill_batch))
    planned, empty_cycles = 0, 0
    batch: list[_PlannedView] = []
    scale = 1.0
    while planned < budget and empty_cycles < 3:  # 3 empty cycles: masks leave nothing to sample
        planned_before = planned
        for i in rng.permutation(len(images)):
            if planned >= budget:
                break
            if not batch:
                scale = rng.uniform(profile.aug_scale_min, profile.aug_scale_max)
            image, K = images[i]
            view = augment(image, K, profile, rng, frame_masks.get(int(i)), scale=scale)
            hc, wc = backbone.grid_shape(*view.image.shape)
            centers = cell_centers(hc, wc, backbone.stride).reshape(-1, 2)
            cells = np.flatnonzero(view.valid_at(centers))
            if cells.size == 0:
                continue
            take = min(profile.samples_per_image, budget - planned)
            if batch and batch[0].view.image.shape != view.image.shape:  # frames of another size
                yield batch
                batch = []
            planned += take
            batch.append(_PlannedView(int(i), view, centers, rng.choice(cells, size=take, replace=True)))
            if len(batch) == batch_size:
                yield batch
                batch = []
        empty_cycles = empty_cycles + 1 if planned == planned_before else 0
    if batch:
        yield batch


@timed_phase("fill")
def fill_buffer(frames: Sequence[Frame], backbone: Backbone, profile: Profile, device: torch.device | str,
                seed: int, masks: Mapping[int, np.ndarray] | None = None, progress: bool = True,
                images: Sequence[tuple[np.ndarray, np.ndarray]] | None = None) -> TrainingBuffer:
    """Fill ``profile.buffer_size`` features (fewer if the frames have fewer valid cells in total).

    ``masks[i]`` (bool, any resolution) limits frame ``i``'s samples to its cells; ``images`` may
    pass the already loaded ``load_frame_image`` results (EGFS refills the buffer several times).
    """
    device = torch.device(device)
    rng = np.random.default_rng(seed)
    if images is None:
        images = [load_frame_image(f, profile.image_height) for f in frames]
    frame_masks = {i: _resize_mask(m, images[i][0].shape) for i, m in (masks or {}).items()}
    budget = int(profile.buffer_size)
    C = backbone.feature_dim
    features = torch.empty((budget, C), dtype=torch.float16, device=device)
    pixels = torch.empty((budget, 2), dtype=torch.float32)
    view_index = torch.empty(budget, dtype=torch.int64)
    poses: list[np.ndarray] = []
    Ks: list[np.ndarray] = []
    sources: list[Any] = []
    filled = 0
    bar = progress_bar(total=budget, desc="buffer", unit="feat", unit_scale=True, disable=not progress, leave=False)
    backbone_device = backbone.device(default=device)
    with torch.no_grad():
        for batch in _plan_views(images, frame_masks, backbone, profile, budget, rng):
            stacked = torch.from_numpy(np.stack([plan.view.image for plan in batch]))[:, None]
            grids = backbone(stacked.to(backbone_device))
            for plan, grid in zip(batch, grids, strict=True):
                take = plan.chosen.size
                cells = grid.reshape(C, -1).T  # (cells, C), a view: the chosen rows are gathered
                rows = torch.from_numpy(plan.chosen).to(backbone_device)
                features[filled:filled + take] = cells[rows].to(device=device, dtype=torch.float16)
                pixels[filled:filled + take] = torch.from_numpy(plan.centers[plan.chosen])
                view_index[filled:filled + take] = len(poses)
                w2c = frames[plan.frame].world_to_cam.copy()
                w2c[:3] = plan.view.rotation @ w2c[:3]
                poses.append(w2c)
                Ks.append(plan.view.K)
                sources.append(plan.frame)
                filled += take
                bar.update(take)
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
