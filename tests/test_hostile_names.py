"""Hostile names and outputs, third pass (issue 21, items 5-9): derived file names that never collide,
a regression gate that cannot pass by comparing nothing, a method's bad estimates failing its own job,
a report that tells nothing it need not, and one-line messages that point the right way."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from scrbench.errors import ScrbenchError
from scrbench.methods.base import Estimate, check_estimates

# -- item 7: a method's bad output is the method's failure ----------------------------------------------

IDS = ["q0", "q1"]


def _estimates(**change) -> list[Estimate]:
    out = [Estimate("q0", np.eye(4), inliers=10, seconds=0.01), Estimate("q1", None, inliers=0, seconds=0.02)]
    for field, value in change.items():
        setattr(out[0], field, value)
    return out


def test_sound_estimates_pass_the_check():
    given = _estimates()
    assert all(a is b for a, b in zip(check_estimates("m", given, IDS), given, strict=True))
    assert len(check_estimates("m", iter(_estimates(seconds=0, inliers=np.int64(3))), IDS)) == 2


@pytest.mark.parametrize("change, field", [
    ({"seconds": -1.0}, "seconds"), ({"seconds": float("nan")}, "seconds"), ({"seconds": float("inf")}, "seconds"),
    ({"seconds": "1"}, "seconds"), ({"inliers": -1}, "inliers"), ({"inliers": 2.5}, "inliers"),
    ({"cam_to_world": np.full((4, 4), np.nan)}, "cam_to_world"), ({"cam_to_world": np.eye(3)}, "cam_to_world"),
    ({"cam_to_world": 2 * np.eye(4)}, "cam_to_world"), ({"cam_to_world": np.diag([1.0, 1, -1, 1])}, "cam_to_world"),
    ({"cam_to_world": [["a"] * 4] * 4}, "cam_to_world"), ({"frame_id": "q9"}, "frame_id"),
    ({"frame_id": 0}, "frame_id"), ({"frame_id": "q1"}, "frame_id"),
])
def test_each_bad_field_is_one_line_naming_the_method_and_the_field(change, field):
    with pytest.raises(ScrbenchError) as info:
        check_estimates("my-plugin", _estimates(**change), IDS)
    message = str(info.value)
    assert message.startswith("method 'my-plugin': ") and field in message and "\n" not in message, message


def test_missing_reordered_and_foreign_estimates_are_refused():
    with pytest.raises(ScrbenchError, match=r"1 estimates for 2 queries \(no estimate for frame 'q1'\)"):
        check_estimates("m", _estimates()[:1], IDS)
    with pytest.raises(ScrbenchError, match="not in the order of the queries"):
        check_estimates("m", _estimates()[::-1], IDS)
    with pytest.raises(ScrbenchError, match="is a dict, not an Estimate"):
        check_estimates("m", [{"frame_id": "q0"}], IDS)
    with pytest.raises(ScrbenchError, match="localize returned NoneType"):
        check_estimates("m", None, IDS)
    with pytest.raises(ScrbenchError, match=r"^method 'm': 0 estimates for 1 queries"):
        check_estimates("m", [], ["q0"])


# -- item 6: the regression gate cannot pass by comparing nothing -------------------------------------------


def _gate_files(tmp_path):
    """A baseline of suite ``gt`` (ace, egfs on room and street) written from a stored error set, its store,
    and the suite file; the same store checked against it passes."""
    import json

    from test_baseline import SUITE, _fill

    from scrbench.benchmark.results.baseline import baseline_document, write_baseline
    from scrbench.benchmark.results.store import ResultStore

    store = _fill(tmp_path / "base.sqlite", seeds=(0, 1))
    suite = tmp_path / "gt.toml"
    suite.write_text('name = "gt"\nmethods = ["ace", "egfs"]\nscenes = ["room", "street"]\nseeds = 2\n')
    with ResultStore(store) as db:
        doc = baseline_document(db, dataclasses.replace(SUITE, seeds=(0, 1)), reason="first")
    path = write_baseline(doc, tmp_path / "gt.json")
    return store, suite, path, json.loads(path.read_text())


def _check(store, suite, path, capsys) -> tuple[int, str]:
    from scrbench.benchmark.cli import main

    code = main(["baseline", "check", "--store", str(store), "--suite", str(suite), "--file", str(path)])
    return code, capsys.readouterr().err


def _rewrite(path, doc, **change):
    from scrbench.benchmark.results.baseline import write_baseline

    write_baseline({**doc, **change}, path)


def test_the_gate_passes_its_own_store(tmp_path, capsys):
    store, suite, path, _ = _gate_files(tmp_path)
    code, err = _check(store, suite, path, capsys)
    assert code == 0 and "gate passed" in err and "note: the baseline was computed" not in err, err


def test_a_baseline_of_other_methods_or_with_no_runs_is_refused(tmp_path, capsys):
    store, suite, path, doc = _gate_files(tmp_path)
    for run in doc["runs"]:
        run["method"] = "other"
    _rewrite(path, doc)
    code, err = _check(store, suite, path, capsys)
    assert code == 2 and "holds no runs of method(s) ace, egfs of suite 'gt' (only of other)" in err, err
    assert len(err.strip().splitlines()) == 1
    _rewrite(path, doc, runs=[])
    code, err = _check(store, suite, path, capsys)  # a traceback before
    assert code == 2 and err.startswith("error: ") and "it holds no runs" in err and "Traceback" not in err, err


def test_a_baseline_missing_a_scene_fails_the_gate(tmp_path, capsys):
    """The new side's runs of a scene the baseline lacks were 'added' rows: nothing failed, the gate passed."""
    store, suite, path, doc = _gate_files(tmp_path)
    _rewrite(path, doc, runs=[r for r in doc["runs"] if r["scene"] == "room"])
    code, err = _check(store, suite, path, capsys)
    assert code == 1 and "gate FAILED: compared 2 of the suite's 4 (method, scene) pairs" in err, err


def test_negative_errors_in_a_baseline_are_refused(tmp_path, capsys):
    from scrbench.benchmark.results.baseline import read_baseline
    from scrbench.errors import DataError

    store, suite, path, doc = _gate_files(tmp_path)
    doc["runs"][1]["queries"]["t_err_m"][3] = -0.5
    _rewrite(path, doc)
    with pytest.raises(DataError, match=r"run 2 \(ace @ room, seed 1\) has t_err_m -0.5; errors are >= 0"):
        read_baseline(path)
    code, err = _check(store, suite, path, capsys)
    assert code == 2 and "t_err_m -0.5" in err


def test_a_baseline_of_another_version_is_compared_and_said_so(tmp_path, capsys):
    store, suite, path, doc = _gate_files(tmp_path)
    for run in doc["runs"]:
        run["harness"]["version"] = "0.0.1"
    _rewrite(path, doc)
    code, err = _check(store, suite, path, capsys)
    assert code == 0 and "note: the baseline was computed by scrbench 0.0.1, this is " in err, err


# -- item 5: names never collide ------------------------------------------------------------------------------


def test_derived_names_never_collide():
    from scrbench.names import file_name, path_component

    names = ["Kings College", "Kings_College", "kings_college", "Chess", "chess", "CHESS", "x", "x-0b1c2d3e",
             path_component("Kings College"), "../x", "/x", "a" * 100, "a" * 99 + "b", "é", "e\u0301"]
    components = [path_component(n) for n in names]
    assert len({c.casefold() for c in components}) == len(names), components  # a case-insensitive disk too
    assert path_component("synthetic_indoor") == "synthetic_indoor" and path_component("ci") == "ci"
    assert re.fullmatch(r"Kings_College-[0-9a-f]{8}", path_component("Kings College"))
    assert path_component("x-0b1c2d3e") != "x-0b1c2d3e"  # looks hashed: hashed itself
    # several names: a separator no component holds, so (a-b, c) and (a, b-c) stay apart
    assert file_name("a-b", "c") != file_name("a", "b-c") and file_name("a_b", "c") != file_name("a", "b_c")
    long = [file_name("m" * 100, s, prefix="trajectory_", suffix="_seed2147483647.png") for s in ("s" * 100, "t" * 100)]
    assert len(set(long)) == 2 and all(len(n.encode()) + len(".tmp4194304.") <= 255 for n in long), long


def _named_scene(root, folder: str, name: str):
    from scrbench.datasets.ace_layout import read_scene_metadata, write_scene_metadata
    from scrbench.datasets.synthetic import SyntheticConfig, generate_scene

    path = root / folder
    generate_scene("indoor", path, seed=len(folder), config=SyntheticConfig(width=64, height=48, n_mapping=8,
                                                                              n_query=4), progress=False)
    write_scene_metadata(path, {**read_scene_metadata(path), "name": name})
    return path


def _run_and_report(tmp_path, scenes, methods, capsys):
    import json

    from helpers.toy import registered_toys

    from scrbench.benchmark.cli import main

    suite = tmp_path / "names.toml"
    suite.write_text(f'name = "names"\nmethods = {json.dumps(list(methods))}\n'
                     f'scenes = {json.dumps([str(s) for s in scenes])}\nprofile = "cpu"\n')
    store = tmp_path / "s.sqlite"
    with registered_toys(*methods):
        code = main(["run", "--suite", str(suite), "--store", str(store), "--json"])
        err = capsys.readouterr().err
        assert code == 0, err
        assert main(["report", "--store", str(store), "--html", str(tmp_path / "site")]) == 0, capsys.readouterr()
        capsys.readouterr()
        assert main(["run", "--suite", str(suite), "--store", str(store)]) == 0  # the store stays usable
    capsys.readouterr()
    return tmp_path / "site"


def _links(page):
    from html.parser import HTMLParser

    found = []

    class Links(HTMLParser):
        def handle_starttag(self, tag, attrs):
            found.extend(v for k, v in attrs if k in ("href", "src") and v and not re.match(r"^[a-z]+:", v))

    Links().feed(page.read_text())
    return [link.split("#")[0] for link in found if link.split("#")[0]]


def test_scenes_named_alike_get_a_page_and_a_plot_each(tmp_path, capsys):
    """``Kings College`` and ``Kings_College`` shared one page (the later overwrote the earlier)."""
    scenes = [_named_scene(tmp_path / "data", "a", "Kings College"), _named_scene(tmp_path / "data", "b",
                                                                                   "Kings_College")]
    site = _run_and_report(tmp_path, scenes, ["nearest-names"], capsys)
    pages = sorted(p.name for p in site.glob("scene-*.html"))
    assert len(pages) == 2, pages
    assert {"Kings College", "Kings_College"} == {
        next(s for s in ("Kings College", "Kings_College") if f"Scene {s}<" in (site / p).read_text()) for p in pages}
    index = site / "index.html"
    assert {link for link in _links(index) if link.startswith("scene-")} == set(pages)
    figures = {src for p in pages for src in _links(site / p) if src.startswith("figures/cumulative")}
    assert len(figures) == 2 and all((site / f).is_file() for f in figures)


def test_names_at_the_length_limit_run_and_report(tmp_path, capsys):
    """A 100-character scene and method name made the report fail with "file name too long", and every
    later `run` on that store exit 2."""
    scene = _named_scene(tmp_path / "data", "long", "Scene " + "s" * 94)
    site = _run_and_report(tmp_path, [scene], ["m" * 100], capsys)
    files = [p for p in site.rglob("*") if p.is_file()]
    assert all(len(p.name.encode()) <= 255 for p in files)
    for page in site.glob("*.html"):
        for link in _links(page):
            assert (site / link).is_file(), (page.name, link)
    assert len(list(site.glob("scene-*.html"))) == 1 and list(site.glob("run-*.html"))


# -- item 8: the report says nothing it need not -------------------------------------------------------------


def test_hide_paths_keeps_urls_relative_links_and_words():
    from scrbench.benchmark.presentation.report.privacy import hide_paths

    assert hide_paths("from <code>/home/ann/runs/store.sqlite</code>") == "from <code>…/store.sqlite</code>"
    assert hide_paths('File "/usr/lib/python3/site.py", line 3') == 'File "…/site.py", line 3'
    assert hide_paths("under /data/scenes/chess/test/rgb.") == "under …/rgb."
    kept = ('<a href="figures/a/b.svg">', "https://example.org/a/b", "12 km/h", "</td></tr>", "1/2/3", "/x",
            'xmlns="http://www.w3.org/2000/svg"')
    assert [hide_paths(k) for k in kept] == list(kept)


def _report_pages(site) -> str:
    return "\n".join(p.read_text() for p in sorted(site.rglob("*.html")))


def test_the_report_shows_no_absolute_path_or_host_unless_asked(tmp_path, capsys):
    import platform

    from scrbench.benchmark.cli import main
    from scrbench.benchmark.results.store import ResultStore

    scene = _named_scene(tmp_path / "data", "a", "room")
    site = _run_and_report(tmp_path, [scene], ["nearest-private"], capsys)
    store = tmp_path / "s.sqlite"
    poses = tmp_path / "private" / "poses.txt"  # an imported run records the poses file it was scored from
    poses.parent.mkdir()
    with ResultStore(store) as db:
        run = db.runs().iloc[0]
        host = str(run["host"])
        queries = db.queries(int(run["run_id"]))
    lines = []
    for fid, T in zip(queries["frame_id"], queries["gt_c2w"], strict=True):
        from scipy.spatial.transform import Rotation

        q = Rotation.from_matrix(np.linalg.inv(T)[:3, :3]).as_quat()  # world-to-camera, x y z w
        t = np.linalg.inv(T)[:3, 3]
        lines.append(f"{fid} {q[3]} {q[0]} {q[1]} {q[2]} {t[0]} {t[1]} {t[2]}")
    poses.write_text("\n".join(lines) + "\n")
    assert main(["score", "--scene", str(scene), "--poses", str(poses), "--store", str(store), "--method",
                 "elsewhere"]) == 0, capsys.readouterr().err
    assert main(["report", "--store", str(store), "--html", str(site)]) == 0
    capsys.readouterr()
    text = _report_pages(site)
    assert host == platform.node() and f">{host}<" not in text and "host-1" in text
    for private in (str(tmp_path), str(tmp_path.resolve()), str(poses), str(scene)):
        assert private not in text
    assert main(["report", "--store", str(store), "--html", str(site), "--show-paths"]) == 0
    capsys.readouterr()
    shown = _report_pages(site)
    assert str(store) in shown and f">{host}<" in shown


def test_compare_markdown_escapes_bars_and_html_in_names():
    import pandas as pd

    from scrbench.benchmark.results.compare import COLUMNS, Comparison

    row = dict.fromkeys(COLUMNS, None)
    row.update(method="a|b", scene="<img src=x onerror=alert(1)>", figure="median_t_cm", base=1.0, new=1.0,
               verdict="ok", note="", basis="x | y", tolerance="10 %")
    text = Comparison("base|<b>", "new", pd.DataFrame([row], columns=COLUMNS)).to_markdown()
    table_row = next(line for line in text.splitlines() if "median_t_cm" in line)
    assert "<img" not in text and "&lt;img src=x onerror=alert(1)&gt;" in table_row
    assert table_row.count(" | ") == 9 and "a\\|b" in table_row and "x \\| y" in table_row, table_row
    assert "- base: base\\|&lt;b&gt;" in text


# -- item 9: messages that point the right way ---------------------------------------------------------------

POSE = "1 0 0 0 0.5 0.25 2"


def test_a_csv_with_a_utf8_byte_order_mark_reads_like_one_without(tmp_path):
    """Spreadsheet programs start a UTF-8 CSV with a BOM: its header lacked the column "frame" before."""
    from scrbench.benchmark.results.external import read_poses

    path = tmp_path / "poses.csv"
    path.write_bytes(b"\xef\xbb\xbf" + b"frame,qw,qx,qy,qz,tx,ty,tz\nq0,1,0,0,0,0.5,0.25,2\n")
    table, fmt = read_poses(path)
    assert fmt == "csv" and table.names == ["q0"]


def test_a_scene_json_with_a_byte_order_mark_is_read(tmp_path):
    from scrbench.files import read_regular_text

    path = tmp_path / "scene.json"
    path.write_bytes(b'\xef\xbb\xbf{"name": "x"}')
    assert read_regular_text(path) == '{"name": "x"}'


def test_a_space_inside_an_ace_frame_name_is_named(tmp_path):
    from scrbench.benchmark.results.external import read_ace_poses
    from scrbench.errors import DataError

    path = tmp_path / "poses.txt"
    path.write_text(f"q0 {POSE}\nframe 001.png {POSE} 0.1 0.2 300\n")
    with pytest.raises(DataError, match=r"poses.txt:2: frame name 'frame 001.png' holds a space, .* write the poses "
                                        r"as CSV"):
        read_ace_poses(path)


def test_frame_names_in_another_unicode_normalisation_match():
    import unicodedata
    from pathlib import Path
    from types import SimpleNamespace

    from scrbench.datasets.frame_names import FrameIndex

    composed = unicodedata.normalize("NFC", "café_01")
    frames = [SimpleNamespace(id=composed, image=Path(f"rgb/{composed}.png"), source_name=f"seq/{composed}.png")]
    index = FrameIndex(frames)
    decomposed = unicodedata.normalize("NFD", composed)
    assert decomposed != composed
    for name in (decomposed, f"{decomposed}.png", f"seq/{decomposed}.png", composed):
        assert index.lookup(name) == frames, name
    nfd_frames = [SimpleNamespace(id=decomposed, image=Path(f"rgb/{decomposed}.png"), source_name=None)]
    assert FrameIndex(nfd_frames).lookup(composed) == nfd_frames


@pytest.fixture
def loop(tmp_path):
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    return tmp_path / "a"


@pytest.mark.parametrize("command", [["check", "{loop}"], ["runs", "--store", "{loop}"],
                                     ["history", "--store", "{loop}"], ["run", "--suite", "{loop}"]])
def test_a_symbolic_link_loop_is_named_as_such(command, loop, capsys):
    """It was "not found" (or "unknown suite") before, though the name is right there in the folder."""
    from scrbench.benchmark.cli import main

    assert main([part.format(loop=loop) for part in command]) == 2
    err = capsys.readouterr().err
    assert err == f"error: {loop}: is a symbolic link loop\n", err


def test_a_poses_file_that_is_a_link_loop_is_named_as_such(loop):
    from scrbench.benchmark.results.external import read_ace_poses
    from scrbench.errors import DataError

    with pytest.raises(DataError, match="is a symbolic link loop"):
        read_ace_poses(loop)


def test_history_on_an_empty_file_writes_nothing_into_it(tmp_path, capsys):
    from scrbench.benchmark.cli import main

    empty = tmp_path / "notes.sqlite"
    empty.touch()
    for command in (["history"], ["runs"], ["report", "--html", str(tmp_path / "site")]):
        assert main([*command, "--store", str(empty)]) == 2
        assert "empty file, not a results database" in capsys.readouterr().err
        assert empty.stat().st_size == 0 and not list(tmp_path.glob("notes.sqlite-*"))


def test_an_export_into_a_read_only_folder_names_the_target(tmp_path, monkeypatch, capsys):
    """Root ignores chmod, so the refusal is simulated where the file is opened (as EROFS would come)."""
    import builtins
    import errno

    from helpers.store import make_results, make_run

    import scrbench.files
    from scrbench.benchmark.cli import main
    from scrbench.benchmark.results.store import ResultStore

    store = tmp_path / "s.sqlite"
    with ResultStore(store) as db:
        results = make_results()
        db.record(make_run(), results, results.summary())

    def read_only(path, *args, **kwargs):
        if "w" in (args[0] if args else kwargs.get("mode", "r")):
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return builtins.open(path, *args, **kwargs)

    monkeypatch.setattr(scrbench.files, "open", read_only, raising=False)
    target = tmp_path / "ro" / "queries.csv"
    assert main(["export", str(target), "--store", str(store)]) == 2
    err = capsys.readouterr().err
    assert err == f"error: {target}: cannot write file (read-only file system)\n", err
    assert not list((tmp_path / "ro").iterdir())


class _NegativeSeconds:
    """A plugin whose localize reports -1 s for its second query."""

    @staticmethod
    def create(profile, device=None):
        from helpers.toy import NearestConfig, NearestPose

        class Bad(NearestPose):
            def localize(self, model, frames):
                out = super().localize(model, frames)
                out[1].seconds = -1.0
                return out

        return Bad("bad-seconds", NearestConfig())


def test_a_bad_estimate_fails_its_own_job_and_the_suite_goes_on(tmp_path, capsys):
    """Negative seconds were reported as "the results store refused a write", stored nothing and skipped
    the other jobs."""
    import json

    from helpers.toy import registered_toys

    from scrbench.benchmark.cli import main
    from scrbench.benchmark.results.store import ResultStore
    from scrbench.methods import registry

    scene = _named_scene(tmp_path / "data", "a", "room")
    suite = tmp_path / "bad.toml"
    suite.write_text(f'name = "bad"\nmethods = ["bad-seconds", "nearest-good"]\nscenes = ["{scene}"]\n'
                     'profile = "cpu"\n')
    with registered_toys("nearest-good"):
        registry.register_method("bad-seconds", _NegativeSeconds.create, origin="test:bad")
        code = main(["run", "--suite", str(suite), "--store", str(tmp_path / "s.sqlite"), "--no-report", "--json",
                     "--executor", "inprocess"])
    rows = {r["method"]: r for r in json.loads(capsys.readouterr().out)}
    assert code == 1 and rows["nearest-good"]["status"] == "done", rows
    assert rows["bad-seconds"]["status"] == "failed"
    assert "method 'bad-seconds': estimate for frame " in rows["bad-seconds"]["error"]
    assert "seconds is -1.0; it must be a finite number >= 0" in rows["bad-seconds"]["error"]
    with ResultStore(tmp_path / "s.sqlite") as db:
        assert sorted(db.runs()["status"]) == ["done", "failed"]
