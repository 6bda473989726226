"""The buffer samples as ACE's loader does: 1024 cells per view with replacement (a small mask still gives
its full share), each view its own scale at ``paper`` (``fill_batch = 1``), the image padded by
reflection where the rotation leaves its frame while validity comes from the source and the mask."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from helpers.methods import TinyBackbone, planar_scene
from helpers.profiles import TINY

from scrbench.methods.common.buffer import augment, fill_buffer
from scrbench.methods.common.images import load_frame_image
from scrbench.methods.profiles import PROFILES

PROFILE = TINY.replace(image_height=64, buffer_size=1500)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return planar_scene(tmp_path_factory.mktemp("wall"))


def test_a_small_mask_still_gives_every_view_its_full_share(scene):
    h, w = load_frame_image(scene.mapping[0], 64)[0].shape
    mask = np.zeros((h, w), bool)
    mask[20:28, 36:52] = True  # two cells of the 8x8 grid
    profile = PROFILE.replace(buffer_size=300, samples_per_image=50, aug_rotation_deg=0.0, aug_scale_min=1.0,
                              aug_scale_max=1.0)
    buf = fill_buffer(scene.mapping, TinyBackbone(), profile, "cpu", seed=0, progress=False,
                      masks=dict.fromkeys(range(len(scene.mapping)), mask))
    assert len(buf) == 300 and torch.bincount(buf.view).tolist() == [50] * 6
    cells = {tuple(p) for p in buf.pixels.tolist()}
    assert cells == {(36.0, 20.0), (44.0, 20.0)}  # the centres of the mask's two cells, drawn again and again


def test_samples_are_drawn_with_replacement(scene):
    profile = PROFILE.replace(buffer_size=400, samples_per_image=200)  # more draws than a 48-cell view has
    buf = fill_buffer(scene.mapping, TinyBackbone(), profile, "cpu", seed=1, progress=False)
    first = buf.view == 0
    assert int(first.sum()) == 200
    assert len({tuple(p) for p in buf.pixels[first].tolist()}) < 200


def test_paper_draws_a_scale_per_view_and_the_cpu_profiles_per_batch(scene):
    assert PROFILES["paper"].fill_batch == 1 and PROFILES["cpu"].fill_batch == 4
    focal = {}
    for batch in (1, 4):
        profile = PROFILE.replace(fill_batch=batch, buffer_size=16 * 20, samples_per_image=20)
        buf = fill_buffer(scene.mapping, TinyBackbone(), profile, "cpu", seed=2, progress=False)
        focal[batch] = buf.K[:, 0, 0].tolist()
    # every view its own scale (focal lengths follow the rounded view width, so two draws can tie)
    assert len(set(focal[1])) >= 12 and all(len(set(focal[1][i:i + 4])) > 1 for i in range(0, 16, 4))
    groups = [focal[4][i:i + 4] for i in range(0, 16, 4)]  # four views of one scale per forward
    assert all(len(set(g)) == 1 for g in groups) and len({g[0] for g in groups}) == 4


def test_the_image_is_padded_by_reflection_and_validity_comes_from_the_source(scene):
    image, K = load_frame_image(scene.mapping[0], 64)
    profile = PROFILE.replace(aug_rotation_deg=15.0, aug_brightness=0.0, aug_contrast=0.0, aug_scale_min=1.2,
                              aug_scale_max=1.2)
    rng = np.random.default_rng(0)
    view = augment(image, K, profile, rng)
    outside = ~view.valid
    assert 0.02 < outside.mean() < 0.5  # the rotation leaves corners outside the source image
    h, w = view.image.shape
    # the jitter runs on the source image first, so the warp interpolates its float values
    reflected = cv2.warpPerspective(image.astype(np.float32) / 255, view.homography, (w, h), flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_REFLECT_101)
    assert np.allclose(view.image, reflected, atol=1e-5)
    # no black corners: the padded pixels look like the image, not like zeros
    assert view.image[outside].mean() > 0.5 * image.mean() / 255
    assert (view.image[outside] == 0).mean() < 0.05
