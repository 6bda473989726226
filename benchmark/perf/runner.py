"""Run the registered benchmark steps in order and merge their figures into one flat dict."""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from scrbench.benchmark.execution.cpus import usable_cpus
from scrbench.benchmark.perf.calibration import load_average
from scrbench.benchmark.perf.machine import machine_info
from scrbench.benchmark.perf.sizes import BenchSize, get_size
from scrbench.benchmark.perf.steps import resolve_steps

if TYPE_CHECKING:
    import torch


@dataclass
class BenchResult:
    """One bench run: its size, the machine, the figures, and notes on how to read them."""

    size: str
    info: dict[str, object]
    figures: dict[str, float]
    notes: dict[str, str]

    def as_json(self) -> dict[str, object]:
        return {"size": self.size, **self.info, **self.figures, "notes": self.notes}


def load_note(info: dict[str, object]) -> str | None:
    """A warning when the load average exceeds the threads: ratios are then distorted."""
    load, threads = info.get("load_avg_1min"), info.get("threads")
    if isinstance(load, float) and isinstance(threads, int) and threads > 1 and load > threads:
        # measured: at load ~3-9 on 2 cores, 2 threads made the fill ratio 0.18 and the trainer ratio
        # 0.56 (every small op waits at a thread barrier), 1 thread gave 0.84 and 0.95
        return (f"load average {load:.1f} > {threads} threads: ratios and throughputs are "
                "distorted by thread barriers; rerun with --threads 1 or on an idle machine")
    return None


def busy_threads(threads: int | None) -> tuple[int | None, str | None]:
    """The torch threads to run with: ``threads`` when given; else 1 when the load average already
    exceeds the usable cores (and a note saying so), else None (the usable cores). Measured: at load 16
    on 2 cores a smoke fill took 48 s on 2 threads (each small op waits at a barrier for a thread the
    scheduler parked), and the quick size's memory step ran past 9 minutes at load 7."""
    if threads is not None:
        return threads, None
    load, cores = load_average(), usable_cpus()
    if load is None or cores < 2 or load <= cores:
        return None, None
    return 1, (f"load average {load:.1f} > {cores} usable cores at the start: measured on 1 torch thread "
               "(--threads N to choose)")


def run_all(size: BenchSize | str, device: torch.device | str | None = None,
            progress: Callable[[str], None] | None = None, steps: Sequence[str] | None = None,
            threads: int | None = None) -> BenchResult:
    """The registered steps (``steps``: only these, None: all), in run order, each in a scratch
    folder of its own; unknown step names fail before anything runs. ``threads`` None: the usable
    cores, or 1 on a machine already busier than its cores (``busy_threads``). Each step's wall time is
    ``step_<name>_seconds`` ("_seconds", not "_s": compare leaves it unjudged, since a step's wall
    time tracks the machine's load)."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    from scrbench.methods.device import resolve_device

    size = get_size(size) if isinstance(size, str) else size
    chosen = resolve_steps(steps)
    dev = torch.device(resolve_device(None if device is None else str(device)))
    notes: dict[str, str] = {}
    threads, chosen_note = busy_threads(threads)
    if chosen_note:
        notes["threads"] = chosen_note
    info = machine_info(dev, threads)
    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="scrbench-bench-") as tmp:
        for step in chosen:
            if progress:
                progress(step.name)
            start = time.perf_counter()
            figures.update(step.run(size, dev, Path(tmp) / step.name, figures, notes))
            figures[f"step_{step.name}_seconds"] = time.perf_counter() - start
    note = load_note(info)
    if note:
        notes["load"] = note
    notes["size"] = str(asdict(size))
    return BenchResult(size.name, info, figures, notes)
