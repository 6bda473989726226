"""Issue 33 item 4 (scoring what is not what it seems): two `--scene` folders of one name, two files of one
method on one scene, and `score --dcre` on depth maps of another size or of a huge size."""

from __future__ import annotations

import json
import tracemalloc

import cv2
import numpy as np
import pytest
from helpers.raw import write_ace_scene
from scipy.spatial.transform import Rotation

from scrbench.benchmark.cli import main
from scrbench.benchmark.results.external import DcreOptions, score_poses
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring import dcre as dcre_module
from scrbench.benchmark.scoring.dcre import dcre
from scrbench.datasets.ace_layout import write_scene_metadata
from scrbench.datasets.loader import load_scene
from scrbench.errors import DataError


def _line(name: str, c2w: np.ndarray, shift_m: float = 0.0) -> str:
    w2c = np.linalg.inv(c2w)
    w2c[0, 3] += shift_m
    x, y, z, w = (float(v) for v in Rotation.from_matrix(w2c[:3, :3]).as_quat())
    return f"{name} {w!r} {x!r} {y!r} {z!r} " + " ".join(repr(float(v)) for v in w2c[:3, 3])


def _scene(root, name: str, seed: int, depth: bool = False):
    write_ace_scene(root, n_train=2, n_test=2, depth=depth, seed=seed)
    write_scene_metadata(root, {"name": name, "dataset": "ace", "metric": True})
    return load_scene(root)


def _estimates(path, scene, shift_m: float = 0.01):
    path.write_text("".join(_line(f.id, f.cam_to_world, shift_m) + "\n" for f in scene.queries))
    return path


def _errors(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("error:")]


def test_two_scene_folders_of_one_name_are_refused(tmp_path, capsys):
    first = _scene(tmp_path / "a", "chess", seed=1)
    _scene(tmp_path / "b", "chess", seed=2)  # same name, other poses: the ground truth would be the wrong one
    poses = _estimates(tmp_path / "chess_as.txt", first)
    store = tmp_path / "s.sqlite"
    assert main(["score", "--scene", str(tmp_path / "a"), "--scene", str(tmp_path / "b"), "--poses", str(poses),
                 "--method-from", "{scene}_{method}.txt", "--store", str(store)]) != 0
    err = _errors(capsys.readouterr().err)
    assert len(err) == 1 and "two scenes named 'chess'" in err[0] and str(tmp_path / "b") in err[0]
    assert not store.exists() or ResultStore(store).runs().empty
    # one folder given twice is one scene, not two
    assert main(["score", "--scene", str(tmp_path / "a"), "--scene", str(tmp_path / "a"), "--poses", str(poses),
                 "--method-from", "{scene}_{method}.txt", "--store", str(store)]) == 0


def test_two_files_of_one_method_on_one_scene_are_refused(tmp_path, capsys):
    scene = _scene(tmp_path / "chess", "chess", seed=1)
    (tmp_path / "x").mkdir()
    (tmp_path / "y").mkdir()
    one = _estimates(tmp_path / "x" / "as.txt", scene, 0.01)
    two = _estimates(tmp_path / "y" / "as.txt", scene, 0.5)
    other = _estimates(tmp_path / "y" / "dsac.txt", scene, 0.02)
    store = tmp_path / "s.sqlite"
    assert main(["score", "--scene", str(tmp_path / "chess"), "--poses", str(one), "--poses", str(two),
                 "--poses", str(other), "--method-from", "{method}.txt", "--store", str(store), "--json"]) == 2
    captured = capsys.readouterr()
    err = _errors(captured.err)
    assert len(err) == 2 and all("method 'as' on scene 'chess' also comes from" in line for line in err)
    assert str(two) in err[0] and str(one) in err[1]
    with ResultStore(store) as db:
        assert db.runs()["method"].tolist() == ["dsac"]  # the clash stored nothing, the other file is stored
    assert [r["method"] for r in json.loads(captured.out)["runs"]] == ["dsac"]
    # the same file given twice (itself and through its folder) is one file, not a clash
    assert main(["score", "--scene", str(tmp_path / "chess"), "--poses", str(other), "--poses", str(tmp_path / "y"),
                 "--method-from", "{method}.txt", "--store", str(tmp_path / "t.sqlite")]) == 0
    with ResultStore(tmp_path / "t.sqlite") as db:
        assert sorted(db.runs()["method"]) == ["as", "dsac"]


def test_dcre_refuses_a_depth_map_of_another_size(tmp_path, capsys):
    scene = _scene(tmp_path / "chess", "chess", seed=1, depth=True)
    bad = scene.queries[1].depth
    assert cv2.imwrite(str(bad), np.full((24, 32), 2000, np.uint16))  # half the image's 64x48
    poses = _estimates(tmp_path / "p.txt", scene)
    with pytest.raises(DataError, match=r"depth is 32x24, image is 64x48"):
        score_poses(scene, poses, dcre=DcreOptions())
    store = tmp_path / "s.sqlite"
    assert main(["score", "--scene", str(tmp_path / "chess"), "--poses", str(poses), "--dcre",
                 "--store", str(store)]) == 1
    err = _errors(capsys.readouterr().err)
    assert len(err) == 1 and f"{bad}: depth is 32x24, image is 64x48" in err[0]
    # `check` refuses it with the same words
    assert main(["check", str(tmp_path / "chess")]) != 0
    assert f"{bad}: depth is 32x24, image is 64x48" in capsys.readouterr().err
    assert score_poses(scene, poses).summary  # without --dcre the depth is not read


def test_dcre_refuses_a_map_above_the_stated_limit(tmp_path, monkeypatch):
    scene = _scene(tmp_path / "chess", "chess", seed=1, depth=True)
    poses = _estimates(tmp_path / "p.txt", scene)
    monkeypatch.setattr(dcre_module, "MAX_DEPTH_PIXELS", 64 * 48 - 1, raising=False)
    with pytest.raises(DataError, match=r"depth map is 64x48, above the 3,071 pixels DCRE reads"):
        score_poses(scene, poses, dcre=DcreOptions())


def test_dcre_memory_is_bounded_by_the_chunk_not_the_map(monkeypatch):
    # work counted in bytes allocated, not seconds: with 4,096 points a chunk, a 1000x800 map's reprojection
    # needs well under 10 bytes a pixel beyond the map itself (the whole map as points took ~150)
    monkeypatch.setattr(dcre_module, "CHUNK_PIXELS", 4096, raising=False)
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 5.0, (800, 1000)).astype(np.float32)
    K = np.array([[500.0, 0, 500.0], [0, 500.0, 400.0], [0, 0, 1]])
    gt = np.eye(4)
    est = np.eye(4)
    est[:3, 3] = [0.01, 0.0, 0.0]
    tracemalloc.start()
    try:
        mean, top = dcre(depth, K, gt, est)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 10 * depth.size, peak
    # and the figures are those of the whole map at once
    monkeypatch.setattr(dcre_module, "CHUNK_PIXELS", 1 << 30, raising=False)
    assert (mean, top) == pytest.approx(dcre(depth, K, gt, est), rel=1e-9)
