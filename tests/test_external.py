"""Importing poses made elsewhere: a file with known errors reproduces them, bad files fail clearly."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from scrbench.benchmark.cli import main
from scrbench.benchmark.results.external import read_ace_poses, score_poses
from scrbench.benchmark.results.store import ResultStore
from scrbench.datasets.ace_layout import write_ace_frame
from scrbench.datasets.loader import load_scene
from scrbench.datasets.scene import Frame, Scene
from scrbench.errors import DataError

N_QUERIES = 9
K = np.array([[100.0, 0, 16], [0, 100.0, 12], [0, 0, 1]])


def _gt_pose(i: int) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [10 * i, -7 * i, 3 * i], degrees=True).as_matrix()
    T[:3, 3] = [i * 0.5, -0.2 * i, 1.0 + 0.1 * i]
    return T


# known errors per query: translation (m) and rotation (deg), none on a threshold (12-digit files round)
T_ERR = np.array([0.01, 0.02, 0.03, 0.06, 0.08, 0.13, 0.21, 0.34, 0.55])
R_ERR = np.array([0.5, 1.5, 0.2, 4.0, 2.5, 6.0, 0.9, 3.3, 12.0])


def _estimate(i: int) -> np.ndarray:
    gt = _gt_pose(i)
    axis = np.array([1.0, 2.0, -0.5 + i])
    axis /= np.linalg.norm(axis)
    direction = np.array([np.cos(i), np.sin(i), 0.3])
    direction /= np.linalg.norm(direction)
    est = np.eye(4)
    est[:3, :3] = Rotation.from_rotvec(np.radians(R_ERR[i]) * axis).as_matrix() @ gt[:3, :3]
    est[:3, 3] = gt[:3, 3] + T_ERR[i] * direction
    return est


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("scene") / "tiny"
    image = np.full((24, 32, 3), 128, np.uint8)
    for i in range(3):
        write_ace_frame(root, "train", f"map{i:03d}", image, K, _gt_pose(i + 100))
    for i in range(N_QUERIES):
        write_ace_frame(root, "test", f"seq1_frame{i:05d}", image, K, _gt_pose(i))
    return root


@pytest.fixture(scope="module")
def scene(scene_dir):
    return load_scene(scene_dir)


def _ace_line(name: str, c2w: np.ndarray, extra: str = " 0.0 0.0 321") -> str:
    w2c = np.linalg.inv(c2w)
    x, y, z, w = Rotation.from_matrix(w2c[:3, :3]).as_quat()
    t = w2c[:3, 3]
    return f"{name} {w:.12f} {x:.12f} {y:.12f} {z:.12f} {t[0]:.12f} {t[1]:.12f} {t[2]:.12f}{extra}"


def _write_ace(path, skip=(), names=None):
    lines = []
    for i in range(N_QUERIES):
        if i in skip:
            continue
        name = names(i) if names else (f"test/rgb/seq1_frame{i:05d}.png" if i % 2 else f"seq1_frame{i:05d}")
        lines.append(_ace_line(name, _estimate(i)))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_ace_file_reproduces_known_errors_and_medians(scene, tmp_path):
    imported = score_poses(scene, _write_ace(tmp_path / "poses_ace.txt"))
    t, r = imported.results.errors()
    order = [int(f[-5:]) for f in imported.results.frame_ids]
    np.testing.assert_allclose(t, T_ERR[order], atol=1e-9)
    np.testing.assert_allclose(r, R_ERR[order], atol=1e-6)
    s = imported.summary
    assert s["median_t_cm"] == pytest.approx(100 * np.sort(T_ERR)[N_QUERIES // 2])  # 8 cm
    assert s["median_r_deg"] == pytest.approx(np.sort(R_ERR)[N_QUERIES // 2], abs=1e-6)  # 2.5 deg
    both = (T_ERR < 0.05) & (R_ERR < 5)
    assert s["recall_5cm_5deg_pct"] == pytest.approx(100 * both.mean())
    assert s["localized_pct"] == 100.0 and imported.missing == []
    assert imported.results.inliers.tolist() == [321] * N_QUERIES


def test_csv_file_reproduces_known_errors(scene, tmp_path):
    rows = ["frame,qw,qx,qy,qz,tx,ty,tz,inliers,seconds"]
    for i in range(N_QUERIES):
        est = _estimate(i)
        x, y, z, w = Rotation.from_matrix(est[:3, :3]).as_quat()
        if i == 4:
            rows.append(f"seq1_frame{i:05d}.png,,,,,,,,0,0.2")  # failed query
        else:
            rows.append(f"seq1_frame{i:05d}.png,{w},{x},{y},{z},{est[0, 3]},{est[1, 3]},{est[2, 3]},{10 + i},0.1")
    path = tmp_path / "poses.csv"
    path.write_text("\n".join(rows) + "\n")
    imported = score_poses(scene, path)
    t, r = imported.results.errors()
    expect_t = T_ERR.copy()
    expect_t[4] = np.inf
    np.testing.assert_allclose(t, expect_t, atol=1e-9)
    assert np.isinf(r[4])
    assert imported.summary["localized_pct"] == pytest.approx(100 * 8 / 9)
    assert imported.summary["mean_query_s"] == pytest.approx((8 * 0.1 + 0.2) / 9)
    assert imported.results.inliers[5] == 15


def test_missing_queries_are_failures(scene, tmp_path):
    imported = score_poses(scene, _write_ace(tmp_path / "p.txt", skip=(0, 1, 2, 3, 6)))
    assert sorted(imported.missing) == [f"seq1_frame{i:05d}" for i in (0, 1, 2, 3, 6)]
    assert imported.summary["localized_pct"] == pytest.approx(100 * 4 / 9)
    assert imported.summary["median_t_cm"] == np.inf  # 5 of 9 failed: the upper median is a failure


@pytest.mark.parametrize("content, message", [
    ("seq1_frame00000 1 0 0 0 0 0 0\nnot_a_frame 1 0 0 0 0 0 0\n", r"p\.txt:2: unknown frame 'not_a_frame'"),
    ("seq1_frame00001 1 0 0 0 0 0 0\ntest/rgb/seq1_frame00001.png 1 0 0 0 0 0 0\n",
     r"p\.txt:2: duplicate pose for frame 'seq1_frame00001' \(first on line 1\)"),
    ("map001 1 0 0 0 0 0 0\n", r"p\.txt:1: frame 'map001' is a mapping frame"),
    ("seq1_frame00000 2 0 0 0 0 0 0\n", r"p\.txt:1: quaternion norm is 2"),
    ("seq1_frame00000 1 0 0 0 0 0\n", r"p\.txt:1: expected 'name qw qx qy qz tx ty tz \.\.\.', got 7"),
    ("seq1_frame00000 1 0 0 zero 0 0 0\n", r"p\.txt:1: qz is not a number: 'zero'"),
])
def test_bad_ace_files(scene, tmp_path, content, message):
    path = tmp_path / "p.txt"
    path.write_text(content)
    with pytest.raises(DataError, match=message):
        score_poses(scene, path, "ace")


@pytest.mark.parametrize("content, message", [
    ("name,qw\nx,1\n", r"p\.csv:1: CSV header lacks column\(s\) frame, qx"),
    ("frame,qw,qx,qy,qz,tx,ty,tz\nseq1_frame00000,1,0,0,,0,0,0\n", r"p\.csv:2: pose is partly empty"),
    ("frame,qw,qx,qy,qz,tx,ty,tz\nseq1_frame00000,1,0,0,0,0,0,0,9\n", r"p\.csv:2: more fields"),
    ("frame,qw,qx,qy,qz,tx,ty,tz\nseq1_frame00000,1,0,0,0,0,0,0\nseq1_frame00000,1,0,0,0,0,0,0\n",
     r"p\.csv:3: duplicate pose"),
])
def test_bad_csv_files(scene, tmp_path, content, message):
    path = tmp_path / "p.csv"
    path.write_text(content)
    with pytest.raises(DataError, match=message):
        score_poses(scene, path)


def test_same_stem_in_two_folders_needs_the_path(tmp_path):
    frames = [Frame(f"{seq}/frame00001", tmp_path / seq / "frame00001.png", K, _gt_pose(i))
              for i, seq in enumerate(("seq1", "seq2"))]
    scene = Scene("s", "test", (Frame("m", tmp_path / "m.png", K, _gt_pose(5)),), tuple(frames))
    path = tmp_path / "p.txt"
    path.write_text(_ace_line("seq2/frame00001.png", _gt_pose(1)) + "\n" + _ace_line("seq1/frame00001", _gt_pose(0)))
    imported = score_poses(scene, path)
    assert imported.summary["median_t_cm"] == pytest.approx(0, abs=1e-6)
    path.write_text(_ace_line("frame00001.png", _gt_pose(1)))
    with pytest.raises(DataError, match=r"matches 2 frames \(.*\); give more of its path"):
        score_poses(scene, path)


def test_world_to_camera_convention(scene, tmp_path):
    """An ACE line holds world-to-camera: writing the camera-to-world pose instead is off by a lot."""
    gt = _gt_pose(3)
    x, y, z, w = Rotation.from_matrix(gt[:3, :3]).as_quat()
    path = tmp_path / "p.txt"
    path.write_text(f"seq1_frame00003 {w} {x} {y} {z} {gt[0, 3]} {gt[1, 3]} {gt[2, 3]}\n")
    assert not np.allclose(read_ace_poses(path).c2w[0], gt, atol=1e-3)
    path.write_text(_ace_line("seq1_frame00003", gt, extra=""))
    np.testing.assert_allclose(read_ace_poses(path).c2w[0], gt, atol=1e-9)


def test_score_command_json_and_store(scene_dir, tmp_path, capsys):
    poses = _write_ace(tmp_path / "poses_ace.txt", skip=(8,))
    store = tmp_path / "s.sqlite"
    args = ["score", "--scene", str(scene_dir), "--poses", str(poses), "--method", "colmap-loc",
            "--store", str(store), "--json"]
    assert main(args) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert "1 of 9 queries have no pose" in captured.err
    for key in ("median_t_cm", "median_r_deg", "recall_5cm_5deg_pct", "recall_10cm_5deg_pct", "localized_pct",
                "n_queries"):
        assert key in out
    assert out["n_queries"] == 9 and out["n_missing"] == 1
    errs = np.sort(np.append(T_ERR[:8], np.inf))
    assert out["median_t_cm"] == pytest.approx(100 * errs[4])
    with ResultStore(store) as db:
        runs = db.runs()
        assert runs[["suite", "method", "family", "scene"]].values.tolist() == [
            ["external", "colmap-loc", "external", "tiny"]]
        assert len(db.queries(int(runs["run_id"].iloc[0]))) == 9
    assert main(args) == 0  # the same file again: recognised, no duplicate
    assert json.loads(capsys.readouterr().out)["run_id"] == out["run_id"]
    # plain output, and a bad file is one line with exit status 2
    assert main(["score", "--scene", str(scene_dir), "--poses", str(poses), "--no-store"]) == 0
    assert "median_t_cm" in capsys.readouterr().out
    bad = tmp_path / "bad.txt"
    bad.write_text("nope 1 0 0 0 0 0 0\n")
    assert main(["score", "--scene", str(scene_dir), "--poses", str(bad), "--no-store"]) == 1  # 1 file failed
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.txt:1: unknown frame 'nope'" in err
