"""DCRE: the dense correspondence reprojection error, per query, against an independent projection."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from helpers.raw import write_7scenes_raw
from scipy.spatial.transform import Rotation

from scrbench.benchmark.cli import main
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.dcre import dcre, dcre_summary, recall_key, threshold_px
from scrbench.datasets.loader import load_scene
from scrbench.datasets.sevenscenes import DEPTH_FOCAL_LENGTH, DEPTH_TO_RGB, FOCAL_LENGTH, register_depth_to_rgb

K = np.array([[60.0, 0.0, 32.0], [0.0, 58.0, 24.0], [0.0, 0.0, 1.0]])


def _pose(rng) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = rng.normal(size=3)
    return T


def _independent_dcre(depth, K, gt, est):
    """The definition, written out with OpenCV: back-project every valid pixel centre with the
    ground truth, project with cv2.projectPoints under the estimate, compare with the pixel."""
    v, u = np.nonzero((depth >= 0.3) & (depth <= 10))
    pix = np.stack([u + 0.5, v + 0.5], axis=1)
    rays = np.linalg.solve(K, np.vstack([pix.T, np.ones(len(pix))]))
    cam = rays * depth[v, u]
    world = gt[:3, :3] @ cam + gt[:3, 3:4]
    w2c = np.linalg.inv(est)
    projected, _ = cv2.projectPoints(world.T, cv2.Rodrigues(w2c[:3, :3])[0], w2c[:3, 3], K, None)
    err = np.linalg.norm(projected[:, 0] - pix, axis=1)
    return err.mean(), err.max()


def test_dcre_matches_an_independent_projection_and_ignores_the_world_frame():
    rng = np.random.default_rng(0)
    for _ in range(20):
        depth = rng.uniform(0.5, 6.0, (48, 64))
        depth[rng.random(depth.shape) < 0.2] = 0.0  # no reading
        depth[0, :5] = 12.0  # beyond 10 m: not used
        gt = _pose(rng)
        delta = np.eye(4)
        delta[:3, :3] = Rotation.from_rotvec(rng.normal(scale=0.01, size=3)).as_matrix()
        delta[:3, 3] = rng.normal(scale=0.02, size=3)
        est = gt @ delta  # a small error in the camera frame: every point stays in front
        mean, top = dcre(depth, K, gt, est)
        ref_mean, ref_max = _independent_dcre(depth, K, gt, est)
        assert mean == pytest.approx(ref_mean, rel=1e-9) and top == pytest.approx(ref_max, rel=1e-9)
        world = _pose(rng)  # the same two cameras in another world frame: the same DCRE
        assert dcre(depth, K, world @ gt, world @ est) == pytest.approx((mean, top), rel=1e-9)
    assert dcre(depth, K, gt, gt) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert dcre(depth, K, gt, np.full((4, 4), np.nan)) == (np.inf, np.inf)
    assert np.isnan(dcre(np.zeros((4, 4)), K, gt, gt)[0])  # no valid depth: no DCRE


def test_threshold_scales_with_width_and_the_recall_counts_failures():
    assert threshold_px(640) == 10.0 and threshold_px(1280) == 20.0 and threshold_px(320, 4.0) == 2.0
    summary = dcre_summary(mean_px=[1, 2, np.inf, np.nan], max_px=[9.9, 15.0, np.inf, np.nan],
                           widths=[640, 1280, 640, 640])
    assert summary[recall_key()] == 50.0  # 9.9 < 10 and 15 < 20; a failure and a query without depth are not
    assert recall_key() == "recall_dcre_10px_pct" and summary["median_dcre_max_px"] == np.inf


def test_depth_registered_to_the_rgb_camera():
    depth = np.zeros((48, 64))
    depth[10, 20], depth[10, 21] = 2.0, 2.0
    out = register_depth_to_rgb(depth, (64, 48))
    # where the first point lands, by the published calibration written out
    p = np.array([(20.5 - 32) / DEPTH_FOCAL_LENGTH * 2, (10.5 - 24) / DEPTH_FOCAL_LENGTH * 2, 2.0, 1.0])
    q = DEPTH_TO_RGB @ p
    u, v = int(FOCAL_LENGTH * q[0] / q[2] + 32), int(FOCAL_LENGTH * q[1] / q[2] + 24)
    assert out[v, u] == pytest.approx(q[2], rel=1e-6)
    assert np.count_nonzero(out) == 2  # two valid points, two depth pixels; the rest has no depth
    assert np.count_nonzero(register_depth_to_rgb(np.zeros((48, 64)), (64, 48))) == 0


def test_score_with_dcre_stores_it_per_query(tmp_path, capsys):
    raw = write_7scenes_raw(tmp_path / "chess", size=(64, 48))
    out = tmp_path / "prepared"
    assert main(["prepare", "7scenes", str(raw.root), str(out), "--height", "48", "--depth", "--calibrated-poses",
                 "--quiet"]) == 0
    scene = load_scene(out)
    assert scene.metadata["depth_registered"] is True and all(f.depth is not None for f in scene.queries)
    lines = []
    for i, f in enumerate(scene.queries):
        est = f.cam_to_world.copy()
        est[:3, 3] += [0.002 * (i + 1), 0.0, 0.0]  # millimetres off: a few px at 5250 px focal
        w2c = np.linalg.inv(est)
        x, y, z, w = (float(v) for v in Rotation.from_matrix(w2c[:3, :3]).as_quat())
        lines.append(f"{f.source_name} {w} {x} {y} {z} {w2c[0, 3]} {w2c[1, 3]} {w2c[2, 3]}")
    poses = tmp_path / "chess_hloc.txt"
    poses.write_text("\n".join(lines) + "\n")
    store = tmp_path / "s.sqlite"
    assert main(["score", "--scene", str(out), "--poses", str(poses), "--dcre", "--store", str(store),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    with ResultStore(store) as db:
        q = db.queries(int(summary["run_id"]))
    expected = []
    for f, row in zip(scene.queries, q.itertuples(), strict=True):
        from scrbench.datasets.images import load_depth

        ref_mean, ref_max = _independent_dcre(load_depth(f.depth).astype(np.float64), f.K, f.cam_to_world,
                                              row.est_c2w)
        assert row.dcre_mean_px == pytest.approx(ref_mean, rel=1e-6)
        assert row.dcre_max_px == pytest.approx(ref_max, rel=1e-6)
        expected.append(ref_max < 10.0 * 64 / 640)
    assert summary["recall_dcre_10px_pct"] == pytest.approx(100.0 * np.mean(expected))
    # and `scrbench export` carries it per query
    table = tmp_path / "queries.csv"
    assert main(["export", str(table), "--store", str(store)]) == 0
    import pandas as pd

    exported = pd.read_csv(table)
    np.testing.assert_allclose(exported["dcre_max_px"].to_numpy(), q["dcre_max_px"].to_numpy(), rtol=1e-9)


def test_dcre_on_a_scene_without_depth_is_one_line_and_stores_nothing(tmp_path, capsys):
    raw = write_7scenes_raw(tmp_path / "chess")
    out = tmp_path / "prepared"
    assert main(["prepare", "7scenes", str(raw.root), str(out), "--height", "48", "--quiet"]) == 0
    scene = load_scene(out)
    poses = tmp_path / "p.txt"
    poses.write_text(f"{scene.queries[0].source_name} 1 0 0 0 0 0 0\n")
    store = tmp_path / "s.sqlite"
    assert main(["score", "--scene", str(out), "--poses", str(poses), "--dcre", "--store", str(store)]) == 1
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(err) == 1 and f"{poses}: DCRE needs depth maps, and scene 'chess' has none" in err[0]
    with ResultStore(store) as db:
        assert db.runs().empty
