"""How much work each benchmark step does: ``smoke`` for tests, ``quick`` for CI, ``full`` on demand."""

from __future__ import annotations

from dataclasses import dataclass

from scrbench.errors import ScrbenchError


@dataclass(frozen=True)
class BenchSize:
    """How much work each measurement does. Repeats are the interleaved repetitions per loop."""

    name: str
    repeats: int
    backbone_images: int        # forward passes per repetition
    fill_views: int             # augmented views per fill repetition
    trainer_steps: int          # optimisation steps per repetition
    masks_images: int           # images per mask-generation repetition
    pose_queries: int           # queries per (backend, inlier fraction)
    score_n: int                # estimates scored
    matmul_n: int               # side of the square peak matmul
    rss_profile: str            # profile of the peak-RSS mapping run
    rss_scene: str              # "none" (not measured), "planar" (small generated scene) or "kitti"
                                # (the sequence at $SCRBENCH_KITTI, the generated scene when it is absent)
    backbone_sizes: tuple[tuple[str, int, int], ...] = (
        ("xfeat", 240, 320), ("xfeat", 480, 640), ("ace", 480, 640))   # (backbone, height, width)
    trainer_batch: int | None = None  # None: the cpu profile's batch (5120)
    trainer_rounds: int = 5           # interleaved trainer / bare rounds: their ratio is near 1 and each
                                      # short round is noisy (5-step rounds: 0.73 to 1.45 on 2 idle cores)
    peak_seconds: float = 0.0         # the peak matmuls' rounds last at least this long in all (a
                                      # 1024-matmul takes 2-10 ms: three of them fit in one slow moment)
    rss_epochs: int | None = None     # epochs of the peak-RSS mapping (None: the profile's; the peak
                                      # comes from the buffer and the model, not from the epoch count)
    rss_buffer: int | None = None     # buffer features of the peak-RSS mapping (None: the profile's)
    rss_threads: int | None = None    # torch threads of the peak-RSS mapping (None: the bench's); the
                                      # peak does not depend on them, its wall time does: 2 threads on 2
                                      # busy cores wait at every barrier (the quick step ran > 9 min at load 7)
    store_runs: tuple[int, ...] = ()  # run counts N of the synthetic stores of the ``store`` step
    store_queries: int = 0            # queries per run M of those stores


SIZES: dict[str, BenchSize] = {
    # seconds: what the default test runs (every path exercised, figures meaningless)
    "smoke": BenchSize("smoke", repeats=1, backbone_images=1, fill_views=2, trainer_steps=2, masks_images=1,
                       pose_queries=1, score_n=10_000, matmul_n=256, rss_profile="quick", rss_scene="none",
                       backbone_sizes=(("xfeat", 48, 64), ("ace", 48, 64)), trainer_batch=256,
                       store_runs=(2, 4), store_queries=20),
    # a few minutes on 2 cores, busy ones included (5 min 9 s at load 10; docs/performance.md): small but
    # stable enough for ratios
    # (the step that costs most on busy cores sets each cut: the ACE encoder at 640x480 is 58 GFLOP an
    # image, so the backbones run at 320x240 only; the fill times 16 views; 12 trainer rounds)
    "quick": BenchSize("quick", repeats=3, backbone_images=2, fill_views=16, trainer_steps=5, masks_images=2,
                       pose_queries=5, score_n=1_000_000, matmul_n=1024, rss_profile="quick",
                       rss_scene="planar", rss_epochs=1, rss_buffer=16_384, rss_threads=1, trainer_rounds=12,
                       peak_seconds=1.0, store_runs=(10, 40), store_queries=500,
                       backbone_sizes=(("xfeat", 240, 320), ("ace", 240, 320))),
    "full": BenchSize("full", repeats=5, backbone_images=10, fill_views=30, trainer_steps=30, masks_images=6,
                      pose_queries=20, score_n=1_000_000, matmul_n=2048, rss_profile="cpu", rss_scene="kitti",
                      rss_epochs=2, trainer_rounds=12, peak_seconds=2.0, store_runs=(10, 100, 1000),
                      store_queries=2000),
}


def get_size(name: str) -> BenchSize:
    """The size called ``name``; an unknown name is a one-line error listing the known ones."""
    try:
        return SIZES[name]
    except KeyError:
        raise ScrbenchError(f"unknown bench size {name!r}; known: {', '.join(SIZES)}") from None
