"""Which pose solver is more accurate at a profile: the measurement behind the ``cpu`` / ``quick``
profiles' ``pose_solver`` (docs/measurements.md).

One ACE head is mapped per seed, and every solver localizes the queries with that same head, so the
comparison is paired: what differs is the solver (and its RANSAC draws), never the head. Run as

    python -m scrbench.benchmark.perf.solver_accuracy kitti:seq1 --profile quick --seeds 3

It prints one JSON document: per solver and seed the median translation (cm) and rotation (deg)
errors, the share localized and the mean seconds per query, and per solver the median over all
queries of all seeds pooled.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from scrbench.benchmark.execution.scenes import resolve_scene
from scrbench.benchmark.scoring.metrics import pose_errors, upper_median
from scrbench.datasets.loader import load_scene
from scrbench.datasets.scene import Scene
from scrbench.methods.common.pose_solver import BACKENDS
from scrbench.methods.profiles import Profile, get_profile
from scrbench.methods.registry import create_method


def _errors(estimates, frames) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_m, r_deg, seconds) per query; a failed query counts as an infinite error."""
    n = len(frames)
    t, r = np.full(n, np.inf), np.full(n, np.inf)
    ok = [i for i, e in enumerate(estimates) if not e.failed]
    if ok:
        est = np.stack([estimates[i].cam_to_world for i in ok])
        gt = np.stack([frames[i].cam_to_world for i in ok])
        t[ok], r[ok] = pose_errors(est, gt)
    return t, r, np.array([e.seconds for e in estimates])


def measure(scene_spec: str | Scene, profile: Profile, seeds: Sequence[int],
            solvers: Sequence[str] = ("opencv", "dsac"), workdir: Path | None = None) -> dict[str, Any]:
    """Per solver: per-seed figures and the pooled median, each head localized by every solver."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(workdir or tmp)
        scene = scene_spec if isinstance(scene_spec, Scene) else load_scene(resolve_scene(scene_spec, None,
                                                                                          root / "scenes"))
        per_solver: dict[str, dict[str, Any]] = {s: {"seeds": [], "t": [], "r": []} for s in solvers}
        for seed in seeds:
            mapper = create_method("ace", profile.replace(pose_solver=solvers[0]))
            model = mapper.map(scene, root / f"seed{seed}", seed=seed, progress=False)
            for solver in solvers:
                method = create_method("ace", profile.replace(pose_solver=solver))
                t, r, seconds = _errors(method.localize(model, scene.queries), scene.queries)
                out = per_solver[solver]
                out["t"].append(t)
                out["r"].append(r)
                out["seeds"].append({"seed": seed, "median_t_cm": 100 * upper_median(t),
                                     "median_r_deg": upper_median(r),
                                     "localized_pct": 100 * float(np.isfinite(t).mean()),
                                     "mean_query_s": float(seconds.mean())})
    result: dict[str, Any] = {"scene": scene.name, "profile": profile.name, "seeds": list(seeds),
                              "queries": len(scene.queries), "solvers": {}}
    for solver, out in per_solver.items():
        t, r = np.concatenate(out["t"]), np.concatenate(out["r"])
        result["solvers"][solver] = {"pooled_median_t_cm": 100 * upper_median(t),
                                     "pooled_median_r_deg": upper_median(r), "per_seed": out["seeds"]}
    return result


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", help="scene spec (kitti:seq1, synthetic:indoor, a folder)")
    parser.add_argument("--profile", default="quick")
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1")
    parser.add_argument("--solvers", default="opencv,dsac", help=f"comma list of {', '.join(BACKENDS)}")
    args = parser.parse_args(argv)
    result = measure(args.scene, get_profile(args.profile), range(args.seeds), args.solvers.split(","))
    json.dump(result, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
