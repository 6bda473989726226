"""Pixel thresholds at other image heights: the one owner of their scaling.

ACE's pixel thresholds (the 10 px inlier threshold and its soft-inlier sigmoid, the reprojection
clamp falling from 51 to 1 px, the 100 px error clamp of DSAC*'s scoring, the 1000 px validity
limit of the loss) are its values for images 480 px high. A profile that works at another height
(``cpu``: 368 px, ``quick``: 240 px) sees every error in its own, coarser or finer, pixels, so the
same threshold would mean another angle: 10 px at 240 px is 20 px at ACE's height. Every threshold
is therefore the profile's value (stated at 480 px, as ACE states it) times
``image_height / REFERENCE_HEIGHT``; ``paper`` (480 px) is unchanged. The factor is recorded with
every run (``provenance["pixel_scale"]``) and, where it is not 1, hashed with the configuration.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from scrbench.methods.profiles import Profile

#: The image height (px) ACE's pixel thresholds are given at.
REFERENCE_HEIGHT = 480
#: The profile fields that are pixel lengths at ``REFERENCE_HEIGHT``. The soft-inlier sharpness
#: (``ransac_inlier_beta``) is a factor over the threshold, so it follows the threshold by itself.
PIXEL_FIELDS = ("inlier_threshold_px", "ransac_max_error_px", "repro_tau_max", "max_repro_error")
#: The reprojection clamp's floor (px at ``REFERENCE_HEIGHT``): ACE's ``repro_loss_soft_clamp_min``.
CLAMP_MIN_PX = 1.0


def pixel_scale(profile: Profile) -> float:
    """``image_height / 480``: what one of ACE's pixels is in the profile's images."""
    return float(profile.image_height) / REFERENCE_HEIGHT


def scaled_px(profile: Profile, field: str) -> float:
    """The pixel threshold ``field`` of ``profile`` in the profile's own pixels."""
    if field not in PIXEL_FIELDS:
        raise KeyError(f"{field!r} is not a pixel threshold; pixel thresholds: {', '.join(PIXEL_FIELDS)}")
    return float(getattr(profile, field)) * pixel_scale(profile)


def thresholds(profile: Profile) -> dict[str, float]:
    """Every pixel threshold as the profile's images see it (docs/profiles.md prints these)."""
    out = {field: scaled_px(profile, field) for field in PIXEL_FIELDS}
    out["clamp_min_px"] = CLAMP_MIN_PX * pixel_scale(profile)
    return out
