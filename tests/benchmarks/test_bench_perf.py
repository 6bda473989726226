"""The hot paths of ``scrbench.benchmark.perf`` (what ``scrbench bench`` prints), as pytest-benchmark
tests with the performance targets asserted on within-run ratios (no seconds: a seconds target is
checked through the step's ratio to the calibration matmul, ``REFERENCE_FLOORS``). Each test runs one registered
step the way ``run_all`` runs it. Quick size by default, ``--bench-full`` for the full one. Run:
``pytest -m benchmark --benchmark-enable tests/benchmarks/test_bench_perf.py -s``
(``SCRBENCH_BENCH_THREADS=1`` for one torch thread: much faster on a machine loaded by others).
"""

from __future__ import annotations

import os

import pytest
import torch

from scrbench.benchmark.perf import BENCH_STEPS, SIZES, BenchSize, active_targets
from scrbench.benchmark.perf.steps.pose import ACE_CPP_MEDIAN_CM, DSAC_BACKEND
from scrbench.benchmark.perf.timing import set_threads
from scrbench.methods.common.pose_solver import BACKENDS

pytestmark = pytest.mark.benchmark
DEVICE = torch.device("cpu")


@pytest.fixture(scope="module")
def size(request) -> BenchSize:
    set_threads(int(os.environ.get("SCRBENCH_BENCH_THREADS", "0")) or None)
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


#: Speed floors against the calibration matmul (``perf.calibration.speed_vs_reference``: reference CPU
#: seconds / the step's CPU seconds, interleaved), standing in for the seconds targets, which CI does not
#: assert (a busy machine fails them). Each is about half the lowest ratio measured at load 16 and at load
#: 30 (two more CPU-bound processes): 0.18-0.21, 0.021-0.022, 0.031-0.036 (docs/performance.md), so
#: only a real slowdown of the code trips it.
REFERENCE_FLOORS = {"score_vs_reference_ratio": 0.09, "tables_vs_reference_ratio": 0.01,
                    "mask_vs_reference_ratio": 0.015}


def _targets_met(figures: dict[str, float]) -> None:
    """Every target whose figure this step measured is met; a seconds target (``*_s``) is printed by
    ``scrbench bench`` but not asserted here: its reference ratio is (``REFERENCE_FLOORS``)."""
    missed = [(t.figure, figures[t.figure], t.op, t.value) for t in active_targets()
              if t.figure in figures and not t.figure.endswith("_s") and not t.met(figures)]
    missed += [(k, figures[k], ">=", floor) for k, floor in REFERENCE_FLOORS.items()
               if k in figures and figures[k] < floor]
    assert not missed, missed


def test_peak_matmul(benchmark, size):
    figures = _measure(benchmark, "peak", size)
    assert figures["peak_fp32_flops_per_s"] > 0 and figures["peak_bf16_flops_per_s"] > 0
    if "theory_fp32_flops_per_s" in figures:  # an empirical peak above the theoretical one is a wrong formula
        assert figures["peak_fp32_flops_per_s"] <= 1.2 * figures["theory_fp32_flops_per_s"]


def test_backbone_forward(benchmark, size, peaks):
    figures = _measure(benchmark, "backbones", size, figures=peaks)
    assert figures["backbone_flops_per_s"] <= 1.2 * peaks["peak_fp32_flops_per_s"]
    assert 0 < figures["backbone_peak_fraction"] <= 1.2


def test_fill_vs_backbone(benchmark, size, tmp_path):
    figures = _measure(benchmark, "fill", size, tmp_path)
    assert "fill_vs_backbone_ratio" in figures
    _targets_met(figures)  # against one image per forward, as ACE fills
    # what the fill adds to its own batched forward passes (measured 0.81 to 0.92 on 2 idle cores, 0.58 in a
    # CI run beside a two-worker suite run, load 5-6: docs/performance.md): a guard against the augmentation
    # or the copies growing by half or more, below the loaded figure
    assert figures["fill_vs_batched_backbone_ratio"] >= 0.4


def test_trainer_vs_bare(benchmark, size, peaks):
    figures = _measure(benchmark, "trainer", size, figures=peaks)
    assert 0 < figures["trainer_peak_fraction"] <= 1.2
    assert "trainer_vs_bare_ratio" in figures
    _targets_met(figures)


def test_mask_generation(benchmark, size, tmp_path):
    figures = _measure(benchmark, "masks", size, tmp_path)
    assert "mask_vs_reference_ratio" in figures and figures["mask_image_s"] > 0
    _targets_met(figures)


def test_pose_solver(benchmark, size):
    figures = _measure(benchmark, "pose", size)
    for backend in BACKENDS:  # every backend of the pose solver is measured
        assert f"pose_{backend}_50pct_ms" in figures and f"pose_{backend}_20pct_ms" in figures, backend
    for key, value in figures.items():
        if key.endswith("_median_cm"):
            assert value <= ACE_CPP_MEDIAN_CM, key
    # the default backend <= 0.7 x ACE's C++ RANSAC time; DSAC*'s RANSAC, where present, <= 1.0 x at an
    # equal or better median error: every pose target is measured, and met
    pose_targets = [t.figure for t in active_targets() if t.figure.startswith("pose_")]
    assert len(pose_targets) == (6 if DSAC_BACKEND in BACKENDS else 2)
    assert all(key in figures for key in pose_targets), pose_targets
    _targets_met(figures)


def test_scoring_1m(benchmark, size):
    figures = _measure(benchmark, "scoring", size)
    assert "score_1m_s" in figures and "score_vs_reference_ratio" in figures
    _targets_met(figures)


def test_table_export(benchmark, size, tmp_path):
    figures = _measure(benchmark, "tables", size, tmp_path)
    assert "tables_vs_reference_ratio" in figures
    _targets_met(figures)


def test_memory(benchmark, size, tmp_path):
    figures = _measure(benchmark, "memory", size, tmp_path)
    assert figures["buffer_bytes_per_feature_ace"] == 2 * 512 + 8 + 8
    assert figures["paper_buffer_of_24gb_fraction"] < 1.0
    assert figures["mapping_peak_rss_mib"] > 0
