"""The pose solver backends on ACE-like queries, against ACE's own C++ RANSAC.

ACE's C++ RANSAC (its ``dsacstar`` extension) cannot be built here, so it is represented by
reference figures measured on this kind of machine: ``ACE_CPP_MS`` per query and a median
camera-centre error of at most ``ACE_CPP_MEDIAN_CM``. pycolmap with its default options was timed
next to it (``PYCOLMAP_DEFAULT_MS``); a run re-times pycolmap-default and scales the ACE figures by
its ratio to that reference, which estimates ACE's time under the current (loaded) machine. Both
ratios are reported: ``*_vs_ace_cpp_ref_*`` (the idle reference) and ``*_vs_ace_cpp_*`` (the
in-run estimate, the one the targets read).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from scrbench.benchmark.perf.fixtures import grid_correspondences
from scrbench.benchmark.perf.sizes import BenchSize
from scrbench.benchmark.perf.steps.base import BenchStep

if TYPE_CHECKING:
    from scrbench.methods.common.pose_solver import PoseSolver

#: ACE's own C++ RANSAC: ms per query at 50 % / 20 % inliers (4800 correspondences, 2 threads).
ACE_CPP_MS = {0.5: 16.0, 0.2: 137.0}
#: ACE's C++ RANSAC: median camera-centre error on the same queries, at most this (cm).
ACE_CPP_MEDIAN_CM = 0.2
#: pycolmap with its default options (10 px, 2 threads), measured next to ``ACE_CPP_MS``.
PYCOLMAP_DEFAULT_MS = {0.5: 31.0, 0.2: 224.0}
#: DSAC*'s RANSAC as ACE runs it, when the pose solver has it: compared to ACE's C++ times too.
DSAC_BACKEND = "dsac"
INLIER_FRACTIONS = (0.5, 0.2)

Solve = Callable[[np.ndarray, np.ndarray, np.ndarray], "np.ndarray | None"]


def pose_solver(backend: str, threads: int = 2) -> PoseSolver:
    """``backend`` at ACE's 10 px threshold, with ``threads`` RANSAC threads where it takes a count."""
    # lazy: loads cv2 ~0.4 s (cold); not every user of this module needs it
    from scrbench.methods.common.pose_solver import DEFAULT_OPTIONS, PoseSolver

    options = {"threads": threads} if "threads" in DEFAULT_OPTIONS.get(backend, {}) else {}
    return PoseSolver(backend, threshold_px=10.0, **options)


def _backend(name: str, threads: int) -> Solve:
    solver = pose_solver(name, threads)
    return lambda p2, p3, K: solver.solve(p2, p3, K).cam_to_world


def _pycolmap_defaults(threads: int) -> Solve:
    """pycolmap's estimate-and-refine with its default RANSAC options apart from the 10 px threshold
    and the thread count: the in-run yardstick for the ACE C++ reference figures."""
    # lazy: loads pycolmap ~0.6 s (cold); not every user of this module needs it
    import pycolmap

    def solve(p2: np.ndarray, p3: np.ndarray, K: np.ndarray) -> np.ndarray | None:
        camera = pycolmap.Camera(model="PINHOLE", width=round(2 * K[0, 2]), height=round(2 * K[1, 2]),
                                 params=[K[0, 0], K[1, 1], K[0, 2], K[1, 2]])
        options = pycolmap.AbsolutePoseEstimationOptions()
        options.ransac.max_error = 10.0
        options.ransac.num_threads = threads
        result = pycolmap.estimate_and_refine_absolute_pose(np.ascontiguousarray(p2, np.float64),
                                                            np.ascontiguousarray(p3, np.float64), camera, options)
        if result is None:
            return None
        m = result["cam_from_world"].matrix()
        c2w = np.eye(4)
        c2w[:3, :3] = m[:, :3].T
        c2w[:3, 3] = -m[:, :3].T @ m[:, 3]
        return c2w

    return solve


def bench_pose(size: BenchSize, threads: int = 2, notes: dict[str, str] | None = None) -> dict[str, float]:
    """Every backend of the pose solver at the same 10 px threshold on the same queries (4800
    correspondences, 50 % and 20 % inliers): median ms per query and median camera-centre error
    (cm). The backends are interleaved per query. ``pose_solver_queries_per_s`` is the default
    backend's, over both fractions. Two RANSAC threads whatever torch uses (for the backends that
    take a thread count): the condition of the ACE C++ reference figures."""
    # lazy: loads cv2 ~0.4 s (cold); not every user of this module needs it
    from scrbench.methods.common.pose_solver import BACKENDS, DEFAULT_BACKEND

    solvers = {b: _backend(b, threads) for b in BACKENDS}
    solvers["pycolmap_defaults"] = _pycolmap_defaults(threads)
    # label in the figure names -> backend compared to ACE's C++ RANSAC
    compared = {"default": DEFAULT_BACKEND, **({DSAC_BACKEND: DSAC_BACKEND} if DSAC_BACKEND in BACKENDS else {})}
    out: dict[str, float] = {}
    default_seconds: list[float] = []
    for frac in INLIER_FRACTIONS:
        rng = np.random.default_rng(int(frac * 100))
        queries = [grid_correspondences(rng, frac) for _ in range(size.pose_queries)]
        seconds: dict[str, list[float]] = {b: [] for b in solvers}
        errors: dict[str, list[float]] = {b: [] for b in solvers}
        for solve in solvers.values():  # warm up
            solve(*queries[0][:3])
        for px, world, K, T in queries:
            for b, solve in solvers.items():
                start = time.perf_counter()
                c2w = solve(px, world, K)
                seconds[b].append(time.perf_counter() - start)
                errors[b].append(np.inf if c2w is None else float(np.linalg.norm(c2w[:3, 3] - T[:3, 3])))
        pct = int(frac * 100)
        for b in solvers:
            out[f"pose_{b}_{pct}pct_ms"] = 1000 * float(np.median(seconds[b]))
            out[f"pose_{b}_{pct}pct_median_cm"] = 100 * float(np.median(errors[b]))
        default_seconds += seconds[DEFAULT_BACKEND]
        # ACE's C++ RANSAC estimated for this run's load (see PYCOLMAP_DEFAULT_MS)
        ace_ms = out[f"pose_pycolmap_defaults_{pct}pct_ms"] * ACE_CPP_MS[frac] / PYCOLMAP_DEFAULT_MS[frac]
        out[f"pose_ace_cpp_estimated_{pct}pct_ms"] = ace_ms
        for label, b in compared.items():
            ms = out[f"pose_{b}_{pct}pct_ms"]
            out[f"pose_{label}_vs_ace_cpp_ref_{pct}pct_ratio"] = ACE_CPP_MS[frac] / ms
            out[f"pose_{label}_vs_ace_cpp_{pct}pct_ratio"] = ace_ms / ms
    out["pose_solver_queries_per_s"] = len(default_seconds) / float(np.sum(default_seconds))
    if notes is not None:
        ref = " / ".join(f"{ACE_CPP_MS[f]:g}" for f in INLIER_FRACTIONS)
        yard = " / ".join(f"{PYCOLMAP_DEFAULT_MS[f]:g}" for f in INLIER_FRACTIONS)
        notes["pose_vs_ace_cpp"] = (f"ACE's C++ RANSAC is not run: *_ace_cpp_ref_* use its reference times ({ref} ms, "
                                    "idle machine); *_ace_cpp_* (the targets) scale them by pycolmap-default "
                                    f"measured in this run over its reference time ({yard} ms)")
    return out


STEP = BenchStep("pose", bench_pose, "ms per query and median error of every pose solver backend, against ACE's "
                 "C++ RANSAC", uses_device=False, writes_notes=True)
