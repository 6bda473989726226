"""EGFS's mask step, per image: error map, segments expansion, confidence refinement."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, cast

from scrbench.benchmark.perf.calibration import speed_vs_reference
from scrbench.benchmark.perf.fixtures import planar_scene
from scrbench.benchmark.perf.steps.base import BenchStep
from scrbench.methods.profiles import get_profile

if TYPE_CHECKING:
    import torch

    from scrbench.benchmark.perf.sizes import BenchSize
    from scrbench.methods.egfs.method import EgfsMethod


def bench_masks(size: BenchSize, device: torch.device, workdir: Path) -> dict[str, float]:
    """One EGFS mask step per image (error map under the GT pose, segments expansion of the 10 %
    lowest-error cells, confidence refinement), the segmentation cache cleared before each image
    (a first sight, the cost of round 1). Untrained head: the cost does not depend on its weights.
    ``mask_vs_reference_ratio``: the calibration matmul's seconds per image's mask step, both in the
    same interleaved rounds, in CPU seconds (what the CI benchmark checks instead of seconds)."""
    # lazy: loads torch ~6 s, cv2 ~0.4 s (cold); not every user of this module needs it
    from scrbench.methods.common.images import load_frame_image
    from scrbench.methods.egfs import create_egfs

    profile = get_profile("cpu")
    scene = planar_scene(workdir / "masks", n_mapping=size.masks_images, n_queries=1, size=(240, 320), seed=1)
    frames = scene.mapping
    method = cast("EgfsMethod", create_egfs(profile, device=str(device)))
    images = [load_frame_image(f, profile.image_height) for f in frames]
    head = method.new_head(frames).to(device).eval()
    expander = method.expander()
    timings: dict[str, float] = {}

    def run() -> float:
        timings.clear()
        start = time.perf_counter()
        for frame, (image, K) in zip(frames, images, strict=True):
            if hasattr(expander, "clear_cache"):
                expander.clear_cache()
            method.image_masks(frame, image, K, head, timings)
        return time.perf_counter() - start

    best_total, best_parts = math.inf, {}

    def keep_best() -> float:
        nonlocal best_total, best_parts
        total = run()
        if total < best_total:
            best_total, best_parts = total, dict(timings)
        return total

    _, vs_reference = speed_vs_reference(keep_best, size.repeats)
    n = len(frames)
    return {"mask_image_s": best_total / n, "mask_images_per_s": n / best_total,
            "mask_vs_reference_ratio": vs_reference * n,
            **{f"mask_{k}_s": v / n for k, v in best_parts.items()}}


STEP = BenchStep("masks", bench_masks, "seconds per image of EGFS's mask step (error map, expansion, refinement)",
                 uses_workdir=True)
