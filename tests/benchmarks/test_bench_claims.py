"""Speed of ``scrbench claims``: the paper's claims (results/reference/claims.toml, 22 of them) judged on
a generated store of 5 seeds x 15 methods x 3 scenes (60, 60 and 13 queries, as the ``claims`` suite)
in under 10 s on 2 cores, reading the store included.

pytest-benchmark reports wall time; the target is on the judgement's CPU time (it runs in one thread),
recorded by default and checked with ``--bench-targets`` (tests/benchmarks/conftest.py). Quick mode (CI)
judges once with 2000 resamples; ``--bench-full`` takes the best of three.
"""

from __future__ import annotations

import itertools
import shutil
import time
from pathlib import Path

import pytest
from helpers.store import make_results, make_run

from scrbench.benchmark.perf.targets import Target
from scrbench.benchmark.presentation.claims import judge_store, load_claims
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.metrics import summarize

TARGET = Target("claims_judge_cpu_s", "<", 10.0, "CPU seconds to judge the paper's claims on a claims-suite store")
METHODS = ["ace", "ace-quad", "egfs", "egfs-dual", *(f"quantile-q0.{k}" for k in range(3, 8)),
           "egfs-nomask-noconf", "egfs-mask-noconf", "egfs-nomask-conf", "egfs-tau5", "egfs-tau15", "egfs-tau20"]
SCENES = {"synthetic_outdoor": 60, "synthetic_indoor": 60, "kitti_seq1": 13}
SEEDS = 5


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    path = tmp_path_factory.mktemp("bench-claims") / "claims.sqlite"
    with ResultStore(path) as db:
        for m, method in enumerate(METHODS):
            for s, (scene, n) in enumerate(SCENES.items()):
                dataset = "kitti" if scene.startswith("kitti") else "synthetic"
                for seed in range(SEEDS):
                    res = make_results(n, seed=1000 * m + 100 * s + seed, t_noise_m=0.05 + 0.01 * m, n_failed=1)
                    db.record(make_run(method, scene, seed, suite="claims", dataset=dataset,
                                       model_bytes=(4 + m % 3) * 2**20), res, summarize(*res.errors(), res.seconds))
    return path


@pytest.mark.benchmark(group="claims")
def test_judge_the_papers_claims_on_a_suite_sized_store(benchmark, store, request, speed_targets):
    claims = load_claims()
    assert len(claims) >= 20

    def fresh() -> Path:
        """A copy of the store: a judgement keeps its samples in the store it reads, and a second one
        there would read them instead of judging (what is measured here is the judgement itself)."""
        path = store.with_name(f"copy{next(copies)}.sqlite")
        shutil.copyfile(store, path)
        return path

    copies = itertools.count()
    cpu: list[float] = []
    judge_store(fresh(), claims)  # imports (scipy.stats) are not the judgement's cost

    def judge():
        path = fresh()
        start = time.process_time()
        result = judge_store(path, claims)
        cpu.append(time.process_time() - start)
        return result

    rounds = 3 if request.config.getoption("--bench-full") else 1
    result = benchmark.pedantic(judge, rounds=rounds, iterations=1)
    assert (result.rows["verdict"] != "not run").all()  # every claim judged on every scene it covers
    benchmark.extra_info["cpu_s"] = min(cpu)
    print(f"\n{len(claims)} claims on {SEEDS} seeds x {len(METHODS)} methods x {len(SCENES)} scenes: "
          f"CPU {min(cpu):.2f} s")
    speed_targets({TARGET.figure: min(cpu)}, TARGET)
