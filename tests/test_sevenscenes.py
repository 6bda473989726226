"""7-Scenes raw -> ACE layout: split files, ACE's focal, the three pose variants, depth conversion."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.raw import write_7scenes_raw
from scipy.spatial.transform import Rotation

from scrbench.benchmark.cli import main
from scrbench.datasets.ace_layout import read_ace_scene
from scrbench.datasets.check import check_scene
from scrbench.datasets.loader import load_scene
from scrbench.datasets.poses import read_pgt_lines
from scrbench.datasets.sevenscenes import DEPTH_TO_RGB, prepare_7scenes, read_split_file
from scrbench.errors import DataError


@pytest.fixture
def raw(tmp_path):
    return write_7scenes_raw(tmp_path / "heads")


def test_prepare_original(raw, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["prepare", "7scenes", str(raw.root), str(out), "--quiet"]) == 0
    assert "4 train, 2 test frames (6 written, 0 already done)" in capsys.readouterr().err
    scene = read_ace_scene(out)
    assert (scene.name, scene.dataset, scene.metadata["pose_variant"]) == ("heads", "7scenes", "original")
    assert [f.id for f in scene.mapping] == raw.splits["train"] == ["seq-01-frame-000000", "seq-01-frame-000001",
                                                                   "seq-03-frame-000000", "seq-03-frame-000001"]
    for frame in scene.frames:
        assert np.allclose(frame.cam_to_world, raw.cam_to_world[frame.id], atol=1e-12)
        # 480 px height from 48: everything scales by 10, so the focal is 5250 at 640x480
        assert np.allclose(frame.K, [[5250.0, 0, 320.0], [0, 5250.0, 240.0], [0, 0, 1]])
        assert frame.depth is None
    assert check_scene(out, progress=False).ok


def test_calibrated_poses_register_to_rgb(raw, tmp_path):
    out = tmp_path / "out"
    assert main(["prepare", "7scenes", str(raw.root), str(out), "--calibrated-poses", "--height", "48",
                 "--quiet"]) == 0
    for frame in read_ace_scene(out).frames:
        expected = raw.cam_to_world[frame.id] @ np.linalg.inv(DEPTH_TO_RGB)
        assert np.allclose(frame.cam_to_world, expected, atol=1e-9)


def _write_pgt(path, raw, keys, focal=None):
    """Pseudo-ground-truth lines for ``keys``: world-to-camera, the shipped pose shifted by 0.25 m."""
    lines = []
    for key in keys:
        w2c = np.linalg.inv(raw.cam_to_world[key])
        w2c[:3, 3] += 0.25
        x, y, z, w = (float(v) for v in Rotation.from_matrix(w2c[:3, :3]).as_quat())
        tx, ty, tz = (float(v) for v in w2c[:3, 3])
        seq, frame = key[:6], key[7:]
        extra = f" {focal}" if focal else ""
        lines.append(f"{seq}/{frame}.color.png {w!r} {x!r} {y!r} {z!r} {tx!r} {ty!r} {tz!r}{extra}")
    path.write_text("\n".join(lines) + "\n")


def test_pgt_poses_from_files(raw, tmp_path, capsys):
    train_keys = raw.splits["train"][:3]  # one train frame has no pgt pose: dropped
    _write_pgt(tmp_path / "heads_train.txt", raw, train_keys, focal=532.5)
    _write_pgt(tmp_path / "heads_test.txt", raw, raw.splits["test"])
    out = tmp_path / "out"
    assert main(["prepare", "7scenes", str(raw.root), str(out), "--height", "48", "--quiet",
                 "--poses", str(tmp_path / "heads_train.txt"), "--poses", str(tmp_path / "heads_test.txt")]) == 0
    assert "dropped 1 frames: no pseudo-ground-truth pose" in capsys.readouterr().err
    scene = read_ace_scene(out)
    assert [f.id for f in scene.mapping] == train_keys
    assert scene.metadata["pose_variant"] == "pgt"
    for frame in scene.frames:
        w2c = np.linalg.inv(raw.cam_to_world[frame.id])
        w2c[:3, 3] += 0.25
        assert np.allclose(frame.world_to_cam, w2c, atol=1e-9)
        assert frame.K[0, 0] == (532.5 if frame in scene.mapping else 525.0)


def test_pgt_file_errors(raw, tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("seq-01/frame-000000.color.png 1 0 0 0 0 0\n")
    with pytest.raises(DataError, match=r"bad.txt:1: expected 'IMAGE QW QX QY QZ TX TY TZ \[F\]'"):
        read_pgt_lines([bad])
    bad.write_text("seq-01/frame-000000.color.png 1 0 0 0 0 0 0\nseq-01/frame-000000 1 0 0 0 0 0 1\n")
    with pytest.raises(DataError, match=r"bad\.txt:2: frame 'seq-01/frame-000000' already listed in .*bad\.txt:1"):
        prepare_7scenes(raw.root, tmp_path / "out", variant="pgt", pgt_files=[bad], progress=False)
    with pytest.raises(DataError, match="needs the pseudo-ground-truth pose files"):
        prepare_7scenes(raw.root, tmp_path / "out", variant="pgt", progress=False)


def test_depth_kept_and_converted(raw, tmp_path):
    out = tmp_path / "out"
    prepare_7scenes(raw.root, out, height=24, depth=True, progress=False)
    scene = read_ace_scene(out)
    assert all(f.depth is not None for f in scene.frames)
    assert check_scene(out, progress=False).ok  # depth resized with the image (nearest neighbour)
    # a rerun without depth drops the depth files it wrote
    prepare_7scenes(raw.root, out, height=24, depth=False, progress=False)
    assert all(f.depth is None for f in read_ace_scene(out).frames)


def test_split_file_and_missing_sequences(raw, tmp_path):
    assert read_split_file(raw.root / "TrainSplit.txt") == ["seq-01", "seq-03"]
    (raw.root / "TestSplit.txt").write_text("sequence2\nseq4\n")
    with pytest.raises(DataError, match=r"TestSplit.txt:2: expected 'sequenceN', got 'seq4'"):
        prepare_7scenes(raw.root, tmp_path / "out", progress=False)
    zipped = write_7scenes_raw(tmp_path / "fire", zipped=True)
    with pytest.raises(DataError, match=r"seq-01: sequence not unpacked \(found seq-01.zip"):
        prepare_7scenes(zipped.root, tmp_path / "out2", progress=False)


def test_loader_names_the_prepare_command(raw):
    with pytest.raises(DataError, match=r"a raw 7-Scenes scene; convert it first: scrbench prepare 7scenes"):
        load_scene(raw.root)
