"""Speed of ACE's hot paths, each as a ratio to the bare operation measured in the same run.

- trainer and buffer fill: measured once, by the ``trainer`` and ``fill`` steps of
  ``scrbench.benchmark.perf`` (test_bench_perf.py), where their targets are met.
- pose solver: every backend on 4800 correspondences (80x60 grid) at 50 % / 20 % inliers.
Run: ``pytest -m benchmark --benchmark-enable tests/benchmarks/test_bench_ace.py -s``.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from scrbench.benchmark.perf.fixtures import grid_correspondences
from scrbench.benchmark.perf.steps.pose import pose_solver
from scrbench.datasets import synthetic
from scrbench.methods.common.pose_solver import BACKENDS, DEFAULT_BACKEND

pytestmark = pytest.mark.benchmark


POSE_CASES = [(b, f) for b in BACKENDS for f in (0.5, 0.2)]


@pytest.mark.parametrize("backend, inlier_frac", POSE_CASES)
def test_pose_solver_speed_and_accuracy(benchmark, backend, inlier_frac):
    rng = np.random.default_rng(0)
    queries = [grid_correspondences(rng, inlier_frac) for _ in range(20)]
    solver = pose_solver(backend, threads=2)
    errors, seconds = [], []

    def solve_all():
        errors.clear()
        seconds.clear()
        for px, world, K, T in queries:
            r = solver.solve(px, world, K)
            seconds.append(r.seconds)
            errors.append(np.inf if r.failed else np.linalg.norm(r.cam_to_world[:3, 3] - T[:3, 3]))

    benchmark.pedantic(solve_all, rounds=1, iterations=1)
    ms, cm = 1000 * float(np.median(seconds)), 100 * float(np.median(errors))
    benchmark.extra_info.update(ms_per_query=ms, median_error_cm=cm, queries_per_s=1000 / ms,
                                default=backend == DEFAULT_BACKEND)
    print(f"\n{backend:9s} {inlier_frac:.0%} inliers: {ms:6.1f} ms/query, median error {cm:.3f} cm")
    assert cm <= 0.2


@pytest.mark.slow
@pytest.mark.parametrize("which", ["kitti", "synthetic"])
def test_cpu_profile_accuracy_and_mapping_time(benchmark, which, request, tmp_path):
    """Minutes: the cpu profile's mapping time and median errors on kitti_seq1 and a synthetic scene."""
    from helpers.methods import map_and_compare

    from scrbench.datasets.ace_layout import read_ace_scene

    if which == "kitti":
        root = request.getfixturevalue("kitti_path")
    else:
        root = synthetic.generate_scene("outdoor", tmp_path / "outdoor", seed=0, progress=False)
    scene = read_ace_scene(root)
    cpu0 = time.process_time()
    result = benchmark.pedantic(map_and_compare, args=(scene, tmp_path / "work"), rounds=1, iterations=1)
    train = result["meta"]["train"]
    benchmark.extra_info.update(median_t_cm=100 * result["t"], median_r_deg=result["r"],
                                untrained_t_cm=100 * result["untrained_t"],
                                mapping_s=result["meta"]["buffer"]["seconds"] + train["seconds"],
                                process_cpu_s=time.process_time() - cpu0, it_per_s=train["it_per_s"],
                                precision=train["precision"])
    print(f"\n{which}: median {100 * result['t']:.1f} cm / {result['r']:.2f} deg "
          f"(untrained {100 * result['untrained_t']:.0f} cm), mapping "
          f"{result['meta']['buffer']['seconds'] + train['seconds']:.0f} s")
    assert result["t"] < 0.1 * result["untrained_t"]
