"""Frames answer to their source names: every reader records them, one rule matches a pose line's name."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers.raw import (
    write_7scenes_raw,
    write_12scenes_raw,
    write_cambridge_raw,
    write_colmap_model,
    write_indoor6_raw,
    write_wayspots_scene,
)
from scipy.spatial.transform import Rotation

from scrbench.benchmark.results.external import score_poses
from scrbench.datasets.cambridge import prepare_cambridge
from scrbench.datasets.colmap import ColmapSplit, prepare_colmap
from scrbench.datasets.frame_names import SOURCE_NAMES_FILE, FrameIndex, normalize, without_extension
from scrbench.datasets.indoor6 import prepare_indoor6
from scrbench.datasets.loader import load_scene
from scrbench.datasets.scene import Frame
from scrbench.datasets.sevenscenes import prepare_7scenes
from scrbench.datasets.twelvescenes import prepare_12scenes
from scrbench.datasets.wayspots import prepare_wayspots
from scrbench.errors import DataError


def _line(name: str, c2w: np.ndarray) -> str:
    """A pose line as the "Limits of Pseudo Ground Truth" release writes it (world-to-camera, w first)."""
    w2c = np.linalg.inv(c2w)
    x, y, z, w = (float(v) for v in Rotation.from_matrix(w2c[:3, :3]).as_quat())
    return f"{name} {w!r} {x!r} {y!r} {z!r} " + " ".join(repr(float(v)) for v in w2c[:3, 3])


def _score_by_source_names(scene, tmp_path: Path, transform=lambda name: name) -> None:
    """Every query named by its (transformed) source name scores exactly: the rule found each one."""
    path = tmp_path / "by_source.txt"
    path.write_text("".join(_line(transform(f.source_name), f.cam_to_world) + "\n" for f in scene.queries))
    imported = score_poses(scene, path)
    assert imported.missing == []
    t, r = imported.results.errors()
    assert np.all(t < 1e-6) and np.all(r < 1e-4)


def test_7scenes_records_the_release_names(tmp_path):
    raw = write_7scenes_raw(tmp_path / "heads")
    prepare_7scenes(raw.root, tmp_path / "out", height=48, progress=False)
    scene = load_scene(tmp_path / "out")
    assert [f.source_name for f in scene.queries] == ["seq-02/frame-000000.color.png", "seq-02/frame-000001.color.png"]
    assert (tmp_path / "out" / "test" / SOURCE_NAMES_FILE).read_text().splitlines()[0] == \
        "seq-02-frame-000000\tseq-02/frame-000000.color.png"
    _score_by_source_names(scene, tmp_path)
    _score_by_source_names(scene, tmp_path, lambda n: n.replace("/", "\\"))  # Windows separators
    _score_by_source_names(scene, tmp_path, without_extension)  # seq-02/frame-000000
    _score_by_source_names(scene, tmp_path, lambda n: f"/data/7scenes/heads/{n}")  # a full path


def test_12scenes_cambridge_indoor6_wayspots_colmap_record_source_names(tmp_path):
    twelve = write_12scenes_raw(tmp_path / "apt1" / "kitchen")
    prepare_12scenes(twelve.root, tmp_path / "12", height=72, progress=False)
    cambridge = write_cambridge_raw(tmp_path / "ShopFacade")
    prepare_cambridge(cambridge.root, tmp_path / "cam", height=108, progress=False)
    indoor6 = write_indoor6_raw(tmp_path / "scene1")
    prepare_indoor6(indoor6.root, tmp_path / "i6", height=72, progress=False)
    wayspots = write_wayspots_scene(tmp_path / "wayspots_bears")
    prepare_wayspots(wayspots.root, tmp_path / "way", height=64, progress=False)
    colmap = write_colmap_model(tmp_path / "colmap")
    prepare_colmap(colmap.model, colmap.images, tmp_path / "col", ColmapSplit(test_every=3), progress=False)
    expected = {
        "12": ["data/frame-000000.color.jpg", "data/frame-000002.color.jpg"],  # frame 1 lost its pose
        "cam": [e.image for e in cambridge.kept("test")],
        "i6": [f"images/{s}.color.jpg" for s in indoor6.splits["test"]],
        "way": [f"test/rgb/{k}.color.jpg" for k in wayspots.splits["test"]],
        "col": ["sub/img000.jpg", "sub/img003.jpg"],
    }
    for folder, names in expected.items():
        scene = load_scene(tmp_path / folder)
        assert [f.source_name for f in scene.queries] == names, folder
        _score_by_source_names(scene, tmp_path)


def test_scenes_prepared_before_derive_their_names_or_say_to_prepare_again(tmp_path):
    raw = write_7scenes_raw(tmp_path / "heads")
    prepare_7scenes(raw.root, tmp_path / "out", height=48, progress=False)
    for split in ("train", "test"):
        (tmp_path / "out" / split / SOURCE_NAMES_FILE).unlink()  # as prepared before the names were recorded
    scene = load_scene(tmp_path / "out")
    assert scene.queries[0].source_name == "seq-02/frame-000000.color.png"  # derived from the stem
    _score_by_source_names(scene, tmp_path)

    colmap = write_colmap_model(tmp_path / "colmap")
    prepare_colmap(colmap.model, colmap.images, tmp_path / "col", ColmapSplit(test_every=3), progress=False)
    for split in ("train", "test"):
        (tmp_path / "col" / split / SOURCE_NAMES_FILE).unlink()
    scene = load_scene(tmp_path / "col")
    assert scene.queries[0].source_name is None  # sub/img000.jpg -> sub_img000 cannot be undone safely
    path = tmp_path / "p.txt"
    path.write_text(_line("sub_img000.jpg", scene.queries[0].cam_to_world) + "\n")
    assert score_poses(scene, path).missing == [f.id for f in scene.queries[1:]]  # the id still matches
    path.write_text(_line("sub/img000.jpg", scene.queries[0].cam_to_world) + "\n")
    with pytest.raises(DataError, match=r"p\.txt:1: unknown frame 'sub/img000.jpg' \(closest: .*\); this scene "
                                        r"records no source frame names .* re-run `scrbench prepare`"):
        score_poses(scene, path)


def _frames(*names: tuple[str, str | None]) -> list[Frame]:
    return [Frame(fid, Path(f"/s/test/rgb/{fid}.png"), np.eye(3), np.eye(4), source_name=src) for fid, src in names]


def test_the_one_rule():
    index = FrameIndex(_frames(("seq-01-frame-000000", "seq-01/frame-000000.color.png"),
                               ("seq-02-frame-000000", "seq-02/frame-000000.color.png"),
                               ("seq-02-frame-000007", "seq-02/frame-000007.color.png")))
    ids = lambda name: [f.id for f in index.lookup(name)]  # noqa: E731
    for name in ("seq-01/frame-000000.color.png", "seq-01\\frame-000000.color.png", "./seq-01/frame-000000",
                 "seq-01-frame-000000", "seq-01-frame-000000.png", "test/rgb/seq-01-frame-000000.png",
                 "C:\\data\\chess\\seq-01\\frame-000000.color.png", " seq-01/frame-000000.color "):
        assert ids(name) == ["seq-01-frame-000000"], name
    assert ids("frame-000007.color.png") == ["seq-02-frame-000007"]  # a bare file name, one frame has it
    assert sorted(ids("frame-000000.color.png")) == ["seq-01-frame-000000", "seq-02-frame-000000"]
    assert ids("seq-09/frame-000000.color.png") == []  # a folder of no frame: not silently another frame's
    with pytest.raises(DataError, match=r"f:3: frame name 'frame-000000.color.png' matches 2 frames "
                                        r"\('seq-01/frame-000000.color.png', 'seq-02/frame-000000.color.png'\); "
                                        "give more of its path"):
        index.find("frame-000000.color.png", "f:3")
    with pytest.raises(DataError, match=r"f:4: unknown frame 'seq-02/frame-000070.color.png' \(closest: "
                                        r"seq-02/frame-000007.color.png, seq-02/frame-000000.color.png"):
        index.find("seq-02/frame-000070.color.png", "f:4")
    assert normalize("\\a\\b") == "/a/b" and without_extension("a.b/c.color.png") == "a.b/c"


def test_kitti_frames_answer_to_their_image_names(kitti_path, tmp_path):
    scene = load_scene(kitti_path)
    query = scene.queries[0]
    path = tmp_path / "k.txt"
    path.write_text(_line(f"image_2/{query.image.name}", query.cam_to_world) + "\n")
    imported = score_poses(scene, path)
    assert imported.results.errors()[0][list(imported.results.frame_ids).index(query.id)] < 1e-6
