"""Issue 33 item 1: a folder a pose line's name states must match; it is never dropped to reach a frame
of another sequence (`prepare 7scenes --poses` and `scrbench score` share the rule: datasets/frame_names)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers.raw import write_7scenes_raw, write_ace_scene
from scipy.spatial.transform import Rotation

from scrbench.benchmark.cli import main
from scrbench.benchmark.results.external import score_poses
from scrbench.datasets.ace_layout import POSES_NOT_HELD, read_ace_scene
from scrbench.datasets.frame_names import SOURCE_NAMES_FILE, FrameIndex
from scrbench.datasets.loader import load_scene
from scrbench.datasets.scene import Frame
from scrbench.errors import DataError


def _pgt_line(name: str, c2w: np.ndarray) -> str:
    """A line of the "Limits of Pseudo Ground Truth" release: world-to-camera, quaternion w first."""
    w2c = np.linalg.inv(c2w)
    x, y, z, w = (float(v) for v in Rotation.from_matrix(w2c[:3, :3]).as_quat())
    return f"{name} {w!r} {x!r} {y!r} {z!r} " + " ".join(repr(float(v)) for v in w2c[:3, 3])


def _remove_frame(root: Path, sequence: int, frame: int) -> None:
    """A partial raw folder: one frame of a sequence gone (its colour, depth and pose files)."""
    for path in (root / f"seq-{sequence:02d}").glob(f"frame-{frame:06d}.*"):
        path.unlink()


def _far_pose(seed: int) -> np.ndarray:
    c2w = np.eye(4)
    c2w[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    c2w[:3, 3] = [100.0 + seed, -50.0, 7.0]
    return c2w


def test_heads_a_sequence_the_raw_folder_lacks_lands_on_no_frame(tmp_path, capsys):
    # heads' SfM train file names seq-02 frames; this partial raw folder holds seq-03 (train) and seq-01
    # (test), and only seq-01 holds a frame-000001: the seq-02 line must not become seq-01's pose
    raw = write_7scenes_raw(tmp_path / "heads", train=(3,), test=(1,))
    _remove_frame(raw.root, 3, 1)
    train = tmp_path / "heads_train.txt"
    train.write_text(_pgt_line("seq-03/frame-000000.color.png", raw.cam_to_world["seq-03-frame-000000"]) + "\n"
                     + _pgt_line("seq-02/frame-000001.color.png", _far_pose(1)) + "\n")
    test = tmp_path / "heads_test.txt"
    test.write_text(_pgt_line("seq-01/frame-000000.color.png", raw.cam_to_world["seq-01-frame-000000"]) + "\n")
    out = tmp_path / "out"
    assert main(["prepare", "7scenes", str(raw.root), str(out), "--height", "48", "--quiet",
                 "--poses", str(train), "--poses", str(test)]) == 0
    err = capsys.readouterr().err
    assert "dropped 1 frames: no pseudo-ground-truth pose" in err
    assert "1 poses name frames this scene does not hold (first: seq-02/frame-000001.color.png)" in err
    scene = read_ace_scene(out)
    assert [f.id for f in scene.queries] == ["seq-01-frame-000000"]  # seq-01's frame-000001 has no pose
    assert scene.metadata[POSES_NOT_HELD] == {"count": 1, "first": ["seq-02/frame-000001.color.png"]}
    for frame in scene.frames:
        assert np.allclose(frame.cam_to_world, raw.cam_to_world[frame.id], atol=1e-9)


def test_heads_the_test_frame_keeps_its_own_pose(tmp_path, capsys):
    # the case the issue caught by luck: the test file lists seq-01/frame-000001 too, which used to read as
    # "already listed" (the seq-02 line had taken it)
    raw = write_7scenes_raw(tmp_path / "heads", train=(3,), test=(1,))
    _remove_frame(raw.root, 3, 1)
    train = tmp_path / "heads_train.txt"
    train.write_text(_pgt_line("seq-02/frame-000001.color.png", _far_pose(2)) + "\n"
                     + _pgt_line("seq-03/frame-000000.color.png", raw.cam_to_world["seq-03-frame-000000"]) + "\n")
    test = tmp_path / "heads_test.txt"
    test.write_text("".join(_pgt_line(f"seq-01/frame-00000{i}.color.png", raw.cam_to_world[f"seq-01-frame-00000{i}"])
                            + "\n" for i in (0, 1)))
    out = tmp_path / "out"
    assert main(["prepare", "7scenes", str(raw.root), str(out), "--height", "48", "--quiet", "--json",
                 "--poses", str(train), "--poses", str(test)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["frames"] == {"train": 1, "test": 2}
    assert doc["notes"] == ["1 poses name frames this scene does not hold (first: seq-02/frame-000001.color.png); "
                            "left out, never matched to another frame"]
    for frame in read_ace_scene(out).frames:
        assert np.allclose(frame.cam_to_world, raw.cam_to_world[frame.id], atol=1e-9)


def test_chess_a_seq02_name_is_not_ambiguous_between_other_sequences(tmp_path, capsys):
    # chess: the seq-02 name read "matches 2 frames (seq-03/..., seq-05/...)"; it names neither
    raw = write_7scenes_raw(tmp_path / "chess", train=(4,), test=(3, 5))
    _remove_frame(raw.root, 4, 1)
    train = tmp_path / "chess_train.txt"
    train.write_text(_pgt_line("/data/7scenes/chess/seq-04/frame-000000.color.png",
                               raw.cam_to_world["seq-04-frame-000000"]) + "\n"  # folders outside the scene go
                     + "".join(_pgt_line(f"seq-02/frame-00000{i}.color.png", _far_pose(3 + i)) + "\n" for i in (0, 1)))
    test = tmp_path / "chess_test.txt"
    test.write_text("".join(_pgt_line(f"{key[:6]}/{key[7:]}.color.png", raw.cam_to_world[key]) + "\n"
                            for key in raw.splits["test"]))
    out = tmp_path / "out"
    assert main(["prepare", "7scenes", str(raw.root), str(out), "--height", "48", "--quiet",
                 "--poses", str(train), "--poses", str(test)]) == 0
    err = capsys.readouterr().err
    assert "2 poses name frames this scene does not hold (first: seq-02/frame-000000.color.png, " \
           "seq-02/frame-000001.color.png)" in err
    scene = read_ace_scene(out)
    assert [f.id for f in scene.mapping] == ["seq-04-frame-000000"]
    assert len(scene.queries) == 4
    for frame in scene.frames:
        assert np.allclose(frame.cam_to_world, raw.cam_to_world[frame.id], atol=1e-9)


def _ace_scene_with_sequences(root: Path) -> None:
    """An ACE-layout scene whose ids carry no folder (``test-001``) but whose source names do (``seq-01/``)."""
    write_ace_scene(root, n_train=2, n_test=2)
    for split in ("train", "test"):
        (root / split / SOURCE_NAMES_FILE).write_text(
            "".join(f"{split}-{i:03d}\tseq-01/{split}-{i:03d}.color.png\n" for i in range(2)))


def test_score_refuses_a_line_of_another_sequence(tmp_path, capsys):
    _ace_scene_with_sequences(tmp_path / "scene")
    scene = load_scene(tmp_path / "scene")
    query = scene.queries[1]
    poses = tmp_path / "poses.txt"
    poses.write_text(_pgt_line("seq-02/test-001.color.png", query.cam_to_world) + "\n")
    with pytest.raises(DataError, match=r"poses\.txt:1: unknown frame 'seq-02/test-001\.color\.png'"):
        score_poses(scene, poses)
    assert main(["score", "--scene", str(tmp_path / "scene"), "--poses", str(poses), "--no-store"]) == 1
    assert "unknown frame 'seq-02/test-001.color.png'" in capsys.readouterr().err
    # the layouts that drop folders keep working: folders outside the scene, the ACE layout's own path, its
    # source name, and the bare id
    for name in ("seq-01/test-001.color.png", "/data/chess/test-001.png", "test/rgb/test-001.png", "test-001",
                 "C:\\scenes\\chess\\seq-01\\test-001.color.png"):
        poses.write_text(_pgt_line(name, query.cam_to_world) + "\n")
        imported = score_poses(scene, poses)
        assert imported.missing == [scene.queries[0].id], name


def test_the_rule_on_frames_whose_ids_carry_no_folder():
    frames = [Frame(fid, Path(f"/s/test/rgb/{fid}.png"), np.eye(3), np.eye(4), source_name=src) for fid, src in
              (("frame-000768", "seq-01/frame-000768.color.png"), ("a", "seq1/a.png"), ("b", None))]
    index = FrameIndex(frames)
    ids = lambda name: [f.id for f in index.lookup(name)]  # noqa: E731
    assert ids("seq-02/frame-000768.color.png") == []  # another sequence, same kind of folder
    assert ids("x/seq-02/rgb/frame-000768.png") == []  # stated further out, still stated
    assert ids("seq-01/frame-000768.color.png") == ["frame-000768"]
    assert ids("/data/chess/frame-000768.png") == ["frame-000768"]  # folders outside the scene
    assert ids("frame-000768.color.png") == ["frame-000768"]
    assert ids("seq2/a.png") == [] and ids("KingsCollege/seq1/a.png") == ["a"] and ids("rgb/a.png") == ["a"]
    assert ids("seq-07/b.png") == ["b"]  # no source name: the id alone, as before
