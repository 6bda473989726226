"""The report never writes through a link nor publishes a file from outside its scene (issue 33 item
3): a link at ``data/``, ``assets/``, ``figures/`` or ``thumbs/`` of a previous site is replaced (a
report re-rendered whole) or refused (a folder rendered in place, a compare page), and nothing
outside the site changes; a stored frame id with ``../`` never becomes a thumbnail."""

from __future__ import annotations

import hashlib
import shutil
import sqlite3

import cv2
import numpy as np
import pytest
from helpers.report import build_report_store

from scrbench.benchmark.cli import main

SITE_FOLDERS = ("data", "assets", "figures", "thumbs")


@pytest.fixture(scope="module")
def small_store(tmp_path_factory):
    root = tmp_path_factory.mktemp("links")
    return build_report_store(root, methods=("ace", "egfs"), scenes=("synthetic-outdoor",), n_queries=4,
                              two_seeds=(), egfs_records=0, failed=False, bench=False)


def _snapshot(folder) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _render(store, out, capsys) -> tuple[int, str]:
    status = main(["report", "--html", "--store", str(store), "--out", str(out)])
    return status, capsys.readouterr().err


@pytest.mark.parametrize("folder", SITE_FOLDERS)
def test_a_link_in_a_previous_site_is_replaced_and_nothing_outside_changes(folder, small_store, tmp_path, capsys):
    out = tmp_path / "out"
    status, err = _render(small_store, out, capsys)
    assert status == 0, err
    site = out / "report"
    assert (site / folder).is_dir(), sorted(p.name for p in site.iterdir())
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(site / folder, elsewhere)  # what a render would write, and prune, there
    (elsewhere / "mine.txt").write_text("not the report's")
    (elsewhere / "stale-0123456789ab.svg").write_text("<svg/>")
    before = _snapshot(elsewhere)
    shutil.rmtree(site / folder)
    (site / folder).symlink_to(elsewhere, target_is_directory=True)
    # a store that changed, so the render writes new files
    raw = sqlite3.connect(small_store)
    with raw:
        raw.execute("UPDATE runs SET finished_at = finished_at + 1")
    raw.close()
    status, err = _render(small_store, out, capsys)
    assert status == 0, err
    assert _snapshot(elsewhere) == before  # nothing written into, or deleted from, what the link pointed at
    assert (site / folder).is_dir() and not (site / folder).is_symlink()


@pytest.mark.parametrize("folder", SITE_FOLDERS)
def test_a_link_in_a_folder_rendered_in_place_is_refused(folder, small_store, tmp_path, capsys):
    site = tmp_path / "out" / "report"
    site.mkdir(parents=True)
    (site / "notes.txt").write_text("a folder of other files: rendered into")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "mine.txt").write_text("keep")
    (site / folder).symlink_to(elsewhere, target_is_directory=True)
    status, err = _render(small_store, tmp_path / "out", capsys)
    assert status == 2 and len(err.strip().splitlines()) == 1 and "outside" in err, err
    assert _snapshot(elsewhere) == {"mine.txt": b"keep"}


def test_compare_html_refuses_an_assets_link(small_store, tmp_path, capsys):
    out = tmp_path / "cmp"
    out.mkdir()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (out / "assets").symlink_to(elsewhere, target_is_directory=True)
    status = main(["compare", str(small_store), str(small_store), "--html", str(out)])
    err = capsys.readouterr().err
    assert status == 2 and "outside" in err, err
    assert list(elsewhere.iterdir()) == []


def test_a_frame_id_with_dotdot_never_publishes_an_image_from_outside_the_scene(small_store, tmp_path, capsys):
    store = tmp_path / "s.sqlite"
    shutil.copyfile(small_store, store)
    scenes = small_store.parent / "scenes"
    secret = np.full((48, 64, 3), 7, np.uint8)
    cv2.putText(secret, "S", (20, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (250, 10, 10), 2)
    (scenes / "secret").mkdir(exist_ok=True)
    cv2.imwrite(str(scenes / "secret" / "s.png"), secret)  # outside the scene, beside it
    digest = hashlib.sha256((scenes / "secret" / "s.png").read_bytes()).hexdigest()[:20]
    raw = sqlite3.connect(store)
    with raw:
        raw.execute("UPDATE queries SET frame_id = '../../../secret/s' WHERE idx = 0")
        raw.execute("UPDATE queries SET frame_id = ? WHERE idx = 1", (str(scenes / "secret" / "s"),))
    raw.close()
    status, err = _render(store, tmp_path / "out", capsys)
    assert status == 0, err
    thumbs = tmp_path / "out" / "report" / "thumbs"
    assert not (thumbs / f"{digest}-w160.jpg").exists()
    assert len(list(thumbs.glob("*.jpg"))) == 2  # the two frames inside the scene still have theirs
