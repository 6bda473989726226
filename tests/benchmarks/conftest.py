"""``speed_targets(figures, *targets)``: the benchmarks' one way to meet a speed target
(``helpers.speed.meet_targets``): recorded in the benchmark's ``extra_info`` and printed by default,
checked with ``--bench-targets`` (``tox -e bench-targets``, ``tox -e bench-full``).

What the benchmarks assert outside it are bounds no load can explain: results (a pose error, a claim
judged, nothing redrawn), sizes in bytes, and no speed above the CPU's theoretical peak (load only
slows a machine down).
"""

from __future__ import annotations

from collections.abc import Callable

import pytest
from helpers.speed import meet_targets


@pytest.fixture
def speed_targets(request: pytest.FixtureRequest) -> Callable[..., list[str]]:
    enforce = bool(request.config.getoption("--bench-targets"))
    benchmark = request.getfixturevalue("benchmark") if "benchmark" in request.fixturenames else None

    def check(figures, *chosen):
        return meet_targets(figures, chosen, enforce=enforce,
                            record=None if benchmark is None else benchmark.extra_info)

    return check
