"""How a benchmark meets its speed targets (the ``speed_targets`` fixture of tests/benchmarks/conftest.py).

A target (``perf.targets.Target``: a figure, a comparison, a value) is a statement about the code on a
machine of known state; on a shared machine a missed one says as much about the neighbours. So by
default (the default ``tox``, CI) each target is recorded and printed, met or missed, and fails nothing;
``enforce`` (pytest's ``--bench-targets``: ``tox -e bench-targets``, ``tox -e bench-full``, for idle
cores) fails the test on a missed one. Either way a target whose figure was not measured fails: the
benchmark did not do what it says.
"""

from __future__ import annotations

from collections.abc import Mapping, MutableMapping
from typing import Any

import pytest

from scrbench.benchmark.perf.targets import Target, targets


def meet_targets(figures: Mapping[str, float], chosen: tuple[Target, ...], *, enforce: bool,
                 record: MutableMapping[str, Any] | None = None) -> list[str]:
    """Each of ``chosen`` against ``figures``: recorded under ``record["targets"]`` (a benchmark's
    ``extra_info``) and printed; the missed ones' descriptions, returned (``enforce``: raised as a
    test failure)."""
    rows = targets(dict(figures), chosen)
    absent = [figure for figure, _, _, value, _ in rows if value is None]
    if absent:
        pytest.fail(f"not measured: {', '.join(absent)}")
    if record is not None:
        record.setdefault("targets", {}).update(
            {figure: {"value": value, "op": op, "target": bound, "met": met} for figure, op, bound, value, met in rows})
    mode = "checked" if enforce else "recorded, not checked (--bench-targets checks it)"
    for figure, op, bound, value, met in rows:
        print(f"\n  target {figure}: {value:.4g} {op} {bound:g}: {'met' if met else 'MISSED'} ({mode})", end="")
    missed = [f"{figure} = {value:.4g}, target {op} {bound:g}" for figure, op, bound, value, met in rows if not met]
    if enforce and missed:
        pytest.fail("speed target missed: " + "; ".join(missed))
    return missed
