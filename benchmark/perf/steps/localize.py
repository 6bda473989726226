"""Localization per query against what it is made of: the backbone forward, the head forward and the
pose solver, each timed alone on the same queries."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, cast

from scrbench.benchmark.perf.fixtures import planar_scene
from scrbench.benchmark.perf.steps.base import BenchStep
from scrbench.benchmark.perf.timing import interleaved_best, sync
from scrbench.methods.profiles import get_profile

if TYPE_CHECKING:
    from collections.abc import Callable

    import torch

    from scrbench.benchmark.perf.sizes import BenchSize
    from scrbench.methods.ace.method import AceMethod
    from scrbench.methods.common.inference import CoordinateHead

#: The profile the queries are localized under: the demo's (its image height, head and pose solver).
LOCALIZE_PROFILE = "quick"


def bench_localize(size: BenchSize, device: torch.device, workdir: Path) -> dict[str, float]:
    """``localize`` of an ACE model (``LOCALIZE_PROFILE``, mapped for one short epoch on a generated
    planar scene: the solver's time depends on the inliers, so the head is trained, not random) against
    its parts on the same query images: the backbone's forward, the head's forward on those features,
    and the pose solver on the head's correspondences (same seeds), interleaved. The rest
    (``localize_other_ms``) is image loading and the glue between them."""
    # lazy: loads torch ~6 s, cv2 ~0.4 s (cold); not every user of this module needs it
    import torch

    from scrbench.methods.common.backbones import cell_centers
    from scrbench.methods.common.images import load_frame_image
    from scrbench.methods.registry import create_method
    from scrbench.seeds import derive_seed

    queries = max(2, size.pose_queries)
    scene = planar_scene(workdir / "scene", n_mapping=6, n_queries=queries, size=(240, 320), seed=2)
    profile = get_profile(LOCALIZE_PROFILE).replace(epochs=1, buffer_size=8192)
    method = cast("AceMethod", create_method("ace", profile, str(device)))
    model = method.map(scene, workdir / "model", seed=0, progress=False)
    head = cast("CoordinateHead", method.load_model_head(model))
    solver, backbone = method.pose_solver(), method.backbone()
    frames = list(scene.queries)
    seeds = [derive_seed(model.seed, "localize", f.id) for f in frames]
    images = [load_frame_image(f, profile.image_height) for f in frames]
    tensors = [torch.from_numpy(im).to(device=device, dtype=torch.float32)[None, None] / 255.0 for im, _ in images]
    with torch.no_grad():
        features = [backbone(t)[0] for t in tensors]
        rows = [f.reshape(f.shape[0], -1).T for f in features]
        coords = [head.coordinates(head.trunk(r)).float().cpu().numpy() for r in rows]
    pixels = [cell_centers(f.shape[1], f.shape[2], backbone.stride).reshape(-1, 2) for f in features]

    def timed_loop(work: Callable[[], object]) -> Callable[[], float]:
        def run() -> float:
            start = time.perf_counter()
            with torch.no_grad():
                work()
            sync(device)
            return time.perf_counter() - start
        return run

    loops = {
        "localize": timed_loop(lambda: method.localize(model, frames)),
        "backbone": timed_loop(lambda: [backbone(t) for t in tensors]),
        "head": timed_loop(lambda: [head.coordinates(head.trunk(r)) for r in rows]),
        "solver": timed_loop(lambda: [solver.solve(p, c, K, seed=s)
                                      for p, c, (_, K), s in zip(pixels, coords, images, seeds, strict=True)]),
    }
    best = interleaved_best(loops, size.repeats)
    ms = {name: 1000 * seconds / len(frames) for name, seconds in best.items()}
    parts = ms["backbone"] + ms["head"] + ms["solver"]
    return {"localize_query_ms": ms["localize"], "localize_backbone_ms": ms["backbone"],
            "localize_head_ms": ms["head"], "localize_solver_ms": ms["solver"],
            "localize_other_ms": max(0.0, ms["localize"] - parts),
            "localize_vs_parts_ratio": parts / ms["localize"]}


STEP = BenchStep("localize", bench_localize, "localization per query against the backbone, head and solver alone",
                 uses_workdir=True)
