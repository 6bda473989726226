"""Shared fixtures: the tests' tiny profile, a tiny posed scene, a tiny generated scene, and the
real-image sequence. The sequence lives outside the repository (../shared/data/kitti_seq1, KITTI,
CC BY-NC-SA); tests that need it are skipped with a reason when it is absent. Builders behind these
live in ``tests/helpers``."""

from __future__ import annotations

from pathlib import Path

import pytest

from scrbench import defaults

REPO = Path(__file__).resolve().parents[1]
#: $SCRBENCH_KITTI, else the sequence beside this checkout (where the project's machines keep it)
KITTI = defaults.kitti_path() or REPO.parent / "shared" / "data" / "kitti_seq1"


@pytest.fixture(scope="session")
def tiny_profile():
    """The one tiny profile (``helpers.profiles.TINY``): every SCR code path in milliseconds."""
    from helpers.profiles import TINY

    return TINY


@pytest.fixture(scope="session")
def wall_scene(tmp_path_factory):
    """Six mapping and two query cameras before a textured wall (exact geometry; read-only)."""
    from helpers.methods import planar_scene

    return planar_scene(tmp_path_factory.mktemp("wall"))


@pytest.fixture(scope="module")
def tiny_scene(tmp_path_factory):
    """A generated outdoor scene of 8 mapping and 3 query frames at 96 x 72 px (EGFS and the cache
    run every stage on it in seconds)."""
    from scrbench.datasets import synthetic
    from scrbench.datasets.loader import load_scene

    root = tmp_path_factory.mktemp("scene") / "outdoor"
    cfg = synthetic.SyntheticConfig(width=96, height=72, n_mapping=8, n_query=3)
    synthetic.generate_scene("outdoor", root, seed=0, config=cfg, progress=False)
    return load_scene(root)


@pytest.fixture(scope="session")
def kitti_path() -> Path:
    if not (KITTI / "train").is_dir():
        pytest.skip(f"real-image sequence not found at {KITTI} (set {defaults.KITTI_ENV} to its path)")
    return KITTI


def pytest_addoption(parser: pytest.Parser) -> None:
    # tests/benchmarks/test_bench_perf.py: the quick size by default, the full size on demand
    parser.addoption("--bench-full", action="store_true", default=False,
                     help="run the performance benchmarks (benchmark.perf) at their full size")
    # tests/benchmarks/test_bench_demo.py: the suite it times (a cut-down suite file proves the code path)
    parser.addoption("--demo-suite", default="demo",
                     help="suite the demo wall-time benchmarks run (default: the embedded demo)")
    # tests/benchmarks: speed targets are recorded by default and checked only with this (tox -e bench-targets,
    # bench-full): a speed measured beside other processes is not a test result (docs/performance.md)
    parser.addoption("--bench-targets", action="store_true", default=False,
                     help="fail a benchmark whose speed target is missed (default: record and print it)")
