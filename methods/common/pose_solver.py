"""PnP in RANSAC with refinement, from 2D-3D correspondences: OpenCV (USAC), pycolmap, or DSAC*'s
RANSAC as ACE runs it (``dsac``, see ``methods.common.dsac``).

Every backend takes ACE's 10 px inlier threshold and returns an ``Estimate`` with the camera-to-world
pose. Degenerate input (fewer than 4 correspondences, non-finite values, no model found) gives a
failed estimate, never an exception, because a benchmark must score a failed query rather than stop.
"""

from __future__ import annotations

import dataclasses
import time

import cv2
import numpy as np

from scrbench.datasets.poses import invert_pose
from scrbench.errors import ScrbenchError
from scrbench.methods.base import Estimate
from scrbench.methods.common.dsac import DsacParams, dsac_pose

MIN_CORRESPONDENCES = 4


def c_int_seed(seed: int) -> int:
    """``seed`` folded into a non-negative C int: OpenCV and pycolmap take their RANSAC seed as one, and
    the derived per-query seeds span 32 bits (OpenCV refuses larger values, pycolmap raises)."""
    return int(seed) & 0x7FFFFFFF


def _cam_to_world(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Camera-to-world of a world-to-camera rotation and translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.reshape(t, 3)
    return invert_pose(T)


#: Options per backend. Tuned on 4800 correspondences at 50 % / 20 % inliers (see the benchmark).
DEFAULT_OPTIONS: dict[str, dict] = {
    "opencv": {"max_iterations": 1000, "confidence": 0.999, "refine_rounds": 5, "threads": 2, "usac": True,
               "refine_stages": (1.0,)},
    # pycolmap: one thread, seeded. With two, its RANSAC threads race: the same kitti_seq1 queries
    # gave poses up to 54 cm apart from one call to the next (identical with one thread).
    "pycolmap": {"max_iterations": 1000, "min_iterations": 20, "confidence": 0.999, "threads": 1,
                 "refine": True},
    # dsac: ACE's test-time settings. ``threads`` is accepted like the other backends' but unused: the
    # NumPy solver runs in one thread (a second one gains little on a shared two-core machine).
    "dsac": {**{f.name: f.default for f in dataclasses.fields(DsacParams) if f.name != "threshold_px"},
             "threads": 1},
}
BACKENDS = tuple(DEFAULT_OPTIONS)
DEFAULT_BACKEND = "opencv"


class PoseSolver:
    """One backend with its options; ``solve`` localizes one query's correspondences."""

    def __init__(self, backend: str = DEFAULT_BACKEND, threshold_px: float = 10.0, **options):
        if backend not in DEFAULT_OPTIONS:
            raise ScrbenchError(f"unknown pose solver backend {backend!r}; known: {', '.join(BACKENDS)}")
        unknown = set(options) - set(DEFAULT_OPTIONS[backend])
        if unknown:
            raise ScrbenchError(f"unknown option(s) for the {backend} pose solver: {', '.join(sorted(unknown))}")
        self.backend = backend
        self.threshold_px = float(threshold_px)
        self.options = {**DEFAULT_OPTIONS[backend], **options}

    def solve(self, points2d: np.ndarray, points3d: np.ndarray, K: np.ndarray, seed: int = 0) -> Estimate:
        """Camera-to-world pose and inlier count of (n, 2) pixels and (n, 3) world points under K.

        ``seed`` seeds the backend's random sampling (the same seed gives the same pose); rows with
        a non-finite value are dropped first. The estimate has no frame id: the caller knows it.
        """
        start = time.perf_counter()
        try:
            p2 = np.ascontiguousarray(points2d, dtype=np.float64).reshape(-1, 2)
            p3 = np.ascontiguousarray(points3d, dtype=np.float64).reshape(-1, 3)
            K = np.asarray(K, dtype=np.float64).reshape(3, 3)
            if len(p2) != len(p3) or not np.isfinite(K).all():
                return Estimate(seconds=time.perf_counter() - start)
            keep = np.isfinite(p2).all(1) & np.isfinite(p3).all(1)
            p2, p3 = p2[keep], p3[keep]
            if len(p2) < MIN_CORRESPONDENCES:
                return Estimate(seconds=time.perf_counter() - start)
            solve = {"opencv": self._solve_opencv, "pycolmap": self._solve_pycolmap,
                     "dsac": self._solve_dsac}[self.backend]
            pose, inliers = solve(p2, p3, K, int(seed))
        except (cv2.error, ValueError, RuntimeError, np.linalg.LinAlgError):
            pose, inliers = None, 0
        if pose is not None and not np.isfinite(pose).all():
            pose, inliers = None, 0
        return Estimate(cam_to_world=pose, inliers=int(inliers) if pose is not None else 0,
                        seconds=time.perf_counter() - start)

    def _inliers(self, R: np.ndarray, t: np.ndarray, p2: np.ndarray, p3: np.ndarray, K: np.ndarray,
                 threshold: float | None = None) -> np.ndarray:
        cam = p3 @ R.T + t.reshape(1, 3)
        z = cam[:, 2]
        uv = cam[:, :2] / np.maximum(z, 1e-9)[:, None] * (K[0, 0], K[1, 1]) + (K[0, 2], K[1, 2])
        err = np.linalg.norm(uv - p2, axis=1)
        return (z > 0) & (err < (self.threshold_px if threshold is None else threshold))

    def _solve_opencv(self, p2: np.ndarray, p3: np.ndarray, K: np.ndarray, seed: int
                      ) -> tuple[np.ndarray | None, int]:
        o = self.options
        cv2.setNumThreads(int(o["threads"]))
        if o["usac"]:
            # USAC with P3P's 3-point samples (classic solvePnPRansac draws 4): at 20 % inliers that is
            # 5x fewer hypotheses for the same confidence. Local optimisation is left to the LM loop below.
            params = cv2.UsacParams()
            params.threshold = self.threshold_px
            params.confidence = float(o["confidence"])
            params.maxIterations = int(o["max_iterations"])
            params.sampler = cv2.SAMPLING_UNIFORM
            params.score = cv2.SCORE_METHOD_MSAC
            params.loMethod = cv2.LOCAL_OPTIM_NULL
            params.final_polisher = cv2.LSQ_POLISHER
            params.final_polisher_iterations = 3
            params.randomGeneratorState = c_int_seed(seed)
            ok, _, rvec, tvec, idx = cv2.solvePnPRansac(p3, p2, K, None, params=params)
        else:
            ok, rvec, tvec, idx = cv2.solvePnPRansac(
                p3, p2, K, None, iterationsCount=int(o["max_iterations"]), reprojectionError=self.threshold_px,
                confidence=float(o["confidence"]), flags=cv2.SOLVEPNP_P3P)
        if not ok or idx is None or len(idx) < MIN_CORRESPONDENCES:
            return None, 0
        # ACE's refinement: optimise on the inliers, recount, repeat until the set is stable; then
        # optionally again at each tighter ``refine_stages`` threshold (a fraction of threshold_px).
        # With noisy scene coordinates many poses share the 10 px inlier count and the tighter sets
        # pull the estimate to the consistent core: on kitti_seq1 (two ACE heads, 26 queries)
        # stages (1, 0.5, 0.3) gave a median of 45 cm and a mean of 86 cm against 68 / 100 cm for
        # one stage, but 1.7x the time on the 4800-point benchmark, past the speed target, so one
        # stage stays the default.
        mask = np.zeros(len(p2), bool)
        mask[np.asarray(idx).ravel()] = True  # type: ignore[index]  # cv2's inlier indices are integers
        rvec, tvec = rvec.reshape(3, 1), tvec.reshape(3, 1)
        fitted = False  # whether (rvec, tvec) is already LM's optimum on ``mask``
        for stage in o["refine_stages"]:
            threshold = self.threshold_px * float(stage)
            if fitted:
                stage_mask = self._inliers(cv2.Rodrigues(rvec)[0], tvec, p2, p3, K, threshold)
                if np.array_equal(stage_mask, mask):
                    continue  # the same set: LM would return this pose (clean data pays nothing)
                if int(stage_mask.sum()) < MIN_CORRESPONDENCES:
                    break
                mask, fitted = stage_mask, False
            for _ in range(int(o["refine_rounds"])):
                r_new, t_new = cv2.solvePnPRefineLM(p3[mask], p2[mask], K, None, rvec.copy(), tvec.copy())
                new_mask = self._inliers(cv2.Rodrigues(r_new)[0], t_new, p2, p3, K, threshold)
                if int(new_mask.sum()) < MIN_CORRESPONDENCES:
                    break
                rvec, tvec = r_new, t_new
                if np.array_equal(new_mask, mask):
                    fitted = True
                    break
                mask = new_mask
        R = cv2.Rodrigues(rvec)[0]
        # the reported count stays the one at the configured threshold, as the other backend reports it
        inliers = int(self._inliers(R, tvec, p2, p3, K).sum())
        return _cam_to_world(R, tvec), inliers

    def _solve_pycolmap(self, p2: np.ndarray, p3: np.ndarray, K: np.ndarray, seed: int
                        ) -> tuple[np.ndarray | None, int]:
        # lazy: loads pycolmap ~0.6 s (cold); not every user of this module needs it
        import pycolmap

        o = self.options
        width = max(1, round(2 * K[0, 2]))
        height = max(1, round(2 * K[1, 2]))
        camera = pycolmap.Camera(model="PINHOLE", width=width, height=height,
                                 params=[K[0, 0], K[1, 1], K[0, 2], K[1, 2]])
        est = pycolmap.AbsolutePoseEstimationOptions()
        est.ransac.max_error = self.threshold_px
        est.ransac.confidence = float(o["confidence"])
        est.ransac.max_num_trials = int(o["max_iterations"])
        est.ransac.min_num_trials = int(o["min_iterations"])
        est.ransac.min_inlier_ratio = 0.01
        est.ransac.num_threads = int(o["threads"])
        if hasattr(est.ransac, "random_seed"):  # its default (-1) seeds from the clock: runs would differ
            est.ransac.random_seed = c_int_seed(seed)
        if o["refine"]:
            result = pycolmap.estimate_and_refine_absolute_pose(p2, p3, camera, est)
        else:
            result = pycolmap.estimate_absolute_pose(p2, p3, camera, est)
        if result is None:
            return None, 0
        m = result["cam_from_world"].matrix()
        return _cam_to_world(m[:, :3], m[:, 3]), int(result["num_inliers"])

    def _solve_dsac(self, p2: np.ndarray, p3: np.ndarray, K: np.ndarray, seed: int) -> tuple[np.ndarray | None, int]:
        o = self.options
        params = DsacParams(threshold_px=self.threshold_px,
                            **{k: v for k, v in o.items() if k != "threads"})
        result = dsac_pose(p2, p3, K, params, np.random.default_rng(seed))
        # A winner whose inlier set never outgrew its own 4 samples was never refitted: DSAC* returns
        # it unrefined with an empty inlier map and ACE's test script scores that pose like any other,
        # so it is an estimate with 0 inliers here too, not a failed query (docs/methods.md).
        if result is None:
            return None, 0
        return _cam_to_world(result.R, result.t), result.inliers
