"""Paths named in a dataset's own text files stay inside the raw scene (``datasets/listed.py``): a
split line, an nvm camera, a sequence name or a COLMAP image that points outside — by ``..``, an
absolute name or a link — is refused with one line naming the text file and line, and nothing
outside is read into a prepared scene."""

from __future__ import annotations

import os
import shutil

import pytest
from helpers.raw import write_7scenes_raw, write_cambridge_raw, write_colmap_model, write_indoor6_raw, zip_tree

from scrbench.benchmark.cli import main
from scrbench.datasets.cambridge import prepare_cambridge
from scrbench.datasets.colmap import ColmapSplit, read_colmap_scene
from scrbench.datasets.indoor6 import prepare_indoor6
from scrbench.datasets.listed import listed_path
from scrbench.datasets.sevenscenes import prepare_7scenes
from scrbench.errors import DataError


@pytest.mark.parametrize(("name", "expected"), [("seq1/f.png", "seq1/f.png"), ("./seq1//f.png", "seq1/f.png"),
                                                ("seq1/../seq2/f.png", "seq2/f.png"), ("seq1\\f.png", "seq1/f.png")])
def test_names_inside_are_folded(tmp_path, name, expected):
    assert listed_path(tmp_path, name, "list.txt:1") == tmp_path / expected


@pytest.mark.parametrize(("name", "why"), [("../x.png", "leaves the scene folder"), ("a/../../x", "leaves"),
                                           ("..", "leaves"), ("/etc/passwd", "absolute"), ("C:\\x.png", "absolute"),
                                           ("\\\\host\\x", "absolute"), ("a\x00b", "NUL")])
def test_names_outside_are_refused_with_file_and_line(tmp_path, name, why):
    with pytest.raises(DataError, match=why) as info:
        listed_path(tmp_path, name, "list.txt:7")
    assert str(info.value).startswith("list.txt:7: ") and "\n" not in str(info.value)


def test_a_link_out_is_refused(tmp_path):
    (tmp_path / "outside").mkdir()
    (tmp_path / "scene").mkdir()
    os.symlink(tmp_path / "outside", tmp_path / "scene" / "seq1")
    with pytest.raises(DataError, match=r"resolves outside the scene folder .* \(through a link\)"):
        listed_path(tmp_path / "scene", "seq1/f.png", "list.txt:4")
    os.symlink("seq2", tmp_path / "scene" / "alias")  # a link that stays inside is fine
    assert listed_path(tmp_path / "scene", "alias/f.png", "x") == tmp_path / "scene" / "alias" / "f.png"


def _point_cambridge_line_at(raw, target: str) -> str:
    """Rewrite the first kept test frame's split line (and its nvm camera) to name ``target``."""
    entry = raw.kept("test")[0]
    for name, old, new in (("dataset_test.txt", entry.image, target),
                           ("reconstruction.nvm", entry.image.replace(".png", ".jpg"), target.replace(".png", ".jpg"))):
        path = raw.root / name
        path.write_text(path.read_text().replace(old, new))
    lines = (raw.root / "dataset_test.txt").read_text().splitlines()
    return f"dataset_test.txt:{next(i for i, line in enumerate(lines, 1) if line.startswith(target))}"


def test_cambridge_line_leaving_the_scene_is_refused(tmp_path):
    """Issue 21: such a line copied the outside file into the prepared scene as a hidden frame. The
    nvm, read first, names it too (a frame absent from it is dropped unread)."""
    raw = write_cambridge_raw(tmp_path / "src" / "ShopFacade")
    shutil.copy(raw.root / raw.kept("test")[0].image, tmp_path / "secret.png")
    _point_cambridge_line_at(raw, "../../secret.png")
    with pytest.raises(DataError, match=r"reconstruction\.nvm:\d+: path '\.\./\.\./secret\.jpg' leaves the scene"):
        prepare_cambridge(raw.root, tmp_path / "out", height=108, progress=False)
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").rglob(".*"))


def test_cambridge_image_linked_outside_is_refused_naming_the_split_line(tmp_path):
    """The nvm names ``.jpg`` files that need not exist; the split line names the image read."""
    raw = write_cambridge_raw(tmp_path / "src" / "ShopFacade")
    image = raw.root / raw.kept("test")[0].image
    shutil.move(image, tmp_path / "secret.png")
    os.symlink(tmp_path / "secret.png", image)
    line = next(i for i, text in enumerate((raw.root / "dataset_test.txt").read_text().splitlines(), 1)
                if text.startswith(raw.kept("test")[0].image))
    with pytest.raises(DataError, match=rf"dataset_test\.txt:{line}: path 'seq2/.*' resolves outside .*through a link"):
        prepare_cambridge(raw.root, tmp_path / "out", height=108, progress=False)


def test_cambridge_folder_linked_outside_is_refused(tmp_path):
    raw = write_cambridge_raw(tmp_path / "src" / "ShopFacade")
    shutil.move(raw.root / "seq2", tmp_path / "elsewhere")
    os.symlink(tmp_path / "elsewhere", raw.root / "seq2")
    with pytest.raises(DataError, match=r"reconstruction\.nvm:\d+: path 'seq2/.*' resolves outside"):
        prepare_cambridge(raw.root, tmp_path / "out", height=108, progress=False)


def test_absolute_nvm_camera_is_refused(tmp_path):
    raw = write_cambridge_raw(tmp_path / "src" / "ShopFacade")
    nvm = raw.root / "reconstruction.nvm"
    nvm.write_text(nvm.read_text().replace("seq1/", "/etc/", 1))
    with pytest.raises(DataError, match=r"reconstruction\.nvm:4: path '/etc/.*' is absolute"):
        prepare_cambridge(raw.root, tmp_path / "out", height=108, progress=False)


def test_download_of_an_archive_whose_list_leaves_it_is_refused(tmp_path, capsys):
    """The issue's case end to end: the archive's split file names a file beside the data root."""
    raw = write_cambridge_raw(tmp_path / "src" / "ShopFacade")
    shutil.copy(raw.root / raw.kept("test")[0].image, tmp_path / "secret.png")
    # <data>/.scrbench-work/cambridge/<unpack folder>/ShopFacade -> five levels up is tmp_path
    _point_cambridge_line_at(raw, "../../../../../secret.png")
    archive = zip_tree(raw.root, tmp_path / "zips" / "ShopFacade.zip")
    root = tmp_path / "data"
    assert main(["download", "cambridge", "--scenes", "ShopFacade", "--archive", str(archive), "--data-root",
                 str(root), "--quiet", "--height", "108"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error: ")]
    assert len(err) == 1 and "reconstruction.nvm:" in err[0] and "leaves the scene folder" in err[0]
    assert not (root / "cambridge" / "ShopFacade").exists()


def test_indoor6_image_linked_outside_is_refused(tmp_path):
    raw = write_indoor6_raw(tmp_path / "src" / "scene1")
    first = raw.root / "images" / f"{raw.splits['test'][0]}.color.jpg"
    shutil.move(first, tmp_path / "outside.jpg")
    os.symlink(tmp_path / "outside.jpg", first)
    with pytest.raises(DataError, match=r"scene1_test\.txt:1: path 'images/image-\d+\.color\.jpg' resolves outside"):
        prepare_indoor6(raw.root, tmp_path / "out", height=72, progress=False)


def test_7scenes_sequence_linked_outside_is_refused(tmp_path):
    raw = write_7scenes_raw(tmp_path / "src" / "chess")
    shutil.move(raw.root / "seq-02", tmp_path / "seq-02")
    os.symlink(tmp_path / "seq-02", raw.root / "seq-02")
    with pytest.raises(DataError, match=r"TestSplit\.txt:1: path 'seq-02' resolves outside"):
        prepare_7scenes(raw.root, tmp_path / "out", progress=False)


def test_colmap_image_name_leaving_the_images_folder_is_refused(tmp_path):
    raw = write_colmap_model(tmp_path / "model", n=4)
    images_txt = raw.model / "images.txt"
    images_txt.write_text(images_txt.read_text().replace("sub/img000.jpg", "../../evil.jpg"))
    shutil.copy(raw.images / "sub" / "img000.jpg", tmp_path / "evil.jpg")
    with pytest.raises(DataError, match=r"\(images\): path '\.\./\.\./evil\.jpg' leaves"):
        read_colmap_scene(raw.model, raw.images, ColmapSplit(test_every=2))
