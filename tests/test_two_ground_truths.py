"""Two ground truths side by side: 7-Scenes and 12-Scenes prepared with the shipped (D-SLAM) poses and with
the release's SfM pseudo ground truth, recorded as gt_source and shown in the tables' scene headers."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers.raw import write_7scenes_raw, write_12scenes_raw
from scipy.spatial.transform import Rotation

from scrbench.benchmark.cli import main
from scrbench.benchmark.presentation.tables.build import build_table, to_wide
from scrbench.benchmark.results.store import ResultStore
from scrbench.datasets.loader import load_scene


def _pgt_line(name: str, c2w: np.ndarray, shift: float, focal: float | None) -> str:
    """A line of the release's pgt files: world-to-camera, the pose moved by ``shift`` metres."""
    w2c = np.linalg.inv(c2w)
    w2c[:3, 3] += shift
    x, y, z, w = (float(v) for v in Rotation.from_matrix(w2c[:3, :3]).as_quat())
    return (f"{name} {w!r} {x!r} {y!r} {z!r} " + " ".join(repr(float(v)) for v in w2c[:3, 3])
            + (f" {focal}" if focal else ""))


def test_7scenes_under_both_ground_truths_in_one_suite(tmp_path, capsys):
    raw = write_7scenes_raw(tmp_path / "raw" / "chess")
    pgt = tmp_path / "pgt" / "sfm" / "7scenes"
    pgt.mkdir(parents=True)
    for split in ("train", "test"):  # the SfM pgt is the shipped pose moved by 3 cm
        (pgt / f"chess_{split}.txt").write_text("".join(
            _pgt_line(f"{key[:6]}/{key[7:]}.color.png", raw.cam_to_world[key], 0.03, 526.22) + "\n"
            for key in raw.splits[split]))
    assert main(["prepare", "7scenes", str(raw.root), str(tmp_path / "chess"), "--height", "48", "--quiet"]) == 0
    assert main(["prepare", "7scenes", str(raw.root), str(tmp_path / "chess-sfm"), "--height", "48", "--quiet",
                 "--poses", str(pgt / "chess_train.txt"), "--poses", str(pgt / "chess_test.txt")]) == 0
    dslam, sfm = load_scene(tmp_path / "chess"), load_scene(tmp_path / "chess-sfm")
    assert (dslam.name, dslam.metadata["gt_source"]) == ("chess", "D-SLAM")
    assert (sfm.name, sfm.metadata["gt_source"], sfm.metadata["dataset_scene"]) == ("chess-sfm", "SfM", "chess")
    assert sfm.queries[0].K[0, 0] == 526.22  # the release's focal replaces ACE's 525
    # one estimates file (the shipped poses as estimates), scored against both ground truths at once
    estimates = tmp_path / "estimates"
    estimates.mkdir()
    (estimates / "chess_hloc.txt").write_text("".join(
        _pgt_line(f.source_name, f.cam_to_world, 0.0, None) + " 7.5 0.5\n" for f in dslam.queries))
    store = tmp_path / "s.sqlite"
    for scene in ("chess", "chess-sfm"):
        assert main(["score", "--scene", str(tmp_path / scene), "--poses", str(estimates), "--method-from",
                     "{scene}_{method}.txt", "--store", str(store), "--suite", "pgt", "--json"]) == 0
        run = json.loads(capsys.readouterr().out)["runs"][0]
        assert run["method"] == "hloc"
        # exact under D-SLAM; 3 cm off (in every axis: 5.2 cm) under SfM
        assert run["median_t_cm"] == pytest.approx(0.0 if scene == "chess" else np.sqrt(3) * 3.0, abs=1e-6)
    with ResultStore(store) as db:
        assert {(r.scene, r.extra["gt_source"]) for r in db.runs().itertuples()} == {
            ("chess", "D-SLAM"), ("chess-sfm", "SfM")}
        wide = to_wide(build_table("indoor6", db, include_reference=False, imported=True), "indoor6")
    headers = [scene for _title, scene in wide.cells.columns]
    assert "chess (D-SLAM)" in headers and "chess-sfm (SfM)" in headers


def test_12scenes_with_the_release_pgt(tmp_path):
    raw = write_12scenes_raw(tmp_path / "apt1" / "kitchen")
    kept = sorted(raw.cam_to_world)
    pgt = tmp_path / "apt1_kitchen_all.txt"
    pgt.write_text("".join(_pgt_line(f"data/{stem}.color.jpg", raw.cam_to_world[stem], 0.1, 90.0) + "\n"
                           for stem in kept[1:]))  # the first kept frame has no pgt pose: dropped
    assert main(["prepare", "12scenes", str(raw.root), str(tmp_path / "out"), "--height", "72", "--quiet",
                 "--poses", str(pgt), "--gt-source", "SfM"]) == 0
    scene = load_scene(tmp_path / "out")
    assert (scene.name, scene.metadata["gt_source"]) == ("apt1_kitchen-sfm", "SfM")
    assert kept[0] not in {f.id for f in scene.frames}
    for frame in scene.frames:
        expected = np.linalg.inv(raw.cam_to_world[frame.id])
        expected[:3, 3] += 0.1
        assert np.allclose(frame.world_to_cam, expected, atol=1e-9)
        assert frame.K[0, 0] == 90.0  # same height (72 px): the file's focal as given
