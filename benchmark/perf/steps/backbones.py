"""The bare backbone forward: images/s and FLOP/s of each (backbone, image size) case."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from scrbench.benchmark.perf.steps.base import BenchStep
from scrbench.benchmark.perf.timing import interleaved_best, sync

if TYPE_CHECKING:
    from collections.abc import Callable

    import torch

    from scrbench.benchmark.perf.sizes import BenchSize


def gray_tensor(h: int, w: int, device: torch.device, seed: int = 0) -> torch.Tensor:
    """A random 1 x 1 x h x w image in [0, 1] (the speed of a forward does not depend on content)."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    g = torch.Generator().manual_seed(seed)
    return torch.rand(1, 1, h, w, generator=g).to(device)


def conv_flops(model: torch.nn.Module, x: torch.Tensor) -> float:
    """FLOPs of one forward of ``model`` on ``x``, as torch's flop counter counts them."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        model(x)
    return float(counter.get_total_flops())


def bench_backbones(size: BenchSize, device: torch.device,
                    peaks: dict[str, float] | None = None) -> dict[str, float]:
    """Images/s of the bare forward (no grad): xfeat at 320x240 and 640x480, the ACE encoder
    architecture (random weights: the speed does not depend on them) at 640x480; FLOP/s of each,
    and the headline FLOP/s as a fraction of the fp32 peak in ``peaks`` (the backbone runs in fp32,
    no autocast) when that was measured."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    from scrbench.methods.common.backbones import AceEncoder, create_backbone

    models = {"xfeat": create_backbone("xfeat", device=device), "ace": AceEncoder().to(device).eval()}
    cases = {f"{name}_{w}x{h}": (models[name], h, w) for name, h, w in size.backbone_sizes}
    loops: dict[str, Callable[[], float]] = {}
    flops = {}
    for name, (model, h, w) in cases.items():
        x = gray_tensor(h, w, device)
        flops[name] = conv_flops(model, x)

        def run(model: torch.nn.Module = model, x: torch.Tensor = x) -> float:
            start = time.perf_counter()
            with torch.no_grad():
                for _ in range(size.backbone_images):
                    model(x)
            sync(device)
            return time.perf_counter() - start

        loops[name] = run
    best = interleaved_best(loops, size.repeats)
    out: dict[str, float] = {}
    for name, seconds in best.items():
        ips = size.backbone_images / seconds
        out[f"backbone_{name}_images_per_s"] = ips
        out[f"backbone_{name}_gflop_per_image"] = flops[name] / 1e9
        out[f"backbone_{name}_flops_per_s"] = ips * flops[name]
    # the headline figure: the first case (xfeat, the harness's backbone, at the cpu profile's 320x240)
    out["backbone_flops_per_s"] = out[f"backbone_{next(iter(cases))}_flops_per_s"]
    peak = (peaks or {}).get("peak_fp32_flops_per_s")
    if peak:
        out["backbone_peak_fraction"] = out["backbone_flops_per_s"] / peak
    return out


STEP = BenchStep("backbones", bench_backbones, "images/s and FLOP/s of the bare xfeat and ACE-encoder forward",
                 reads_peaks=True)
