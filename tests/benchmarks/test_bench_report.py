"""Speed of the HTML report: a demo-sized store (2 scenes x 15 methods, 20 queries each, two methods
with two seeds, EGFS mask records, a failed job, bench figures) renders from scratch at no more than
``FRESH_VS_REFERENCE`` times the calibration matmul (``perf.calibration.reference_loop``: idle, a render
of about 15 s on idle cores), and a second render into the same folder reuses every figure and takes at most half
the time of a fresh one.

No seconds are asserted (CI runs on a busy machine): both targets are ratios of the CPU seconds of loops
measured in this process, interleaved (``perf.calibration.cpu_rounds``), so both sides meet the same load,
recorded by default and checked with ``--bench-targets`` (tests/benchmarks/conftest.py). The bands are
in docs/performance.md (measured idle and beside two CPU-bound processes). That a re-render redraws
no figure is asserted always.
"""

from __future__ import annotations

import itertools
import shutil

import pytest
from helpers.report import build_report_store

from scrbench.benchmark.perf.calibration import cpu_rounds, cpu_speed_ratio
from scrbench.benchmark.perf.targets import Target
from scrbench.benchmark.perf.timing import timed
from scrbench.benchmark.presentation.report import write_html_report

#: A fresh render at most this many calibration-matmul loops, in CPU seconds: measured 333 (in a CI run), 430
#: (idle) and 474 (beside two CPU-bound processes) on 2 cores; about twice the highest (docs/performance.md).
FRESH = Target("report_fresh_vs_reference", "<=", 900.0, "a fresh render's CPU seconds in calibration loops")
#: A re-render at most this fraction of a fresh render's time.
RERENDER = Target("report_rerender_fraction", "<=", 0.5, "a re-render's CPU seconds as a fraction of a fresh one's")


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return build_report_store(tmp_path_factory.mktemp("bench-report"))


@pytest.mark.benchmark(group="report")
def test_fresh_render_and_rerender(benchmark, store, tmp_path, speed_targets):
    reused = tmp_path / "reused"
    write_html_report(store, reused)
    drawn = {p: p.stat().st_mtime_ns for p in (reused / "figures").iterdir()}
    fresh_dirs = (tmp_path / f"fresh{i}" for i in itertools.count())

    def fresh() -> float:
        out = next(fresh_dirs)
        seconds = timed(lambda: write_html_report(store, out))
        shutil.rmtree(out)
        return seconds

    loops = {"fresh": fresh, "rerender": lambda: timed(lambda: write_html_report(store, reused))}
    rounds, cpu = benchmark.pedantic(cpu_rounds, args=(loops, 3), rounds=1, iterations=1)
    assert {p: p.stat().st_mtime_ns for p in (reused / "figures").iterdir()} == drawn  # nothing redrawn
    fresh_units = 1 / cpu_speed_ratio(cpu, "fresh")
    rerender_fraction = 1 / cpu_speed_ratio(cpu, "rerender", "fresh")
    benchmark.extra_info.update(fresh_vs_reference=fresh_units, rerender_fraction=rerender_fraction,
                                fresh_s=min(rounds["fresh"]), rerender_s=min(rounds["rerender"]))
    print(f"\nreport of a demo-sized store: fresh {min(rounds['fresh']):.2f} s = {fresh_units:.1f} x the "
          f"calibration loop; re-render {rerender_fraction:.2f} of a fresh one")
    speed_targets({FRESH.figure: fresh_units, RERENDER.figure: rerender_fraction}, FRESH, RERENDER)
