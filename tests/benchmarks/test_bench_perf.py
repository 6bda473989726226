"""The hot paths of ``scrbench.benchmark.perf`` (what ``scrbench bench`` prints), as pytest-benchmark
tests: each runs one registered step the way ``run_all`` runs it, asserts what no load can explain
(figures present, results right, no speed above the CPU's theoretical peak), and meets the step's
targets of ``perf.targets`` through ``speed_targets`` (recorded by default, checked with
``--bench-targets``: tests/benchmarks/conftest.py). Quick size by default, ``--bench-full`` for the full one. Run:
``pytest -m benchmark --benchmark-enable tests/benchmarks/test_bench_perf.py -s``
(``SCRBENCH_BENCH_THREADS=N`` for N torch threads; by default the usable cores, one on a machine busier than them).
"""

from __future__ import annotations

import os

import pytest
import torch

from scrbench.benchmark.perf import BENCH_STEPS, SIZES, BenchSize, Target, active_targets
from scrbench.benchmark.perf.runner import busy_threads
from scrbench.benchmark.perf.steps.pose import ACE_CPP_MEDIAN_CM, DSAC_BACKEND
from scrbench.benchmark.perf.timing import set_threads
from scrbench.methods.common.pose_solver import BACKENDS

pytestmark = pytest.mark.benchmark
DEVICE = torch.device("cpu")
#: A measured speed may exceed the nominal-clock theoretical peak by this much (turbo clocks) and no more.
THEORY_SLACK = 1.2


@pytest.fixture(scope="module")
def size(request) -> BenchSize:
    # as ``scrbench bench``: one thread where the machine is already busier than its cores (busy_threads)
    set_threads(busy_threads(int(os.environ.get("SCRBENCH_BENCH_THREADS", "0")) or None)[0])
    return SIZES["full" if request.config.getoption("--bench-full") else "quick"]


@pytest.fixture(scope="module")
def peaks(size) -> dict[str, float]:
    return BENCH_STEPS.get("peak").run(size, DEVICE, None, {}, {})


def _measure(benchmark, step: str, size: BenchSize, workdir=None, figures=None) -> dict[str, float]:
    notes: dict[str, str] = {}
    figures = benchmark.pedantic(BENCH_STEPS.get(step).run, args=(size, DEVICE, workdir, dict(figures or {}), notes),
                                 rounds=1, iterations=1)
    benchmark.extra_info.update(figures)
    print("\n" + "\n".join(f"  {k}: {v:.4g}" for k, v in figures.items()))
    for key, note in notes.items():
        print(f"  note ({key}): {note}")
    return figures


def _targets_of(figures: dict[str, float]) -> list[Target]:
    """The targets of ``perf.targets`` whose figure this step measured (``scrbench bench`` checks the same)."""
    return [t for t in active_targets() if t.figure in figures]


def _faster_than_theory(figures: dict[str, float], flops: str, theory: str) -> None:
    """A bound no load can explain: a measured FLOP/s above the CPU's theoretical peak (nominal clock) is a
    wrong count or a wrong formula, never a busy machine (load only slows a machine down)."""
    if theory in figures:
        assert figures[flops] <= THEORY_SLACK * figures[theory], (flops, figures[flops], figures[theory])


def test_peak_matmul(benchmark, size):
    figures = _measure(benchmark, "peak", size)
    assert figures["peak_fp32_flops_per_s"] > 0 and figures["peak_bf16_flops_per_s"] > 0
    _faster_than_theory(figures, "peak_fp32_flops_per_s", "theory_fp32_flops_per_s")


def test_backbone_forward(benchmark, size, peaks):
    figures = _measure(benchmark, "backbones", size, figures=peaks)
    assert figures["backbone_peak_fraction"] > 0
    _faster_than_theory({**peaks, **figures}, "backbone_flops_per_s", "theory_fp32_flops_per_s")


def test_fill_vs_backbone(benchmark, size, tmp_path, speed_targets):
    figures = _measure(benchmark, "fill", size, tmp_path)
    assert figures["fill_vs_backbone_ratio"] > 0 and figures["fill_vs_batched_backbone_ratio"] > 0
    # against one image per forward (as ACE fills), and against the fill's own batched forward passes
    speed_targets(figures, *_targets_of(figures))


def test_trainer_vs_bare(benchmark, size, peaks, speed_targets):
    figures = _measure(benchmark, "trainer", size, figures=peaks)
    assert figures["trainer_peak_fraction"] > 0 and figures["trainer_vs_bare_ratio"] > 0
    if "trainer_theory_fraction" in figures:
        assert figures["trainer_theory_fraction"] <= THEORY_SLACK
    speed_targets(figures, *_targets_of(figures))


def test_mask_generation(benchmark, size, tmp_path, speed_targets):
    figures = _measure(benchmark, "masks", size, tmp_path)
    assert figures["mask_image_s"] > 0
    speed_targets(figures, *_targets_of(figures))


def test_pose_solver(benchmark, size, speed_targets):
    figures = _measure(benchmark, "pose", size)
    for backend in BACKENDS:  # every backend of the pose solver is measured
        assert f"pose_{backend}_50pct_ms" in figures and f"pose_{backend}_20pct_ms" in figures, backend
    for key, value in figures.items():
        if key.endswith("_median_cm"):
            assert value <= ACE_CPP_MEDIAN_CM, key
    # the default backend <= 0.7 x ACE's C++ RANSAC time; DSAC*'s RANSAC, where present, <= 1.0 x at an
    # equal or better median error: every pose target is measured
    pose_targets = [t for t in active_targets() if t.figure.startswith("pose_")]
    assert len(pose_targets) == (6 if DSAC_BACKEND in BACKENDS else 2)
    speed_targets(figures, *pose_targets)


def test_scoring_1m(benchmark, size, speed_targets):
    figures = _measure(benchmark, "scoring", size)
    assert "score_1m_s" in figures and "score_vs_reference_ratio" in figures
    speed_targets(figures, *_targets_of(figures))


def test_table_export(benchmark, size, tmp_path, speed_targets):
    figures = _measure(benchmark, "tables", size, tmp_path)
    assert "tables_vs_reference_ratio" in figures
    speed_targets(figures, *_targets_of(figures))


def test_memory(benchmark, size, tmp_path):
    figures = _measure(benchmark, "memory", size, tmp_path)
    assert figures["buffer_bytes_per_feature_ace"] == 2 * 512 + 8 + 8
    assert figures["paper_buffer_of_24gb_fraction"] < 1.0
    assert figures["mapping_peak_rss_mib"] > 0


def test_localization_against_its_parts(benchmark, size, tmp_path):
    figures = _measure(benchmark, "localize", size, tmp_path)
    for part in ("query", "backbone", "head", "solver"):
        assert figures[f"localize_{part}_ms"] > 0, part
    assert figures["localize_vs_parts_ratio"] > 0 and figures["localize_other_ms"] >= 0
