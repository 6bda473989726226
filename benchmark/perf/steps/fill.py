"""Buffer fill against the bare backbone forward on the same images."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

from scrbench.benchmark.perf.fixtures import planar_scene
from scrbench.benchmark.perf.steps.base import BenchStep
from scrbench.benchmark.perf.timing import interleaved_best, sync
from scrbench.methods.profiles import get_profile

if TYPE_CHECKING:
    import torch

    from scrbench.benchmark.perf.sizes import BenchSize


def bench_fill(size: BenchSize, device: torch.device, workdir: Path) -> dict[str, float]:
    """fill_buffer (augmentation, sampling, copies) against the bare xfeat forward on the same
    images: same size (no scale augmentation), same count, images decoded beforehand for both.

    Two bare loops: one image per forward (how ACE fills its buffer: ``fill_vs_backbone_ratio``)
    and the fill's own batch (``fill_vs_batched_backbone_ratio``: what the fill adds to its forward
    passes, i.e. its overhead)."""
    # lazy: loads torch ~6 s, cv2 ~0.4 s (cold); not every user of this module needs it
    import torch

    from scrbench.methods.common.backbones import create_backbone
    from scrbench.methods.common.buffer import fill_buffer
    from scrbench.methods.common.images import load_frame_image

    scene = planar_scene(workdir / "fill", n_mapping=6, n_queries=1, size=(240, 320))
    frames = scene.mapping
    profile = get_profile("cpu").replace(image_height=240, aug_scale_min=1.0, aug_scale_max=1.0)
    profile = profile.replace(buffer_size=size.fill_views * profile.samples_per_image)
    backbone = create_backbone("xfeat", device=device)
    images = [load_frame_image(f, profile.image_height) for f in frames]
    tensors = [torch.from_numpy(im).to(device=device, dtype=torch.float32)[None, None] / 255 for im, _ in images]
    batch = max(1, profile.fill_batch)
    batches = [torch.cat([tensors[(i + j) % len(tensors)] for j in range(min(batch, size.fill_views - i))])
               for i in range(0, size.fill_views, batch)]
    views: list[int] = []

    def forward(inputs: list[torch.Tensor]) -> float:
        start = time.perf_counter()
        with torch.no_grad():
            for x in inputs:
                backbone(x)
        sync(device)
        return time.perf_counter() - start

    def fill() -> float:
        start = time.perf_counter()
        buf = fill_buffer(frames, backbone, profile, device, seed=0, progress=False, images=images)
        sync(device)
        views.append(buf.num_views)
        return time.perf_counter() - start

    one_by_one = [tensors[i % len(tensors)] for i in range(size.fill_views)]
    # one fill is a fraction of a second: five rounds at least, or one slow scheduler slice decides
    best = interleaved_best({"bare": lambda: forward(one_by_one), "batched": lambda: forward(batches),
                             "fill": fill}, max(size.repeats, 5))
    if views[-1] != size.fill_views:
        raise RuntimeError(f"fill made {views[-1]} views, expected {size.fill_views}")
    fill_ips, bare_ips = size.fill_views / best["fill"], size.fill_views / best["bare"]
    batched_ips = size.fill_views / best["batched"]
    return {"fill_images_per_s": fill_ips, "fill_features_per_s": fill_ips * profile.samples_per_image,
            "fill_backbone_images_per_s": bare_ips, "fill_batched_backbone_images_per_s": batched_ips,
            "fill_vs_backbone_ratio": fill_ips / bare_ips, "fill_vs_batched_backbone_ratio": fill_ips / batched_ips}


STEP = BenchStep("fill", bench_fill, "buffer fill against the bare xfeat forward, one image and one batch at a time",
                 uses_workdir=True)
