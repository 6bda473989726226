"""Timing helpers of the benchmark steps.

The machine is shared and its absolute speed drifts by 2x over seconds, so a ratio of two loops is
measured *within one call*, the loops interleaved (A B, B A, A B, ...): both then run under the same
background load, and neither always runs first. ``interleaved_best`` keeps the best repetition of
each loop; for two near-equal loops ``median_speed_ratio`` takes the median of the per-round ratios
instead, which one outlier round cannot move.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch


#: Rounds ``interleaved_rounds`` runs at most while it waits for ``min_seconds`` to pass.
MAX_ROUNDS = 1000


def interleaved_rounds(loops: dict[str, Callable[[], float]], repeats: int,
                       min_seconds: float = 0.0) -> dict[str, list[float]]:
    """Run each loop (returning seconds) once to warm up, then ``repeats`` rounds, and more until the
    rounds took ``min_seconds`` in all, every other round in reverse order (A B, B A, ...); every
    round's seconds per loop. Interleaving puts the loops under the same background load; reversing
    keeps a loop from always paying for (or profiting from) coming first in its round; a time floor
    keeps loops of a few milliseconds from being measured only inside one slow moment."""
    for fn in loops.values():
        fn()
    rounds: dict[str, list[float]] = {k: [] for k in loops}
    order = list(loops.items())
    start = time.perf_counter()
    r = 0
    while r < max(1, repeats) or (time.perf_counter() - start < min_seconds and r < MAX_ROUNDS):
        for k, fn in (order if r % 2 == 0 else order[::-1]):
            rounds[k].append(fn())
        r += 1
    return rounds


def interleaved_best(loops: dict[str, Callable[[], float]], repeats: int,
                     min_seconds: float = 0.0) -> dict[str, float]:
    """The fastest round of each loop (see ``interleaved_rounds``)."""
    return {k: min(v) for k, v in interleaved_rounds(loops, repeats, min_seconds).items()}


def median_speed_ratio(rounds: dict[str, list[float]], fast: str, reference: str) -> float:
    """Median over rounds of reference seconds / ``fast`` seconds: a ratio of two near-equal loops
    that one outlier round on either side cannot move (a best-of-N ratio can: one lucky
    reference round decides it)."""
    return float(np.median(np.asarray(rounds[reference]) / np.asarray(rounds[fast])))


def timed(fn: Callable[[], object]) -> float:
    """Seconds one call of ``fn`` takes."""
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def sync(device: torch.device) -> None:
    """Wait for the device's queued work, so a timer around GPU work measures the work."""
    if device.type == "cuda":
        import torch

        torch.cuda.synchronize(device)


def set_threads(n: int | None = None) -> int:
    """Intra-op threads: ``n``, or the usable cores (affinity and cgroup quota). On a machine loaded by
    other processes fewer threads can be much faster (every parallel op waits at a barrier for a thread
    the scheduler has parked: measured 8x per trainer step with 2 threads vs 1 at load 9 on 2 cores)."""
    import torch

    from scrbench.benchmark.execution.cpus import usable_cpus

    if n is None:
        n = usable_cpus()
    torch.set_num_threads(int(n))
    return int(n)
