"""Export of every paper table (CSV, wide CSV, LaTeX) from the reference numbers."""

from __future__ import annotations

import itertools
from pathlib import Path

from scrbench.benchmark.perf.calibration import speed_vs_reference
from scrbench.benchmark.perf.sizes import BenchSize
from scrbench.benchmark.perf.steps.base import BenchStep
from scrbench.benchmark.perf.timing import timed


def bench_tables(size: BenchSize, workdir: Path) -> dict[str, float]:
    """write_tables of every paper table (CSV + wide CSV + LaTeX) from the reference numbers, each
    repetition into a fresh folder (no file is overwritten in place); with its speed against the
    calibration matmul in the same rounds (what the CI benchmark checks)."""
    from scrbench.benchmark.presentation.tables import write_tables

    counter = itertools.count()

    def export() -> float:
        return timed(lambda: write_tables(workdir / f"tables{next(counter)}", None))

    rounds, vs_reference = speed_vs_reference(export, size.repeats)
    return {"tables_export_s": min(rounds["work"]), "tables_vs_reference_ratio": vs_reference}


STEP = BenchStep("tables", bench_tables, "seconds to write every paper table (CSV and LaTeX)", uses_device=False,
                 uses_workdir=True)
