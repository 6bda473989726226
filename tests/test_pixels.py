"""Pixel thresholds scale with the image height from one owner (methods.common.pixels)."""

from __future__ import annotations

import pytest
import torch

from scrbench.methods.common.losses import reprojection_tau, validity
from scrbench.methods.common.pixels import PIXEL_FIELDS, pixel_scale, scaled_px, thresholds
from scrbench.methods.profiles import get_profile
from scrbench.methods.registry import create_method

PAPER, CPU, QUICK = (get_profile(n) for n in ("paper", "cpu", "quick"))


def test_thresholds_at_240_px_are_half_of_480_pxs():
    assert (pixel_scale(PAPER), pixel_scale(QUICK)) == (1.0, 0.5)
    assert pixel_scale(CPU) == pytest.approx(368 / 480)
    at_480, at_240 = thresholds(PAPER), thresholds(QUICK.replace(**{f: getattr(PAPER, f) for f in PIXEL_FIELDS}))
    assert at_480 == {"inlier_threshold_px": 10.0, "ransac_max_error_px": 100.0, "repro_tau_max": 50.0,
                      "max_repro_error": 1000.0, "clamp_min_px": 1.0}
    assert at_240 == {k: v / 2 for k, v in at_480.items()}
    with pytest.raises(KeyError, match="not a pixel threshold"):
        scaled_px(PAPER, "min_depth")


def test_every_consumer_reads_the_scaled_thresholds():
    # the loss's clamp falls from 25.5 to 0.5 px at 240 px (51 -> 1 at 480)
    assert (reprojection_tau(0.0, QUICK), reprojection_tau(1.0, QUICK)) == (25.5, 0.5)
    assert (reprojection_tau(0.0, PAPER), reprojection_tau(1.0, PAPER)) == (51.0, 1.0)
    error, depth = torch.tensor([400.0, 600.0]), torch.tensor([5.0, 5.0])
    assert validity(error, depth, QUICK).tolist() == [True, False]   # 500 px limit at 240 px
    assert validity(error, depth, PAPER).tolist() == [True, True]
    for profile, solver in ((QUICK, "opencv"), (QUICK, "dsac"), (PAPER, "dsac")):
        method = create_method("ace", profile.replace(pose_solver=solver, backbone="xfeat"))
        ps = method.pose_solver()
        assert ps.threshold_px == 10.0 * pixel_scale(profile)
        if solver == "dsac":
            assert ps.options["max_reprojection_px"] == 100.0 * pixel_scale(profile)
        assert method.provenance()["pixel_scale"] == pixel_scale(profile)


def test_the_scale_is_hashed_where_it_is_not_one():
    quick = create_method("ace", QUICK).config
    assert quick.identity()["pixel_scale"] == 0.5
    assert "pixel_scale" not in create_method("ace", PAPER.replace(backbone="xfeat")).config.identity()
    taller = create_method("ace", QUICK.replace(image_height=480)).config
    assert "pixel_scale" not in taller.identity()
