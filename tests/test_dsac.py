"""The dsac pose backend (DSAC*'s RANSAC as ACE runs it) and its batched P3P."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from helpers.correspondences import grid_query, reprojection_errors
from scipy.spatial.transform import Rotation

from scrbench.benchmark.scoring.metrics import pose_errors
from scrbench.methods.base import Estimate
from scrbench.methods.common import dsac
from scrbench.methods.common.dsac import Correspondences, DsacParams, dsac_pose, minimal_poses, sample_hypotheses
from scrbench.methods.common.p3p import solve_p3p
from scrbench.methods.common.pose_solver import DEFAULT_OPTIONS, PoseSolver


def _errors(estimate: Estimate, truth: np.ndarray) -> tuple[float, float]:
    t, r = pose_errors(estimate.cam_to_world[None], truth[None])
    return 100 * float(t[0]), float(r[0])


@pytest.mark.parametrize("frac", [0.5, 0.2])
def test_recovers_the_pose_of_a_4800_cell_grid(frac):
    solver = PoseSolver("dsac", threshold_px=10.0)
    for seed in range(2):
        q = grid_query(np.random.default_rng(seed), frac)
        estimate = solver.solve(q.pixels, q.world, q.K, seed=seed)
        assert isinstance(estimate, Estimate) and not estimate.failed and estimate.frame_id == ""
        t_cm, r_deg = _errors(estimate, q.cam_to_world)
        assert t_cm < 0.5 and r_deg < 0.05, (frac, seed, t_cm, r_deg)
        # every true inlier is within 10 px of the truth; nearly no outlier is
        assert abs(estimate.inliers - int(q.inlier.sum())) <= 0.01 * len(q.pixels)
        assert estimate.seconds > 0


def test_the_same_seed_gives_the_same_pose_and_another_seed_other_hypotheses():
    q = grid_query(np.random.default_rng(3), 0.3)
    solver = PoseSolver("dsac")
    a, b = solver.solve(q.pixels, q.world, q.K, seed=7), solver.solve(q.pixels, q.world, q.K, seed=7)
    assert np.array_equal(a.cam_to_world, b.cam_to_world) and a.inliers == b.inliers
    c = Correspondences(q.pixels, q.world, q.K)
    R7, _, _ = sample_hypotheses(c, DsacParams(), np.random.default_rng(7))
    R7b, _, _ = sample_hypotheses(c, DsacParams(), np.random.default_rng(7))
    R8, _, _ = sample_hypotheses(c, DsacParams(), np.random.default_rng(8))
    assert np.array_equal(R7, R7b) and not np.allclose(R7, R8)


def test_inlier_count_is_the_last_refitted_set(monkeypatch):
    """The count is the size of the set handed to the last successful refit: recounted here with
    OpenCV's projection under the pose that refit started from. Under the returned pose the set has
    stopped growing."""
    refits: list[tuple[int, np.ndarray, np.ndarray]] = []
    original = cv2.solvePnP

    def spy(object_points, image_points, K, dist, rvec, tvec, *args, **kwargs):
        start = (rvec.copy(), tvec.copy())
        out = original(object_points, image_points, K, dist, rvec, tvec, *args, **kwargs)
        if out[0]:
            refits.append((len(object_points), *start))
        return out

    monkeypatch.setattr(dsac.cv2, "solvePnP", spy)
    for frac, seed in [(0.5, 0), (0.2, 1), (0.35, 2)]:
        refits.clear()
        q = grid_query(np.random.default_rng(seed), frac, noise_m=0.05)  # cells near the threshold
        estimate = PoseSolver("dsac").solve(q.pixels, q.world, q.K, seed=seed)
        count, rvec, tvec = refits[-1]
        w2c = np.eye(4)
        w2c[:3, :3], w2c[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
        before = int((reprojection_errors(np.linalg.inv(w2c), q.pixels, q.world, q.K) < 10.0).sum())
        assert estimate.inliers == count == before
        final = int((reprojection_errors(estimate.cam_to_world, q.pixels, q.world, q.K) < 10.0).sum())
        assert final <= estimate.inliers


def _p3p_instances(n: int, seed: int):
    """Triples of pixels in a 640x480 image at 2-20 m under random poses (well conditioned)."""
    rng = np.random.default_rng(seed)
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    pixels = rng.uniform([0, 0], [640, 480], (n, 3, 2))
    depth = rng.uniform(2, 20, (n, 3, 1))
    cam = np.concatenate([(pixels - K[:2, 2]) / 500.0 * depth, depth], -1)
    R = Rotation.random(n, random_state=seed).as_matrix()
    t = rng.normal(size=(n, 3)) * 5
    world = np.einsum("nji,npj->npi", R, cam - t[:, None])  # R^T (cam - t)
    return pixels, world, K


def test_batched_p3p_finds_every_opencv_solution():
    pixels, world, K = _p3p_instances(300, seed=0)
    R, t, valid = solve_p3p(pixels, world, K)
    assert valid.any(1).all()
    for i in range(len(pixels)):
        n, rvecs, tvecs = cv2.solveP3P(world[i], pixels[i], K, None, cv2.SOLVEPNP_P3P)
        assert valid[i].sum() == n, i
        for rvec, tvec in zip(rvecs, tvecs, strict=True):
            Rc = cv2.Rodrigues(rvec)[0]
            gap = [np.abs(R[i, k] - Rc).max() + np.abs(t[i, k] - tvec.ravel()).max() / np.linalg.norm(tvec)
                   for k in range(4) if valid[i, k]]
            assert min(gap) < 1e-7, (i, min(gap))
        for k in np.flatnonzero(valid[i]):  # and ours are exact P3P solutions
            cam = world[i] @ R[i, k].T + t[i, k]
            proj = cam[:, :2] / cam[:, 2:] * 500.0 + K[:2, 2]
            assert np.abs(proj - pixels[i]).max() < 1e-6


def test_fourth_point_picks_the_solution_opencv_picks():
    """With an unbounded threshold every sample is accepted: the chosen solution is OpenCV's
    4-point P3P (the solution with the smallest reprojection error of the fourth point)."""
    pixels, world, K = _p3p_instances(200, seed=1)
    rng = np.random.default_rng(1)
    fourth_px = rng.uniform([0, 0], [640, 480], (200, 1, 2))
    fourth_world = world[:, :1] + rng.normal(size=(200, 1, 3))  # any point: it only disambiguates
    p2 = np.concatenate([pixels, fourth_px], 1).reshape(-1, 2)
    p3 = np.concatenate([world, fourth_world], 1).reshape(-1, 3)
    samples = np.arange(len(p2)).reshape(-1, 4).T
    accepted, R, t = minimal_poses(Correspondences(p2, p3, K), samples, threshold=np.inf)
    assert accepted.all()
    for i in range(200):
        ok, rvec, tvec = cv2.solvePnP(p3[4 * i:4 * i + 4], p2[4 * i:4 * i + 4], K, None, flags=cv2.SOLVEPNP_P3P)
        assert ok
        assert np.abs(R[i] - cv2.Rodrigues(rvec)[0]).max() < 1e-7
        assert np.abs(t[i] - tvec.ravel()).max() < 1e-7 * max(1.0, np.linalg.norm(tvec))


def test_acceptance_needs_all_four_points_within_the_threshold():
    q = grid_query(np.random.default_rng(4), 1.0, noise_m=0.0)
    q.world[:4] += 2.0  # four outliers
    samples = np.array([[0, 10, 20, 30], [10, 20, 30, 1], [10, 20, 30, 40], [5, 6, 7, 3]]).T
    accepted, R, _ = minimal_poses(Correspondences(q.pixels, q.world, q.K), samples, 10.0)
    assert accepted.tolist() == [False, False, True, False] and len(R) == 1


def test_soft_score_matches_the_formula():
    params = DsacParams()
    errors = np.array([[0.0, 10.0, 100.0, 3.0], [50.0, 50.0, 50.0, 50.0]], dtype=np.float32)
    expected = [100 / 4 * sum(1 - 1 / (1 + np.exp(-0.5 * (e - 10))) for e in row) for row in errors.astype(float)]
    assert np.allclose(dsac.soft_scores(errors, params), expected, rtol=1e-5)


def test_errors_are_clamped_without_a_cheirality_test():
    q = grid_query(np.random.default_rng(5), 1.0, noise_m=0.0)
    w2c = np.linalg.inv(q.cam_to_world)
    behind = q.world.copy()
    behind[:100] = 2 * w2c[:3, :3].T @ -w2c[:3, 3] - behind[:100]  # mirrored through the camera centre
    c = Correspondences(q.pixels, behind, q.K)
    err = dsac.reprojection_errors(w2c[None, :3, :3], w2c[None, :3, 3], c, 100.0)[0]
    # a mirrored point projects onto its own pixel again: error 0, as ACE counts it
    assert np.abs(err).max() < 1e-3 and err.dtype == np.float64
    far = dsac.reprojection_errors(w2c[None, :3, :3], w2c[None, :3, 3] + 50.0, c, 100.0)[0]
    assert far.max() == 100.0


def test_degenerate_input_fails_without_raising():
    solver = PoseSolver("dsac")
    q = grid_query(np.random.default_rng(6), 0.5)
    assert solver.solve(q.pixels[:3], q.world[:3], q.K).failed                        # too few
    assert solver.solve(np.full((50, 2), np.nan), q.world[:50], q.K).failed           # NaN
    assert solver.solve(q.pixels[:50], np.full((50, 3), np.nan), q.K).failed
    assert solver.solve(q.pixels[:5], q.world[:4], q.K).failed                         # lengths differ
    rng = np.random.default_rng(0)
    line = np.outer(rng.normal(size=500), [1.0, 2.0, 3.0])                              # no P3P can succeed
    estimate = solver.solve(q.pixels[:500], line, q.K)
    assert estimate.failed and estimate.inliers == 0 and estimate.cam_to_world is None
    assert solver.solve(np.full((500, 2), 100.0), q.world[:500], q.K).failed          # one pixel
    # pure outliers: like ACE, a pose supported only by chance (no minimum inlier count), or none
    noise = grid_query(np.random.default_rng(7), 0.0)
    estimate = solver.solve(noise.pixels, noise.world, noise.K)
    assert estimate.failed or (np.isfinite(estimate.cam_to_world).all() and estimate.inliers < 0.01 * 4800)


def test_a_hypothesis_out_of_tries_is_given_up():
    """max_tries bounds each hypothesis' draws; hypotheses that run out are not used."""
    q = grid_query(np.random.default_rng(8), 0.2)
    c = Correspondences(q.pixels, q.world, q.K)
    R, _, found = sample_hypotheses(c, DsacParams(max_tries=50), np.random.default_rng(0))
    assert 0 < found.sum() < len(found) and np.isnan(R[~found]).all()
    # with tries to spare, every hypothesis is found
    _, _, found = sample_hypotheses(c, DsacParams(hypotheses=8), np.random.default_rng(0))
    assert found.all()


def test_dsac_options_and_threads_are_accepted():
    assert set(DEFAULT_OPTIONS["dsac"]) >= {"hypotheses", "max_tries", "inlier_alpha", "threads"}
    solver = PoseSolver("dsac", threshold_px=10.0, threads=4, hypotheses=16)
    q = grid_query(np.random.default_rng(9), 0.5)
    assert not solver.solve(q.pixels, q.world, q.K).failed
    assert dsac_pose(q.pixels[:2], q.world[:2], q.K, DsacParams(), np.random.default_rng(0)) is None


def test_acceptance_agrees_with_opencv_draw_by_draw():
    """ACE's per-draw test with OpenCV (4-point P3P, projectPoints, all four < 10 px) and the batched
    one decide the same on the same random 4-tuples, and accepted poses agree."""
    q = grid_query(np.random.default_rng(10), 0.4, noise_m=0.02)
    samples = np.random.default_rng(11).integers(0, len(q.pixels), (4, 2000))
    accepted, R, t = minimal_poses(Correspondences(q.pixels, q.world, q.K), samples, 10.0)
    reference, poses = [], []
    for s in samples.T:
        ok, rvec, tvec = cv2.solvePnP(q.world[s], q.pixels[s], q.K, None, flags=cv2.SOLVEPNP_P3P)
        if ok:
            proj, _ = cv2.projectPoints(q.world[s], rvec, tvec, q.K, None)
            ok = bool((np.linalg.norm(proj.reshape(-1, 2) - q.pixels[s], axis=1) < 10.0).all())
        reference.append(ok)
        if ok:
            poses.append((cv2.Rodrigues(rvec)[0], tvec.ravel()))
    reference = np.array(reference)
    assert reference.sum() > 30  # inlier-only samples and some lucky others
    assert (accepted != reference).sum() <= 1, np.flatnonzero(accepted != reference)
    # a fourth point repeating one of the first three (draws are with replacement) fits every
    # solution exactly: a tie either side may break; compare the others
    distinct = np.array([len(set(s)) == 4 for s in samples.T])
    both = np.flatnonzero(accepted & reference & distinct)
    ours = {j: k for k, j in enumerate(np.flatnonzero(accepted))}
    theirs = {j: k for k, j in enumerate(np.flatnonzero(reference))}
    for j in both:
        Rc, tc = poses[theirs[j]]
        assert np.abs(R[ours[j]] - Rc).max() < 1e-6
        assert np.abs(t[ours[j]] - tc).max() < 1e-6 * max(1, np.linalg.norm(tc))


def test_a_winner_never_refitted_is_returned_unrefined_with_zero_inliers():
    """ACE's test script scores DSAC*'s winner even when its refinement never refitted (no more than
    its own 4 samples within the threshold): the pose is the unrefined hypothesis, the count 0."""
    q = grid_query(np.random.default_rng(8), 1.0, noise_m=0.0)
    rng = np.random.default_rng(1)
    good = rng.choice(len(q.pixels), 4, replace=False)
    # 4 exact correspondences; every other one paired with a random pixel: no pose has a 5th inlier
    pixels = rng.uniform([0, 0], [640, 480], size=(40, 2))
    world = np.concatenate([q.world[good], q.world[rng.choice(len(q.world), 40, replace=False)]])
    pixels = np.concatenate([q.pixels[good], pixels])
    params = DsacParams(hypotheses=16)
    result = dsac_pose(pixels, world, q.K, params, np.random.default_rng(3))
    assert result is not None and result.inliers == 0
    estimate = PoseSolver("dsac", hypotheses=16).solve(pixels, world, q.K, seed=3)
    assert not estimate.failed and estimate.inliers == 0
    w2c = np.linalg.inv(estimate.cam_to_world)
    assert np.allclose(w2c[:3, :3], result.R, atol=1e-9) and np.allclose(w2c[:3, 3], result.t, atol=1e-9)
