"""The one scorer on many estimates: pose errors and the summary at every threshold."""

from __future__ import annotations

import time

import numpy as np

from scrbench.benchmark.perf.calibration import speed_vs_reference
from scrbench.benchmark.perf.fixtures import synthetic_estimates
from scrbench.benchmark.perf.sizes import BenchSize
from scrbench.benchmark.perf.steps.base import BenchStep
from scrbench.benchmark.scoring import pose_errors, summarize


def bench_scoring(size: BenchSize) -> dict[str, float]:
    """pose_errors + summarize (every threshold) of ``score_n`` estimates, 5 % of them failed;
    ``score_1m_s`` only when that is a million (the figure the target reads); the speed against the
    calibration matmul (``calibration.reference_loop``), interleaved, is what the CI benchmark checks."""

    n = size.score_n
    est, gt = synthetic_estimates(n)
    seconds = np.zeros(n)

    def score() -> float:
        start = time.perf_counter()
        t, r = pose_errors(est, gt)
        summary = summarize(t, r, query_seconds=seconds)
        elapsed = time.perf_counter() - start
        if summary["n_queries"] != n:
            raise RuntimeError("scoring lost estimates")
        return elapsed

    rounds, vs_reference = speed_vs_reference(score, size.repeats)
    best = min(rounds["work"])
    # the CI benchmark's measure: speed against the calibration matmul in the same rounds, not seconds
    out = {"score_s": best, "score_estimates_per_s": n / best, "score_vs_reference_ratio": vs_reference}
    if n == 1_000_000:
        out["score_1m_s"] = best
    return out


STEP = BenchStep("scoring", bench_scoring, "seconds to score score_n estimates (errors and every recall)",
                 uses_device=False)
