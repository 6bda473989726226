import cv2
import numpy as np
import pytest
import scipy.stats
import torch
from helpers.methods import TinyBackbone
from helpers.profiles import TINY

from scrbench.methods.common.buffer import augment, bytes_per_feature, color_jitter, fill_buffer
from scrbench.methods.common.geometry import reprojection_error
from scrbench.methods.common.images import load_frame_image
from scrbench.methods.profiles import get_profile

PROFILE = TINY.replace(image_height=64, buffer_size=1500)


@pytest.fixture(scope="module")
def scene(wall_scene):
    return wall_scene


def test_fill_respects_budget_and_samples_per_image(scene):
    profile = PROFILE.replace(buffer_size=310, samples_per_image=30)  # small views have >= 30 valid cells
    buf = fill_buffer(scene.mapping, TinyBackbone(), profile, "cpu", seed=0, progress=False)
    assert len(buf) == 310
    assert buf.features.dtype == torch.float16 and buf.features.shape == (310, 16)
    assert buf.pixels.dtype == torch.float32 and buf.view.dtype == torch.int64
    counts = torch.bincount(buf.view)
    assert counts.tolist() == [30] * 10 + [10] and buf.num_views == 11
    # cycling over frames: 11 views of 6 frames -> every frame used, re-augmented
    assert set(buf.source_frame.tolist()) == set(range(6))
    assert buf.bytes_per_feature() == bytes_per_feature(16) == 2 * 16 + 16
    assert not buf.features.requires_grad


def test_fill_is_deterministic_with_a_seed(scene):
    a = fill_buffer(scene.mapping, TinyBackbone(), PROFILE, "cpu", seed=3, progress=False)
    b = fill_buffer(scene.mapping, TinyBackbone(), PROFILE, "cpu", seed=3, progress=False)
    c = fill_buffer(scene.mapping, TinyBackbone(), PROFILE, "cpu", seed=4, progress=False)
    assert torch.equal(a.features, b.features) and torch.equal(a.pixels, b.pixels)
    assert not torch.equal(a.pixels, c.pixels)


def test_augmented_pose_matches_the_warped_image(scene):
    """A wall point seen at pixel p in the original frame must reproject to its warped position."""
    frame = scene.mapping[0]
    image, K = load_frame_image(frame, 64)
    rng = np.random.default_rng(1)
    profile = PROFILE.replace(aug_rotation_deg=15.0, aug_scale_min=0.7, aug_scale_max=1.4)
    view = augment(image, K, profile, rng)
    w2c = frame.world_to_cam.copy()
    w2c[:3] = view.rotation @ w2c[:3]
    # original pixel -> 3D point on the wall z=5 (world) -> augmented pixel via the new pose and K
    px = np.array([30.0, 20.0])
    ray = np.linalg.inv(K) @ np.array([px[0], px[1], 1.0])
    c2w = frame.cam_to_world
    d = c2w[:3, :3] @ ray
    world = c2w[:3, 3] + d * (5.0 - c2w[2, 3]) / d[2]
    cam = w2c[:3, :3] @ world + w2c[:3, 3]
    q = view.K @ cam
    q = q[:2] / q[2]
    # the same point in the warped image: apply the homography used by ``augment``
    H = view.K @ view.rotation @ np.linalg.inv(K)
    h = H @ np.array([px[0], px[1], 1.0])
    assert np.allclose(q, h[:2] / h[2], atol=1e-6)
    assert 0 < view.valid.mean() < 1  # rotation leaves a border outside the source image


def test_buffer_geometry_is_consistent(scene):
    """Ground-truth wall points of buffer rows reproject onto their stored pixels (pose/K bookkeeping)."""
    profile = PROFILE.replace(aug_brightness=0.0, aug_contrast=0.0)
    buf = fill_buffer(scene.mapping, TinyBackbone(), profile, "cpu", seed=0, progress=False)
    w2c = buf.world_to_cam[buf.view]
    K_inv = buf.K_inv[buf.view]
    rays = torch.einsum("bij,bj->bi", K_inv, torch.cat([buf.pixels, torch.ones(len(buf), 1)], 1))
    c2w = torch.linalg.inv(w2c)
    d = torch.einsum("bij,bj->bi", c2w[:, :3, :3], rays)
    origin = c2w[:, :3, 3]
    world = origin + d * ((5.0 - origin[:, 2]) / d[:, 2])[:, None]
    err, z = reprojection_error(world, w2c, buf.K[buf.view], buf.pixels)
    assert err.max() < 1e-2 and (z > 0).all()


def test_only_valid_and_masked_cells_are_sampled(scene):
    h, w = load_frame_image(scene.mapping[0], 64)[0].shape
    mask = np.zeros((h * 2, w * 2), bool)  # another resolution: resized nearest
    mask[:, : w] = True                    # left half only
    masks = dict.fromkeys(range(len(scene.mapping)), mask)
    profile = PROFILE.replace(aug_rotation_deg=0.0, aug_scale_min=1.0, aug_scale_max=1.0)
    buf = fill_buffer(scene.mapping, TinyBackbone(), profile, "cpu", seed=0, masks=masks, progress=False)
    assert len(buf) == 1500
    assert (buf.pixels[:, 0] < w / 2).all()


def test_empty_masks_stop_short(scene):
    masks = {i: np.zeros((4, 4), bool) for i in range(len(scene.mapping))}
    buf = fill_buffer(scene.mapping, TinyBackbone(), PROFILE, "cpu", seed=0, masks=masks, progress=False)
    assert len(buf) == 0 and buf.num_views == 0


def test_bytes_per_feature_and_paper_buffer_fits_a_24gb_gpu():
    assert bytes_per_feature(64) == 144      # xfeat: 128 B fp16 feature + pixel + view index
    assert bytes_per_feature(512) == 1040    # ace encoder
    paper = get_profile("paper")
    assert paper.buffer_size * bytes_per_feature(512) < 24e9 * 0.5  # 8.3 GB: half a 24 GB card


def torchvision_color_jitter(x: np.ndarray, rng: np.random.Generator, brightness: float, contrast: float
                             ) -> np.ndarray:
    """The reference: torchvision's documented ColorJitter on a one-channel float image in [0, 1].
    ``get_params`` draws a random permutation of the four adjustments and a factor uniform in
    [1 - v, 1 + v] for each one set; ``forward`` applies them in the permuted order;
    ``adjust_brightness`` blends with black (``clip(f x)``), ``adjust_contrast`` with the mean of the
    (grayscale) image (``clip(f x + (1 - f) mean)``); saturation and hue are unset."""
    order = rng.permutation(4)
    b = rng.uniform(1 - brightness, 1 + brightness)
    c = rng.uniform(1 - contrast, 1 + contrast)
    for fn in order:
        if fn == 0:
            x = np.clip(b * x, 0.0, 1.0)
        elif fn == 1:
            x = np.clip(c * x + (1 - c) * x.mean(), 0.0, 1.0)
    return x


def _saturating_image() -> np.ndarray:
    """A ramp over the whole grey range with a bright block: brightness > 1 clips part of it, so
    brightness-then-contrast and contrast-then-brightness differ (without clipping they commute)."""
    image = np.tile(np.linspace(0, 255, 64), (48, 1))
    image[:, 40:] = 250
    return image.astype(np.uint8)


def test_color_jitter_matches_torchvisions_statistics_over_many_draws():
    """Over 3000 views, the statistics of the jittered image follow torchvision's algorithm: the
    order of the two adjustments is random, and contrast is taken about the whole image's mean even
    when a mask limits the sampled cells (the old jitter used the mask's mean, in one fixed order)."""
    image = _saturating_image()
    K = np.array([[50.0, 0, 32], [0, 50, 24], [0, 0, 1]])
    identity = PROFILE.replace(aug_scale_min=1.0, aug_scale_max=1.0, aug_rotation_deg=0.0,
                               aug_brightness=0.3, aug_contrast=0.3)
    mask = np.zeros(image.shape, bool)
    mask[:, :20] = True  # the dark end: its mean is far from the image's
    draws, rng = 3000, np.random.default_rng(0)
    ours = np.stack([augment(image, K, identity, rng, mask=mask).image for _ in range(draws)])
    ref_rng = np.random.default_rng(12345)
    x = image.astype(np.float64) / 255.0
    theirs = np.stack([torchvision_color_jitter(x, ref_rng, 0.3, 0.3) for _ in range(draws)])
    for stat in (lambda a: a.mean((1, 2)), lambda a: (a >= 1.0 - 1e-6).mean((1, 2)),
                 lambda a: a[:, :, :20].mean((1, 2)), lambda a: a.std((1, 2))):
        a, b = stat(ours), stat(theirs)
        # means within 4 standard errors of their difference; whole distributions by a KS test
        assert abs(a.mean() - b.mean()) < 4 * np.sqrt(a.var() / draws + b.var() / draws), (a.mean(), b.mean())
        assert scipy.stats.ks_2samp(a, b).pvalue > 1e-3


def test_color_jitter_applies_the_drawn_order_exactly():
    x = _saturating_image()
    xf = x.astype(np.float64) / 255.0
    b, c = 1.25, 0.8
    brightness_first = color_jitter(x, b, c, [0, 1, 2, 3])
    contrast_first = color_jitter(x, b, c, [3, 1, 2, 0])
    bx = np.clip(b * xf, 0, 1)
    assert np.allclose(brightness_first, np.clip(c * bx + (1 - c) * bx.mean(), 0, 1), atol=1e-6)
    assert np.allclose(contrast_first, np.clip(b * np.clip(c * xf + (1 - c) * xf.mean(), 0, 1), 0, 1), atol=1e-6)
    assert not np.allclose(brightness_first, contrast_first, atol=1e-3)
    assert brightness_first.dtype == np.float32


def test_validity_follows_the_warp_and_the_mask(scene):
    """valid_at marks exactly the view pixels whose source pixel lies in the image and the mask."""
    image, K = load_frame_image(scene.mapping[0], 64)
    mask = np.zeros(image.shape, bool)
    mask[:, : image.shape[1] // 2] = True  # left half only
    profile = PROFILE.replace(aug_rotation_deg=15.0, aug_scale_min=0.8, aug_scale_max=1.2)
    view = augment(image, K, profile, np.random.default_rng(2), mask=mask)
    valid = view.valid
    assert 0.2 < valid.mean() < 0.6
    # a warped all-ones image (nearest) must agree with valid_at away from the mask's edge
    ones = cv2.warpPerspective(mask.astype(np.uint8), view.homography, view.image.shape[::-1],
                               flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT) > 0
    edge = cv2.dilate((ones ^ cv2.erode(ones.astype(np.uint8), np.ones((3, 3))).astype(bool)).astype(np.uint8),
                      np.ones((3, 3))).astype(bool)
    assert np.array_equal(valid[~edge], ones[~edge])
