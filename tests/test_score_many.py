"""`scrbench score` with many files: --poses repeated or a folder, --method-from, one line per bad file."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers.raw import write_7scenes_raw
from scipy.spatial.transform import Rotation

from scrbench.benchmark.cli import main
from scrbench.benchmark.results.external import NamePattern
from scrbench.benchmark.results.store import ResultStore
from scrbench.datasets.loader import load_scene
from scrbench.datasets.sevenscenes import prepare_7scenes
from scrbench.errors import ScrbenchError


def _line(name: str, c2w: np.ndarray, shift_m: float = 0.0, extra: str = "") -> str:
    w2c = np.linalg.inv(c2w)
    w2c[0, 3] += shift_m  # moves the camera centre by shift_m (rotation unchanged)
    x, y, z, w = (float(v) for v in Rotation.from_matrix(w2c[:3, :3]).as_quat())
    return f"{name} {w!r} {x!r} {y!r} {z!r} " + " ".join(repr(float(v)) for v in w2c[:3, 3]) + extra


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    """Two prepared 7-Scenes scenes, chess and fire (queries: seq-02 and seq-04, 3 frames each)."""
    root = tmp_path_factory.mktemp("7scenes")
    out = {}
    for name, seed in (("chess", 4), ("fire", 5)):
        raw = write_7scenes_raw(root / "raw" / name, train=(1, 3), test=(2, 4), frames=3, seed=seed)
        prepare_7scenes(raw.root, root / name, height=48, progress=False)
        out[name] = root / name
    return out


def _write_estimates(folder, scene_dir, scene_name, method, shift_m):
    """An estimates file as the release names and writes it: every query by its source name."""
    scene = load_scene(scene_dir)
    path = folder / f"{scene_name}_{method}.txt"
    path.write_text("".join(_line(f.source_name, f.cam_to_world, shift_m, " 0.5 0.02") + "\n"
                            for f in scene.queries))
    return path


def test_a_folder_of_estimates_for_two_scenes_in_one_call(scenes, tmp_path, capsys):
    folder = tmp_path / "estimates"
    folder.mkdir()
    shifts = {"as": 0.01, "dsac_rgb": 0.07}
    for scene in scenes:
        for method, shift in shifts.items():
            _write_estimates(folder, scenes[scene], scene, method, shift)
    (folder / "README.md").write_text("not an estimates file\n")  # in a folder, a non-matching file is skipped
    store = tmp_path / "s.sqlite"
    args = ["score", "--scene", str(scenes["chess"]), "--scene", str(scenes["fire"]), "--poses", str(folder),
            "--method-from", "{scene}_{method}.txt", "--store", str(store), "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["failures"] == []
    assert sorted((r["scene"], r["method"]) for r in out["runs"]) == [
        ("chess", "as"), ("chess", "dsac_rgb"), ("fire", "as"), ("fire", "dsac_rgb")]
    for r in out["runs"]:  # 1 cm is within 5 cm / 5 deg, 7 cm is not
        assert r["recall_5cm_5deg_pct"] == (100.0 if r["method"] == "as" else 0.0)
        assert r["median_t_cm"] == pytest.approx(100 * shifts[r["method"]], abs=1e-6)
    with ResultStore(store) as db:
        runs = db.runs()
        assert sorted(zip(runs["scene"], runs["method"], strict=True)) == [
            ("chess", "as"), ("chess", "dsac_rgb"), ("fire", "as"), ("fire", "dsac_rgb")]


def test_bad_files_fail_one_line_each_and_the_others_are_stored(scenes, tmp_path, capsys):
    scene = load_scene(scenes["chess"])
    q, m = scene.queries, scene.mapping
    good = _write_estimates(tmp_path, scenes["chess"], "chess", "hloc", 0.01)
    bad = {
        "chess_mapping.txt": (_line(q[0].source_name, q[0].cam_to_world) + "\n"
                              + _line(m[0].source_name, m[0].cam_to_world) + "\n",
                              r"chess_mapping\.txt:2: frame 'seq-01/frame-000000\.color\.png' is a mapping frame"),
        "chess_unknown.txt": (_line("seq-02/frame-000009.color.png", q[0].cam_to_world) + "\n",
                              r"chess_unknown\.txt:1: unknown frame 'seq-02/frame-000009\.color\.png' \(closest: "
                              r"seq-02/frame-00000"),
        "chess_twice.txt": (_line(q[1].source_name, q[1].cam_to_world) + "\n" + _line(q[1].id, q[1].cam_to_world)
                            + "\n", r"chess_twice\.txt:2: duplicate pose for frame 'seq-02-frame-000001' \(first on "
                                    r"line 1\)"),
        "other-name.txt": (_line(q[0].source_name, q[0].cam_to_world) + "\n",
                           r"other-name\.txt: file name does not match --method-from '\{scene\}_\{method\}\.txt'"),
        "chess_ambiguous.txt": (_line("frame-000000.color.png", q[0].cam_to_world) + "\n",
                                r"chess_ambiguous\.txt:1: frame name 'frame-000000\.color\.png' matches 2 frames"),
    }
    paths = []
    for name, (content, _message) in bad.items():
        (tmp_path / name).write_text(content)
        paths.append(tmp_path / name)
    store = tmp_path / "s.sqlite"
    argv = ["score", "--scene", str(scenes["chess"]), "--method-from", "{scene}_{method}.txt", "--store", str(store)]
    for path in [good, *paths]:
        argv += ["--poses", str(path)]
    assert main(argv) == len(bad)  # the exit status counts the files that failed
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("error: ")]
    assert len(lines) == len(bad)
    for line, (_content, message) in zip(lines, bad.values(), strict=True):
        assert __import__("re").search(message, line), line
    assert "scored 1 file(s), 5 failed" in err
    with ResultStore(store) as db:  # only the good file is stored
        assert db.runs()["method"].tolist() == ["hloc"]


def test_single_file_options_and_misuse(scenes, tmp_path, capsys):
    path = _write_estimates(tmp_path, scenes["chess"], "chess", "as", 0.0)
    other = _write_estimates(tmp_path, scenes["chess"], "chess", "hloc", 0.0)
    base = ["score", "--scene", str(scenes["chess"]), "--no-store"]
    assert main([*base, "--poses", str(path), "--poses", str(other)]) == 2
    assert "several poses files need --method-from" in capsys.readouterr().err
    assert main([*base, "--poses", str(path), "--method", "x", "--method-from", "{scene}_{method}.txt"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main([*base, "--poses", str(tmp_path), "--method-from", "{method}.csv"]) == 2
    assert "no file matches --method-from '{method}.csv'" in capsys.readouterr().err
    assert main([*base, "--poses", str(path), "--method", "as", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["recall_5cm_5deg_pct"] == 100.0  # one file: its figures


def test_name_pattern():
    pattern = NamePattern("{scene}_{method}.txt")
    scenes = {"apt1": "apt1", "apt1_kitchen": "apt1_kitchen", "chess": "chess-sfm"}
    assert pattern.match("apt1_kitchen_dsac_rgb.txt", scenes) == ("apt1_kitchen", "dsac_rgb")  # longest scene first
    assert pattern.match("chess_as.txt", scenes) == ("chess-sfm", "as")  # the dataset's scene name
    assert pattern.match("fire_as.txt", scenes) is None
    assert NamePattern("poses_{method}*.csv").match("poses_ace_v2.csv", {}) == ("", "ace_v2")
    for bad in ("{scene}.txt", "{method}_{method}", "{who}_{method}"):
        with pytest.raises(ScrbenchError, match="--method-from"):
            NamePattern(bad)
