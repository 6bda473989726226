"""Hostile archives, generated here: links in every shape (chains, links to links, a member named
like an earlier link, links into folders that do not exist yet, absolute and ``..`` targets) on
zip and tar alike; a property test that unpacks random hostile trees and checks that nothing outside
the destination changed; and bounded unpacking (total size, ratio per member, nested zips)."""

from __future__ import annotations

import io
import os
import tarfile
import tempfile
import zipfile
from pathlib import Path

import pytest
from helpers.archives import Entry, file, link, snapshot, write_archive
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from scrbench.datasets.download.archives import (
    UnpackBudget,
    UnpackLimitError,
    UnpackLimits,
    _Meter,
    check_archive,
    parse_size,
    unpack_archive,
)
from scrbench.errors import DataError

FORMATS = ["zip", "tar"]


@pytest.fixture
def sandbox(tmp_path):
    """(parent, destination): the parent holds a victim file and folder beside the destination."""
    parent = tmp_path / "parent"
    (parent / "outside").mkdir(parents=True)
    (parent / "outside" / "victim.txt").write_text("keep me")
    return parent, parent / "dest"


def _unpack_refused(archive: Path, parent: Path, dest: Path, match: str = "unsafe archive member") -> str:
    before = snapshot(parent.parent)
    with pytest.raises(DataError, match=match) as info:
        unpack_archive(archive, dest)
    assert snapshot(parent.parent, skip=archive) == {k: v for k, v in before.items()
                                                     if not k.startswith(str(archive.relative_to(parent.parent)))}
    assert not dest.exists()
    assert "\n" not in str(info.value)
    return str(info.value)


# --------------------------------------------------------------------------------------------- links


def _shapes(outside: str) -> dict[str, list[Entry]]:
    """Link archives that each look harmless one member at a time, or not at all."""
    return {
        # The hole of issue 21: l1 points into a folder that does not exist yet; d is then made a link
        # that, through l3, points two levels up; a regular member named like l1 writes through it.
        "dangling-then-redirected": [link("a/l1", "d/x"), link("a/d", "l3/../.."), link("a/l3", "."),
                                     file("a/l1")],
        "chain-of-dot-dots": [link("a/l3", "."), link("a/l2", "l3/.."), link("a/l1", "l2/.."),
                              file("a/l1/evil.txt")],
        "link-to-link": [link("a/l2", "../../outside"), link("a/l1", "l2"), file("a/l1/evil.txt")],
        "member-named-like-earlier-link": [link("a/x", "../../outside/victim.txt"), file("a/x", b"overwritten")],
        "absolute-target": [link("a/l", outside), file("a/l/evil.txt")],
        "dot-dot-target": [link("a/l", "../../outside"), file("a/l/evil.txt")],
        "link-inside-then-through": [Entry("dir", "a/b"), link("a/l", "b"), file("a/l/f.txt")],
        "hard-link-outside": [Entry("hardlink", "a/h", "../outside/victim.txt")],
        "hard-link-inside": [file("a/f.txt", b"data"), Entry("hardlink", "a/h", "a/f.txt")],
    }


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("shape", list(_shapes("/x")))
def test_links_of_every_shape_are_refused(sandbox, fmt, shape):
    parent, dest = sandbox
    entries = _shapes(str(parent / "outside"))[shape]
    archive = write_archive(parent.parent / "archives" / f"evil.{fmt}", entries, fmt)
    message = _unpack_refused(archive, parent, dest)
    first_link = next(e for e in entries if e.kind in ("symlink", "hardlink"))
    assert repr(first_link.name) in message and "links are never unpacked" in message
    assert (parent / "outside" / "victim.txt").read_text() == "keep me"
    assert not (parent / "x").exists() and not (parent / "evil.txt").exists()


def test_issue_21_zip_writes_nothing_outside(sandbox):
    """The exact archive of the report: on the old code it wrote ``<parent>/x`` and reported success."""
    parent, dest = sandbox
    entries = _shapes("/x")["dangling-then-redirected"]
    archive = write_archive(parent.parent / "archives" / "evil.zip", entries, "zip")
    before = snapshot(parent)
    with pytest.raises(DataError):
        unpack_archive(archive, dest)
    assert snapshot(parent) == before and not (parent / "x").exists()


@pytest.mark.parametrize("fmt", FORMATS)
def test_links_already_in_the_destination_are_never_followed(sandbox, fmt):
    """Unpacking into a folder that already holds a link (as nested zips unpack next to themselves):
    a member whose path goes through it, or is named like it, stops the unpack and writes nothing."""
    parent, dest = sandbox
    dest.mkdir()
    os.symlink(parent / "outside", dest / "seq")
    os.symlink(parent / "outside" / "victim.txt", dest / "file.txt")
    before = snapshot(parent)
    for i, entries in enumerate(([file("seq/evil.txt")], [file("file.txt", b"overwritten")],
                                 [Entry("dir", "seq/sub")])):
        archive = write_archive(parent.parent / "archives" / f"a{i}.{fmt}", entries, fmt)
        with pytest.raises(DataError, match=r"through a link|listed twice") as info:
            unpack_archive(archive, dest)
        assert entries[0].name in str(info.value)
    assert snapshot(parent) == before


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("name", ["../evil.txt", "a/../../evil.txt", "/abs/evil.txt", "a\\..\\..\\evil.txt",
                                  "C:\\evil.txt"])
def test_escaping_names_are_refused(sandbox, fmt, name):
    parent, dest = sandbox
    archive = write_archive(parent.parent / "archives" / f"evil.{fmt}", [file("ok.txt"), file(name)], fmt)
    _unpack_refused(archive, parent, dest)


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("name", ["", ".", "./", "a/../"])
def test_empty_and_dot_names_are_refused(sandbox, fmt, name):
    """An empty zip member name made ``ZipInfo.is_dir`` raise IndexError: found by the property test."""
    parent, dest = sandbox
    archive = write_archive(parent.parent / "archives" / f"evil.{fmt}", [file(name)], fmt)
    _unpack_refused(archive, parent, dest)


def test_special_files_are_refused(sandbox):
    parent, dest = sandbox
    path = parent.parent / "archives" / "fifo.tar"
    path.parent.mkdir(parents=True)
    with tarfile.open(path, "w") as tf:
        info = tarfile.TarInfo("a/fifo")
        info.type = tarfile.FIFOTYPE
        tf.addfile(info)
    assert "special file" in _unpack_refused(path, parent, dest)


@pytest.mark.parametrize("fmt", FORMATS)
def test_duplicate_member_is_refused_not_overwritten(sandbox, fmt):
    parent, dest = sandbox
    archive = write_archive(parent.parent / "archives" / f"dup.{fmt}", [file("a/f.txt", b"1"), file("a/f.txt", b"2")],
                            fmt)
    with pytest.raises(DataError, match=r"'a/f\.txt' is listed twice"):
        unpack_archive(archive, dest)
    assert not dest.exists()


@pytest.mark.parametrize("fmt", FORMATS)
def test_ordinary_tree_round_trips(tmp_path, fmt):
    entries = [Entry("dir", "scene/train"), file("scene/train/a.txt", b"A" * 3000), file("scene/b.bin", os.urandom(99)),
               file("./scene/test/c.txt", b""), file("scene//d.txt", b"d")]
    archive = write_archive(tmp_path / f"ok.{fmt}", entries, fmt)
    assert check_archive(archive) == fmt
    unpack_archive(archive, tmp_path / "out")
    out = tmp_path / "out" / "scene"
    assert (out / "train" / "a.txt").read_bytes() == b"A" * 3000
    assert (out / "b.bin").read_bytes() == entries[2].data
    assert (out / "test" / "c.txt").read_bytes() == b"" and (out / "d.txt").read_bytes() == b"d"


# --------------------------------------------------------------------------------------------- property

_PARTS = st.sampled_from(["a", "b", "l1", "l2", "..", ".", "", "victim.txt", "outside"])
_NAMES = st.lists(_PARTS, min_size=1, max_size=4).map("/".join)


@st.composite
def hostile_trees(draw) -> tuple[str, list[tuple[str, str, str, bytes]]]:
    fmt = draw(st.sampled_from(FORMATS))
    n = draw(st.integers(1, 8))
    entries = []
    for _ in range(n):
        kind = draw(st.sampled_from(["file", "file", "dir", "symlink", "hardlink"]))
        prefix = draw(st.sampled_from(["", "", "", "/", "OUTSIDE/", "../"]))
        target = draw(st.one_of(_NAMES, st.just("OUTSIDE"), st.just("../outside/victim.txt"),
                                _NAMES.map(lambda s: "OUTSIDE/" + s)))
        entries.append((kind, prefix + draw(_NAMES), target, draw(st.binary(max_size=64))))
    return fmt, entries


_ISSUE_21 = [("symlink", "a/l1", "d/x", b""), ("symlink", "a/d", "l3/../..", b""), ("symlink", "a/l3", ".", b""),
             ("file", "a/l1", "", b"gotcha")]


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tree=hostile_trees())
@example(tree=("zip", _ISSUE_21))  # the report's archive, which the old code unpacked outside
@example(tree=("tar", _ISSUE_21))
def test_random_hostile_trees_change_nothing_outside(tree):
    fmt, raw = tree
    with tempfile.TemporaryDirectory() as tmp:
        parent = Path(tmp) / "parent"
        (parent / "outside").mkdir(parents=True)
        (parent / "outside" / "victim.txt").write_text("keep me")
        outside = str(parent / "outside")
        entries = [Entry(kind, name.replace("OUTSIDE", outside), target.replace("OUTSIDE", outside), data)
                   for kind, name, target, data in raw]
        archive = write_archive(Path(tmp) / f"a.{fmt}", entries, fmt)
        dest = parent / "dest"
        before = snapshot(parent)
        try:
            unpack_archive(archive, dest)
        except DataError:
            assert not dest.exists()
        else:
            # whatever unpacked is plain files and folders inside the destination
            for path, value in snapshot(dest).items():
                assert value[0] in ("file", "dir"), path
                assert os.path.realpath(dest / path).startswith(os.path.realpath(dest) + os.sep)
        assert snapshot(parent, skip=dest) == before


# --------------------------------------------------------------------------------------------- bounds


def _bomb(path: Path, fmt: str, size: int, name: str = "scene/zeros.bin") -> Path:
    return write_archive(path, [file("scene/ok.txt", b"ok"), file(name, bytes(size))], fmt)


@pytest.mark.parametrize("fmt", FORMATS)
def test_member_that_inflates_too_much_is_refused_by_name(tmp_path, fmt):
    archive = _bomb(tmp_path / f"bomb.{fmt}", fmt, 8 << 20)
    assert archive.stat().st_size < 100_000
    limits = UnpackLimits(max_ratio=100, ratio_floor=1 << 20)
    for call in (lambda: check_archive(archive, limits=limits),
                 lambda: unpack_archive(archive, tmp_path / "out", budget=UnpackBudget(limits))):
        with pytest.raises(UnpackLimitError, match=r"member 'scene/zeros\.bin' (inflates more than|would take the "
                                                   r"archive past) 100 times.*--max-ratio") as info:
            call()
        assert "\n" not in str(info.value)
    assert not (tmp_path / "out").exists()
    unpack_archive(archive, tmp_path / "raised", budget=UnpackBudget(UnpackLimits(max_ratio=1e6)))
    assert (tmp_path / "raised" / "scene" / "zeros.bin").stat().st_size == 8 << 20


@pytest.mark.parametrize("fmt", FORMATS)
def test_many_small_members_cannot_add_up_to_a_bomb(tmp_path, fmt):
    """Each member stays under the ratio floor; together they inflate 1000-fold: the archive's own
    ratio stops them."""
    entries = [file(f"scene/{i}.bin", bytes(200_000)) for i in range(40)]
    archive = write_archive(tmp_path / f"many.{fmt}", entries, fmt)
    limits = UnpackLimits(max_ratio=50, ratio_floor=1 << 20)
    with pytest.raises(UnpackLimitError, match=r"member 'scene/\d+\.bin' would take the archive past 50 times"):
        unpack_archive(archive, tmp_path / "out", budget=UnpackBudget(limits))
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("fmt", FORMATS)
def test_total_size_cap_names_the_member_that_would_pass_it(tmp_path, fmt):
    entries = [file(f"scene/{i}.bin", os.urandom(300_000)) for i in range(4)]
    archive = write_archive(tmp_path / f"big.{fmt}", entries, fmt)
    limits = UnpackLimits(max_bytes=1_000_000)
    with pytest.raises(UnpackLimitError, match=r"member 'scene/3.bin' would take the unpacked size past "
                                               r"977 KiB \(--max-unpacked raises it\)"):
        unpack_archive(archive, tmp_path / "out", budget=UnpackBudget(limits))
    assert not (tmp_path / "out").exists()
    unpack_archive(archive, tmp_path / "ok", budget=UnpackBudget(UnpackLimits(max_bytes=1_200_000)))


def test_bytes_are_counted_as_written_and_the_passing_chunk_is_never_written(tmp_path):
    """The meter counts what the reader yields, not what a header claims, and refuses the chunk that
    would pass the cap before the sink sees it."""
    written = bytearray()
    meter = _Meter(tmp_path / "a.zip", UnpackBudget(UnpackLimits(max_bytes=(5 << 20) + 7)), commit=True)
    meter.stream(io.BytesIO(b"x" * (2 << 20)), "first", lambda: 1 << 30, written.extend)
    with pytest.raises(UnpackLimitError, match="member 'second' would take"):
        meter.stream(io.BytesIO(b"y" * (4 << 20)), "second", lambda: 1 << 30, written.extend)
    assert meter.budget.used == len(written) == 5 << 20  # 2 MiB + three 1 MiB chunks; the fourth would pass


def test_nested_zips_share_one_budget(tmp_path):
    """7-Scenes: a sequence zip inside the scene's zip is unpacked under the same cap."""
    inner = write_archive(tmp_path / "seq-01.zip", [file("seq-01/frame.bin", os.urandom(600_000))], "zip")
    outer = write_archive(tmp_path / "chess.zip", [file("chess/big.bin", os.urandom(600_000)),
                                                   file("chess/seq-01.zip", inner.read_bytes())], "zip")
    budget = UnpackBudget(UnpackLimits(max_bytes=1_500_000))
    unpack_archive(outer, tmp_path / "out", budget=budget)
    nested = tmp_path / "out" / "chess" / "seq-01.zip"
    with pytest.raises(UnpackLimitError, match=r"seq-01/frame\.bin"):
        unpack_archive(nested, nested.parent, budget=budget)
    budget.release(nested.stat().st_size)  # what the pipeline does once a nested zip is unpacked and removed
    unpack_archive(nested, nested.parent, budget=budget)


def test_encrypted_or_unknown_compression_is_one_line(tmp_path):
    path = write_archive(tmp_path / "enc.zip", [file("a.txt", b"secret")], "zip")
    data = bytearray(path.read_bytes())
    data[6] |= 0x1  # the local header's "encrypted" flag
    cd = data.rfind(b"PK\x01\x02")
    data[cd + 8] |= 0x1  # and the central directory's
    path.write_bytes(bytes(data))
    with pytest.raises(DataError, match="corrupt zip archive"):
        check_archive(path)


@pytest.mark.parametrize(("text", "value"), [("64G", 64 << 30), ("500M", 500 << 20), ("2TiB", 2 << 40),
                                             ("1000", 1000), ("1.5 GiB", int(1.5 * (1 << 30)))])
def test_parse_size(text, value):
    assert parse_size(text) == value


@pytest.mark.parametrize("text", ["", "0", "-1G", "ten", "5X"])
def test_parse_size_refuses(text):
    with pytest.raises(ValueError, match="positive size"):
        parse_size(text)


def test_zip_without_unix_modes_unpacks(tmp_path):
    """Zips written on Windows (7-Scenes') carry no Unix mode: their members are plain files."""
    path = tmp_path / "win.zip"
    with zipfile.ZipFile(path, "w") as zf:
        info = zipfile.ZipInfo("chess/seq-01/frame-000000.pose.txt")
        info.create_system = 0
        info.external_attr = 0x20  # FILE_ATTRIBUTE_ARCHIVE
        zf.writestr(info, "1 0 0 0\n")
    unpack_archive(path, tmp_path / "out")
    assert (tmp_path / "out" / "chess" / "seq-01" / "frame-000000.pose.txt").read_text() == "1 0 0 0\n"
