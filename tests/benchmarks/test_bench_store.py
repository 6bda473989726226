"""The ``store`` bench step (issue 24): the store-reading commands on synthetic stores of N runs, each a
fresh ``scrbench`` process, with the growth fitted. No seconds are asserted (a shared machine's wall
times measure its neighbours); what is asserted holds under any load, being bytes: ``export``'s peak
memory is flat in N (it streams) and the report's site grows at most linearly. That each command's CPU
time grows at most about linearly in N (the fitted exponent) is a speed target (``perf.targets``:
recorded, checked with ``--bench-targets``). Quick
size: N = 10, 40 at 500 queries; ``--bench-full``: N = 10, 100, 1,000 at 2,000 (the issue's sizes, and
its seconds as the targets ``scrbench bench`` prints). Run:
``pytest -m benchmark --benchmark-enable tests/benchmarks/test_bench_store.py -s``
"""

from __future__ import annotations

import pytest

from scrbench.benchmark.perf import BENCH_STEPS, SIZES, active_targets
from scrbench.benchmark.perf.steps.store import COMMANDS
from scrbench.benchmark.perf.targets import MAX_STORE_EXPONENT

pytestmark = pytest.mark.benchmark
#: Largest accepted ratio of export's peak RSS at the largest N to the smallest (flat: about 1).
MAX_RSS_GROWTH = 1.5


def test_store_commands_grow_at_most_linearly_and_export_streams(benchmark, request, tmp_path, speed_targets):
    size = SIZES["full" if request.config.getoption("--bench-full") else "quick"]
    figures = benchmark.pedantic(BENCH_STEPS.get("store").run, args=(size, None, tmp_path, {}, {}), rounds=1,
                                 iterations=1)
    benchmark.extra_info.update(figures)
    print("\n" + "\n".join(f"  {k}: {v:.4g}" for k, v in figures.items()))
    low, high = size.store_runs[0], size.store_runs[-1]
    growth = [t for t in active_targets() if t.figure.endswith("_growth_exponent")]
    assert {t.figure for t in growth} == {f"store_{command}_growth_exponent" for command in COMMANDS}
    speed_targets(figures, *growth)
    assert figures[f"store_export_{high}_rss_mib"] <= MAX_RSS_GROWTH * figures[f"store_export_{low}_rss_mib"]
    # the report site grows at most linearly in the runs (a run page, its thumbnails, its share of the figures)
    site = figures[f"store_report_{high}_site_mib"] / figures[f"store_report_{low}_site_mib"]
    assert site <= MAX_STORE_EXPONENT * high / low
