"""Speed of `scrbench score` on a dataset's published estimates: the 42 files of one ground truth's
7-Scenes estimates (7 scenes x 6 methods, 17,000 queries per method) in one call; target < 30 s on 2
cores, start-up included (docs/performance.md). Quick size: a tenth of the queries (1,700 per method);
``--bench-full`` for the full size. The target met here is a ratio measured in this process: one call
over a scene's six files costs well under six one-file calls (the scene is read and fingerprinted once);
recorded by default, checked with ``--bench-targets`` (tests/benchmarks/conftest.py)."""

from __future__ import annotations

import time

import pytest

from scrbench.benchmark.cli import main
from scrbench.benchmark.perf.fixtures import SEVEN_SCENES_QUERIES, published_estimates
from scrbench.benchmark.perf.targets import Target

pytestmark = pytest.mark.benchmark
TARGET_S = 30.0
ONE_CALL = Target("score_one_call_vs_six_calls", "<", 0.75, "one call over six files, in six one-file calls' time")


@pytest.fixture(scope="module")
def published(request, tmp_path_factory):
    scale = 1 if request.config.getoption("--bench-full") else 10
    queries = {scene: n // scale for scene, n in SEVEN_SCENES_QUERIES.items()}
    root = tmp_path_factory.mktemp("published")
    scenes, estimates = published_estimates(root, queries)
    return root, scenes, estimates, queries


def _score(args: list[str]) -> float:
    t0 = time.perf_counter()
    assert main(["--quiet", "score", *args]) == 0
    return time.perf_counter() - t0


def test_score_42_files_in_one_call(benchmark, published, capsys, speed_targets):
    root, scenes, estimates, queries = published
    args = [a for s in scenes for a in ("--scene", str(s))]
    args += ["--poses", str(estimates), "--method-from", "{scene}_{method}.txt", "--store", str(root / "all.sqlite"),
             "--json"]
    seconds = benchmark.pedantic(_score, args=(args,), rounds=1, iterations=1)
    capsys.readouterr()
    benchmark.extra_info.update({"files": 42, "queries_per_method": sum(queries.values()), "seconds": seconds})
    print(f"\n  42 files, {sum(queries.values())} queries per method: {seconds:.1f} s in-process "
          f"(target {TARGET_S:.0f} s at 17,000 queries per method, start-up included)")

    # one scene: its six files in one call against six one-file calls
    chess = scenes[0]
    files = sorted(estimates.glob("chess_*.txt"))
    many = _score(["--scene", str(chess), "--method-from", "{scene}_{method}.txt", "--store",
                   str(root / "many.sqlite"), *[a for f in files for a in ("--poses", str(f))]])
    single = sum(_score(["--scene", str(chess), "--poses", str(f), "--method", f.stem.split("_", 1)[1],
                         "--store", str(root / "single.sqlite")]) for f in files)
    capsys.readouterr()
    benchmark.extra_info.update({"one_call_s": many, "six_calls_s": single})
    print(f"  chess, 6 files: one call {many:.2f} s, six calls {single:.2f} s (ratio {many / single:.2f})")
    speed_targets({ONE_CALL.figure: many / single}, ONE_CALL)
