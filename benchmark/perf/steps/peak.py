"""The empirical peak: the best FLOP/s of a large square matmul in fp32 and bf16 (the precisions the
hot paths run in), and on a CPU the theoretical peaks of ``machine`` beside it."""

from __future__ import annotations

from typing import TYPE_CHECKING

from scrbench.benchmark.perf.calibration import matmul_loop
from scrbench.benchmark.perf.machine import theoretical_peaks
from scrbench.benchmark.perf.steps.base import BenchStep
from scrbench.benchmark.perf.timing import interleaved_best

if TYPE_CHECKING:
    import torch

    from scrbench.benchmark.perf.sizes import BenchSize


def bench_peak(size: BenchSize, device: torch.device) -> dict[str, float]:
    """Best FLOP/s of an n x n x n matmul in fp32 and bf16 (the empirical peak of each precision)."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    n = size.matmul_n
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = False  # fp32 means fp32
    loops = {}
    for name, dtype in (("fp32", torch.float32), ("bf16", torch.bfloat16)):
        loops[name], reps = matmul_loop(n, device, dtype)  # ~2 GFLOP per repetition
    best = interleaved_best(loops, size.repeats, size.peak_seconds)
    out = {f"peak_{name}_flops_per_s": 2 * n**3 * reps / seconds for name, seconds in best.items()}
    if device.type == "cpu":
        out.update(theoretical_peaks(torch.get_num_threads()))
    return out


STEP = BenchStep("peak", bench_peak, "best matmul FLOP/s in fp32 and bf16, and the CPU's theoretical peaks")
