"""The machine's speed right now, in one figure: single-thread fp32 matmul GFLOP/s.

Two uses share it, so that both read the same measure:

- every run records it (with the load average) in its ``extra`` JSON at its start, and ``compare``
  judges a time only where both sides' calibrations agree within ``CALIBRATION_BAND``: a time
  measured on a machine running at half speed is not a regression of the method;
- the benchmarks of ``tests/benchmarks`` express their speed targets as a ratio to
  ``reference_loop`` run interleaved with the work (``speed_vs_reference``), never as seconds: both
  loops then meet the same background load. The ratio is of CPU seconds: at load 15 on 2 cores a
  50 s render met a 3x slower reference loop but a 16x slower wall clock (a long loop averages the
  scheduler's share, a short one can fall in a quiet moment); CPU time leaves the share out and keeps
  what both loops suffer alike (shared caches, a sibling hyperthread).

One thread, because the load of other processes hurts a multi-threaded matmul far more than the
single-threaded Python work most steps do (every parallel op waits for its slowest thread), and a
ratio of two loops is only stable when both suffer alike. The matmul is the peak step's loop
(``matmul_loop``) at a small size: a few milliseconds per repetition, so the calibration's rounds
fit in well under a second and still take the best of many.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING

import numpy as np

from scrbench.benchmark.perf.timing import interleaved_rounds, sync

if TYPE_CHECKING:
    import torch

#: Side of the calibration's square matmul (2 * 256**3 = 34 MFLOP: about 1-5 ms on one core).
CALIBRATION_N = 256
#: Seconds the calibration's rounds last in all (the best round is kept).
CALIBRATION_SECONDS = 0.3
#: Two calibrations "agree" when the faster is at most this many times the slower; measured: the
#: calibration moved 1.0-1.3x between idle and two competing CPU-bound processes on 2 cores, and
#: 2-4x at load 6-9 (docs/performance.md).
CALIBRATION_BAND = 1.5


def matmul_loop(n: int, device: torch.device, dtype: torch.dtype,
                flops: float = 2e9) -> tuple[Callable[[], float], int]:
    """A loop of n x n x n matmuls of about ``flops`` FLOP in all, returning its seconds, and the
    number of matmuls per call (the peak step and the calibration time the same loop)."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    reps = max(1, int(flops // (2 * n**3)))
    a = torch.randn(n, n, device=device).to(dtype)
    b = torch.randn(n, n, device=device).to(dtype)

    def run() -> float:
        start = time.perf_counter()
        for _ in range(reps):
            torch.mm(a, b)
        sync(device)
        return time.perf_counter() - start

    return run, reps


@contextlib.contextmanager
def one_thread() -> Iterator[None]:
    """torch at one intra-op thread inside the block, the caller's count restored after it."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def reference_loop(matmuls: int = 64) -> Callable[[], float]:
    """The calibration's matmul, ``matmuls`` times (64: about 40-80 ms on one core, long enough not to
    sit inside one scheduler slice), as a loop for ``interleaved_rounds``: a speed target becomes "the
    work runs at least 1/K times as fast as this loop", K measured on idle and loaded cores
    (docs/performance.md)."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    run, _ = matmul_loop(CALIBRATION_N, torch.device("cpu"), torch.float32, flops=2 * CALIBRATION_N**3 * matmuls)

    def timed() -> float:
        with one_thread():
            return run()

    return timed


def cpu_rounds(loops: dict[str, Callable[[], float]], repeats: int,
               min_seconds: float = 0.0) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """``interleaved_rounds`` of ``loops`` and ``reference_loop`` (as ``"reference"``): (wall seconds,
    CPU seconds) per loop and round, the warm-up calls left out of the CPU seconds."""
    cpu: dict[str, list[float]] = {name: [] for name in [*loops, "reference"]}

    def clocked(name: str, fn: Callable[[], float]) -> Callable[[], float]:
        def run() -> float:
            start = time.process_time()
            wall = fn()
            cpu[name].append(time.process_time() - start)
            return wall
        return run

    clocks = {name: clocked(name, fn) for name, fn in {**loops, "reference": reference_loop()}.items()}
    rounds = interleaved_rounds(clocks, repeats, min_seconds)
    return rounds, {name: seconds[1:] for name, seconds in cpu.items()}  # the first call warmed up


def cpu_speed_ratio(cpu: dict[str, list[float]], fast: str, slow: str = "reference") -> float:
    """Median over rounds of ``slow`` CPU seconds / ``fast`` CPU seconds (higher: ``fast`` is faster)."""

    return float(np.median(np.asarray(cpu[slow]) / np.maximum(np.asarray(cpu[fast]), 1e-9)))


def speed_vs_reference(work: Callable[[], float], repeats: int,
                       min_seconds: float = 0.0) -> tuple[dict[str, list[float]], float]:
    """``work`` (a loop returning its wall seconds) interleaved with ``reference_loop``: (the rounds'
    wall seconds per loop, the median over rounds of reference CPU seconds / work CPU seconds).
    Higher is faster: "the work runs as fast as this many reference loops"."""
    rounds, cpu = cpu_rounds({"work": work}, repeats, min_seconds)
    return rounds, cpu_speed_ratio(cpu, "work")


def load_average() -> float | None:
    """The 1-minute load average (None where the OS has none)."""
    try:
        return round(os.getloadavg()[0], 2)
    except (AttributeError, OSError):
        return None


def calibrate(seconds: float = CALIBRATION_SECONDS) -> dict[str, float | None]:
    """The machine's state now: the best single-thread fp32 GFLOP/s of the calibration matmul over
    ``seconds``, and the 1-minute load average. What a run stores in ``extra["machine"]``."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    n = CALIBRATION_N
    run, reps = matmul_loop(n, torch.device("cpu"), torch.float32, flops=2 * n**3 * 8)
    with one_thread():
        best = min(interleaved_rounds({"matmul": run}, 3, seconds)["matmul"])
    return {"calibration_gflops": round(2 * n**3 * reps / best / 1e9, 2), "load_average": load_average()}


def calibrations_agree(a: float | None, b: float | None, band: float = CALIBRATION_BAND) -> bool | None:
    """Whether two calibrations (GFLOP/s) are within ``band`` of each other; None when either is unknown
    (a run recorded before runs carried one)."""
    if not a or not b:
        return None
    return max(a, b) / min(a, b) <= band
