"""Loopback on the exact formats of the "On the Limits of Pseudo Ground Truth" release: a raw 7-Scenes
scene of two test sequences, the release's pgt files (``pgt/sfm/7scenes/chess_{train,test}.txt``:
``rgb_file qw qx qy qz tx ty tz f``) and estimates files (``estimates/sfm/7scenes/chess_<method>.txt``,
one with the extra columns some methods carry), prepared and scored end to end; the recalls are
computed here independently from the text files, as the release's evaluation defines them."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from helpers.raw import write_7scenes_raw
from scipy.spatial.transform import Rotation

from scrbench.benchmark.cli import main
from scrbench.benchmark.results.store import ResultStore
from scrbench.datasets.images import load_depth
from scrbench.datasets.loader import load_scene


def _release_line(name: str, w2c: np.ndarray, extra: str = "") -> str:
    """A line as the release writes it: 6 significant decimals, w first, world-to-camera."""
    x, y, z, w = (float(v) for v in Rotation.from_matrix(w2c[:3, :3]).as_quat())
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    return f"{name} {w:.6f} {x:.6f} {y:.6f} {z:.6f} {w2c[0, 3]:.6f} {w2c[1, 3]:.6f} {w2c[2, 3]:.6f}{extra}"


def _read_release(path) -> dict[str, np.ndarray]:
    """name -> camera-to-world, read the release's way (its own convention, written out here)."""
    poses = {}
    for line in path.read_text().splitlines():
        f = line.split()
        w2c = np.eye(4)
        w2c[:3, :3] = Rotation.from_quat([float(f[2]), float(f[3]), float(f[4]), float(f[1])]).as_matrix()
        w2c[:3, 3] = [float(v) for v in f[5:8]]
        poses[f[0]] = np.linalg.inv(w2c)
    return poses


def _pose_error(gt: np.ndarray, est: np.ndarray) -> float:
    """The release's pose error: max(rotation error in deg, translation error in cm)."""
    r = np.degrees(np.linalg.norm(cv2.Rodrigues(est[:3, :3] @ gt[:3, :3].T)[0]))
    return max(r, 100.0 * float(np.linalg.norm(gt[:3, 3] - est[:3, 3])))


@pytest.fixture(scope="module")
def release(tmp_path_factory):
    root = tmp_path_factory.mktemp("release")
    raw = write_7scenes_raw(root / "7scenes" / "chess", train=(1, 2), test=(3, 4), frames=3, size=(64, 48))
    rng = np.random.default_rng(7)
    names = {key: f"{key[:6]}/{key[7:]}.color.png" for keys in raw.splits.values() for key in keys}
    pgt_dir = root / "pgt" / "sfm" / "7scenes"
    pgt_dir.mkdir(parents=True)
    sfm = {}  # the SfM pseudo ground truth: the shipped pose, moved and turned a little
    for split in ("train", "test"):
        lines = []
        for key in raw.splits[split]:
            w2c = np.linalg.inv(raw.cam_to_world[key])
            w2c[:3, :3] = Rotation.from_rotvec(rng.normal(scale=0.002, size=3)).as_matrix() @ w2c[:3, :3]
            w2c[:3, 3] += rng.normal(scale=0.01, size=3)
            lines.append(_release_line(names[key], w2c, " 526.22"))
            sfm[names[key]] = w2c
        (pgt_dir / f"chess_{split}.txt").write_text("\n".join(lines) + "\n")
    est_dir = root / "estimates" / "sfm" / "7scenes"
    est_dir.mkdir(parents=True)
    test_names = [names[k] for k in raw.splits["test"]]
    # hloc: every query, errors from 1 to 12 cm; dsac_rgbd: extra columns, one query missing
    offsets = {"hloc": [0.01, 0.03, 0.045, 0.06, 0.08, 0.12], "dsac_rgbd": [0.002, 0.02, 0.07, 0.04, 0.3, None]}
    for method, offs in offsets.items():
        lines = []
        for name, off in zip(test_names, offs, strict=True):
            if off is None:
                continue
            w2c = sfm[name].copy()
            w2c[:3, 3] += rng.normal(size=3) / np.sqrt(3) * off
            lines.append(_release_line(name, w2c, " 0.459619 0.023199" if method == "dsac_rgbd" else ""))
        (est_dir / f"chess_{method}.txt").write_text("\n".join(lines) + "\n")
    return root, raw


def test_release_formats_prepared_and_scored_end_to_end(release, tmp_path, capsys):
    root, raw = release
    pgt_dir, est_dir = root / "pgt" / "sfm" / "7scenes", root / "estimates" / "sfm" / "7scenes"
    out = tmp_path / "chess-sfm"
    assert main(["prepare", "7scenes", str(raw.root), str(out), "--height", "48", "--depth", "--quiet",
                 "--poses", str(pgt_dir / "chess_train.txt"), "--poses", str(pgt_dir / "chess_test.txt")]) == 0
    scene = load_scene(out)
    assert (scene.name, scene.metadata["gt_source"], len(scene.queries)) == ("chess-sfm", "SfM", 6)
    store = tmp_path / "s.sqlite"
    assert main(["score", "--scene", str(out), "--poses", str(est_dir), "--method-from", "{scene}_{method}.txt",
                 "--dcre", "--store", str(store), "--json"]) == 0
    runs = {r["method"]: r for r in json.loads(capsys.readouterr().out)["runs"]}
    assert sorted(runs) == ["dsac_rgbd", "hloc"] and runs["dsac_rgbd"]["n_missing"] == 1

    # the recall, independently: from the text files, by the release's definition
    gt = _read_release(pgt_dir / "chess_test.txt")
    for method, run in runs.items():
        est = _read_release(est_dir / f"chess_{method}.txt")
        errors = [_pose_error(gt[name], est[name]) if name in est else np.inf for name in gt]
        assert run["recall_5cm_5deg_pct"] == pytest.approx(100.0 * np.mean(np.array(errors) < 5.0))
        assert 0 < run["recall_5cm_5deg_pct"] < 100  # the fixture straddles the threshold

    # DCRE, independently: each query's prepared depth through the two poses with OpenCV
    frames = {f.source_name: f for f in scene.queries}
    with ResultStore(store) as db:
        for method, run in runs.items():
            q = db.queries(int(run["run_id"])).set_index("frame_id")
            est = _read_release(est_dir / f"chess_{method}.txt")
            recalled = []
            for name, gt_pose in gt.items():
                frame = frames[name]
                if name not in est:
                    assert np.isinf(q.loc[frame.id, "dcre_max_px"])  # a missing query fails
                    recalled.append(False)
                    continue
                depth = load_depth(frame.depth).astype(np.float64)
                v, u = np.nonzero((depth >= 0.3) & (depth <= 10))
                pix = np.stack([u + 0.5, v + 0.5], axis=1)
                cam = np.linalg.solve(frame.K, np.vstack([pix.T, np.ones(len(pix))])) * depth[v, u]
                world = gt_pose[:3, :3] @ cam + gt_pose[:3, 3:4]
                w2c = np.linalg.inv(est[name])
                proj = cv2.projectPoints(world.T, cv2.Rodrigues(w2c[:3, :3])[0], w2c[:3, 3], frame.K, None)[0][:, 0]
                err = np.linalg.norm(proj - pix, axis=1)
                assert q.loc[frame.id, "dcre_max_px"] == pytest.approx(err.max(), rel=1e-4)
                assert q.loc[frame.id, "dcre_mean_px"] == pytest.approx(err.mean(), rel=1e-4)
                recalled.append(err.max() < 10.0 * 64 / 640)
            assert run["recall_dcre_10px_pct"] == pytest.approx(100.0 * np.mean(recalled))

    # the tables: the scene headed by its ground truth, the DCRE recall after the pose recall on request
    from scrbench.benchmark.presentation.tables.build import build_table, to_wide

    with ResultStore(store) as db:
        plain = to_wide(build_table("indoor6", db, include_reference=False, imported=True), "indoor6")
        both = to_wide(build_table("indoor6", db, include_reference=False, imported=True, figures=("dcre",)),
                       "indoor6")
    column = next(c for c in both.cells.columns if c[1] == "chess-sfm (SfM)")
    row = next(r for r in both.cells.index if "hloc" in r[1])
    hloc = runs["hloc"]
    assert plain.cells.loc[row, column] == f"{hloc['recall_5cm_5deg_pct']:.1f}"
    assert both.cells.loc[row, column] == f"{hloc['recall_5cm_5deg_pct']:.1f}/{hloc['recall_dcre_10px_pct']:.1f}"
