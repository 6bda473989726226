"""``scrbench download`` against a local HTTP server holding small archives in each release's format:
clean downloads, resumes after a dropped connection, wrong sizes and checksums, corrupt and unsafe
archives, skipping what is done, ``--force``; each prepared scene must pass ``check`` and hold the
poses and focal lengths the fixture wrote."""

from __future__ import annotations

import bz2
import dataclasses
import gzip
import hashlib
import io
import json
import lzma
import tarfile
import zipfile
from pathlib import Path
from urllib.parse import urlsplit

import cv2
import numpy as np
import pytest
from helpers.http_server import ArchiveServer
from helpers.raw import (
    tar_tree,
    write_7scenes_raw,
    write_12scenes_raw,
    write_cambridge_raw,
    write_indoor6_raw,
    write_wayspots_scene,
    zip_tree,
)
from scipy.spatial.transform import Rotation

from scrbench.benchmark.cli import main
from scrbench.datasets.ace_layout import read_ace_scene
from scrbench.datasets.check import check_scene
from scrbench.datasets.download import get_dataset
from scrbench.datasets.download.archives import check_archive, end_problem, unpack_archive
from scrbench.datasets.download.http import TransferLimits, download, mirrored
from scrbench.datasets.download.manifest import MANIFEST_NAME
from scrbench.datasets.download.pipeline import DOWNLOADS_DIR
from scrbench.datasets.images import load_depth
from scrbench.defaults import MIRROR_ENV
from scrbench.errors import DataError


def url_path(dataset: str, scene: str) -> str:
    """The path part of a scene's archive URL (what the server must serve under the mirror)."""
    return urlsplit(get_dataset(dataset).archive(scene).url).path


@pytest.fixture
def server():
    with ArchiveServer() as srv:
        yield srv


@pytest.fixture
def cambridge(tmp_path):
    """(raw truth, zip bytes) of a ShopFacade scene packed as the release packs it."""
    raw = write_cambridge_raw(tmp_path / "src" / "ShopFacade")
    path = zip_tree(raw.root, tmp_path / "archives" / "ShopFacade.zip")
    return raw, path.read_bytes()


def _error_lines(err: str) -> str:
    """The error of a failed command (one line); progress and status messages share stderr with it."""
    return "\n".join(line for line in err.splitlines() if line.startswith("error: "))


def run_download(root: Path, *args: str) -> int:
    return main(["download", *args, "--data-root", str(root), "--quiet"])


def assert_cambridge_scene(scene_path: Path, raw, height: int) -> None:
    assert check_scene(scene_path, progress=False).ok
    scene = read_ace_scene(scene_path)
    assert scene.dataset == "cambridge"
    scale = height / raw.size[1]
    for split, frames in (("train", scene.mapping), ("test", scene.queries)):
        kept = raw.kept(split)
        assert [f.id for f in frames] == [e.image.removesuffix(".png").replace("/", "_") for e in kept]
        for frame, entry in zip(frames, kept, strict=True):
            w, x, y, z = entry.quaternion_wxyz
            assert np.allclose(frame.cam_to_world[:3, :3], Rotation.from_quat([x, y, z, w]).as_matrix().T, atol=1e-9)
            assert np.allclose(frame.center, entry.center, atol=1e-9)
            assert frame.K[0, 0] == pytest.approx(entry.focal * scale)


# --------------------------------------------------------------------------------------------- Cambridge


def test_clean_download_ends_with_checked_scene(server, cambridge, tmp_path, capsys):
    raw, data = cambridge
    server.files[url_path("cambridge", "ShopFacade")] = data
    root = tmp_path / "data"
    assert run_download(root, "cambridge", "--scenes", "ShopFacade", "--mirror", server.url) == 0
    out = capsys.readouterr().err
    assert "cambridge/ShopFacade: prepared and checked" in out
    assert "dropped 1 frames: absurd translation" in out
    assert_cambridge_scene(root / "cambridge" / "ShopFacade", raw, height=480)
    meta = read_ace_scene(root / "cambridge" / "ShopFacade").metadata
    assert (meta["source"], meta["archive"]) == (server.url + url_path("cambridge", "ShopFacade").lstrip("/"),
                                                 "cambridge/ShopFacade.zip")
    # the archive and its checksum are kept; the unpacked copy is not
    archive = root / DOWNLOADS_DIR / "cambridge" / "ShopFacade.zip"
    assert archive.read_bytes() == data
    manifest = json.loads((root / MANIFEST_NAME).read_text())
    entry = manifest["archives"]["cambridge/ShopFacade.zip"]
    assert entry == {"sha256": hashlib.sha256(data).hexdigest(), "size": len(data),
                     "source": server.url + url_path("cambridge", "ShopFacade").lstrip("/")}
    assert not any((root / ".scrbench-work").rglob("*.png"))


def test_dropped_connection_resumes_from_byte_reached(server, cambridge, tmp_path, capsys):
    raw, data = cambridge
    path = url_path("cambridge", "ShopFacade")
    server.files[path] = data
    half = len(data) // 2
    server.drop_after = half
    root = tmp_path / "data"
    assert run_download(root, "cambridge", "--scenes", "ShopFacade", "--mirror", server.url, "--height", "108") == 0
    ranges = [r.range for r in server.requests_for(path)]
    assert ranges == [None, f"bytes={half}-"]
    assert f"ShopFacade.zip: {len(data)} bytes (2 connections)" in capsys.readouterr().err
    assert (root / DOWNLOADS_DIR / "cambridge" / "ShopFacade.zip").read_bytes() == data
    assert_cambridge_scene(root / "cambridge" / "ShopFacade", raw, height=108)


def test_partial_file_of_an_earlier_run_resumes(server, tmp_path):
    data = bytes(range(256)) * 4000
    server.files["/f.bin"] = data
    server.drop_after = 300_000
    dest = tmp_path / "f.bin"
    with pytest.raises(DataError, match=r"after 0 retries at byte 300000 of 1024000.*rerun to resume"):
        download(server.url + "f.bin", dest, progress=False, retries=0)
    assert not dest.exists() and (tmp_path / "f.bin.part").stat().st_size == 300_000
    fetched = download(server.url + "f.bin", dest, progress=False)
    assert fetched.resumed_from == 300_000
    assert dest.read_bytes() == data and not (tmp_path / "f.bin.part").exists()
    last = server.requests[-1]
    assert last.range == "bytes=300000-" and last.if_range is not None  # same remote file only


@pytest.mark.parametrize("switch", ["wrong_range", "ignore_range"])
def test_bad_resume_answer_restarts_cleanly(server, tmp_path, switch):
    data = np.random.default_rng(0).integers(0, 256, 500_000, dtype=np.uint8).tobytes()
    server.files["/f.bin"] = data
    server.drop_after = 123_456
    setattr(server, switch, True)
    dest = tmp_path / "f.bin"
    download(server.url + "f.bin", dest, progress=False, backoff=0)
    assert dest.read_bytes() == data
    assert server.requests[1].range == "bytes=123456-"


def test_lying_size_is_one_line_error_and_nothing_prepared(server, cambridge, tmp_path, capsys):
    _, data = cambridge
    server.files[url_path("cambridge", "ShopFacade")] = data
    server.extra_length = 1000
    root = tmp_path / "data"
    assert run_download(root, "cambridge", "--scenes", "ShopFacade", "--mirror", server.url) == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err.splitlines()) == 1
    assert f"server announced {len(data) + 1000} bytes, then {len(data)}" in err
    assert not (root / "cambridge").exists()
    assert not list((root / DOWNLOADS_DIR).rglob("*.part"))


def test_checksum_mismatch_is_refused(server, cambridge, tmp_path, capsys):
    _, data = cambridge
    server.files[url_path("cambridge", "ShopFacade")] = data
    root = tmp_path / "data"
    root.mkdir()
    (root / MANIFEST_NAME).write_text(json.dumps(
        {"version": 1, "archives": {"cambridge/ShopFacade.zip": {"sha256": "0" * 64, "size": len(data)}}}))
    assert run_download(root, "cambridge", "--scenes", "ShopFacade", "--mirror", server.url) == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err.splitlines()) == 1 and "sha256" in err and "differs from the 000000000000..." in err
    assert "the download was deleted" in err
    assert not (root / "cambridge").exists()
    assert not (root / DOWNLOADS_DIR / "cambridge" / "ShopFacade.zip").exists()


def test_size_mismatch_with_manifest_is_refused(server, cambridge, tmp_path, capsys):
    _, data = cambridge
    server.files[url_path("cambridge", "ShopFacade")] = data
    root = tmp_path / "data"
    root.mkdir()
    (root / MANIFEST_NAME).write_text(json.dumps(
        {"version": 1, "archives": {"cambridge/ShopFacade.zip": {"sha256": "0" * 64, "size": len(data) + 1}}}))
    assert run_download(root, "cambridge", "--scenes", "ShopFacade", "--mirror", server.url) == 2
    assert f"differs from the {len(data) + 1} bytes recorded" in capsys.readouterr().err
    assert not (root / "cambridge").exists()


def test_changed_archive_fails_against_recorded_checksum(server, cambridge, tmp_path, capsys):
    _, data = cambridge
    path = url_path("cambridge", "ShopFacade")
    server.files[path] = data
    root = tmp_path / "data"
    assert run_download(root, "cambridge", "--scenes", "ShopFacade", "--mirror", server.url, "--height", "108") == 0
    (root / DOWNLOADS_DIR / "cambridge" / "ShopFacade.zip").unlink()
    other = write_cambridge_raw(tmp_path / "other" / "ShopFacade", seed=9)
    server.files[path] = zip_tree(other.root, tmp_path / "other.zip").read_bytes()
    capsys.readouterr()
    assert run_download(root, "cambridge", "--scenes", "ShopFacade", "--mirror", server.url, "--force") == 2
    assert "recorded for cambridge/ShopFacade.zip" in capsys.readouterr().err
    assert check_scene(root / "cambridge" / "ShopFacade", progress=False).ok  # the old scene is untouched


def test_corrupt_zip_is_refused(server, cambridge, tmp_path, capsys):
    _, data = cambridge
    corrupt = bytearray(data)
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        info = next(i for i in zf.infolist() if i.filename.endswith(".png"))
    at = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra) + info.compress_size // 2
    corrupt[at] ^= 0xFF
    server.files[url_path("cambridge", "ShopFacade")] = bytes(corrupt)
    root = tmp_path / "data"
    assert run_download(root, "cambridge", "--scenes", "ShopFacade", "--mirror", server.url) == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err.splitlines()) == 1 and "corrupt zip archive" in err
    assert not (root / "cambridge").exists()


def test_truncated_download_is_not_an_archive(tmp_path, cambridge):
    _, data = cambridge
    path = tmp_path / "ShopFacade.zip"
    path.write_bytes(data[: len(data) // 3])
    with pytest.raises(DataError, match="not a zip or tar archive"):
        check_archive(path)


# --------------------------------------------------------------------------------------------- unsafe archives


def _zip_with_member(tmp_path: Path, cambridge_raw, name: str) -> Path:
    path = zip_tree(cambridge_raw.root, tmp_path / "archives" / "evil" / "ShopFacade.zip")
    with zipfile.ZipFile(path, "a") as zf:
        zf.writestr(zipfile.ZipInfo(name), b"gotcha")
    return path


def _tar_with(tmp_path: Path, member: tarfile.TarInfo, data: bytes = b"") -> Path:
    path = tmp_path / "archives" / "evil.tar.gz"
    path.parent.mkdir(parents=True, exist_ok=True)
    with tarfile.open(path, "w:gz") as tf:
        ok = tarfile.TarInfo("wayspots_bears/readme.txt")
        ok.size = 2
        tf.addfile(ok, io.BytesIO(b"ok"))
        member.size = len(data)
        tf.addfile(member, io.BytesIO(data))
    return path


def _symlink(name: str, target: str, kind: bytes = tarfile.SYMTYPE) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type = kind
    info.linkname = target
    return info


def _snapshot(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*")}


@pytest.mark.parametrize("member", ["../evil.txt", "ShopFacade/../../evil.txt", "ABSOLUTE"])
def test_zip_member_escaping_is_refused(server, cambridge, tmp_path, capsys, member):
    raw, _ = cambridge
    outside = tmp_path / "outside"
    outside.mkdir()
    name = str(outside / "evil.txt") if member == "ABSOLUTE" else member
    archive = _zip_with_member(tmp_path, raw, name)
    server.files[url_path("cambridge", "ShopFacade")] = archive.read_bytes()
    root = tmp_path / "work" / "data"
    root.parent.mkdir()
    before = _snapshot(tmp_path)
    assert run_download(root, "cambridge", "--scenes", "ShopFacade", "--mirror", server.url) == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err.splitlines()) == 1 and "unsafe archive member" in err and "nothing was unpacked" in err
    written = _snapshot(tmp_path) - before
    assert not any(p.name == "evil.txt" for p in _snapshot(tmp_path))
    assert all(root in p.parents or p == root for p in written)  # nothing outside the data root
    assert not (root / "cambridge").exists() and not any((root / ".scrbench-work").rglob("*.png"))


@pytest.mark.parametrize("member", [
    _symlink("wayspots_bears/link", "../../outside"),
    _symlink("wayspots_bears/link", "/etc/passwd"),
    _symlink("wayspots_bears/hard", "../outside/x", tarfile.LNKTYPE),
    tarfile.TarInfo("/abs/evil.txt"),
    tarfile.TarInfo("../evil.txt"),
])
def test_tar_member_escaping_is_refused(tmp_path, member):
    archive = _tar_with(tmp_path, member, b"gotcha" if member.isfile() else b"")
    target = tmp_path / "unpack" / "here"
    with pytest.raises(DataError, match="unsafe archive member"):
        unpack_archive(archive, target)
    assert not target.exists()
    assert not any(p.name == "evil.txt" for p in tmp_path.rglob("*"))


def test_links_inside_the_folder_are_refused_too(tmp_path):
    """One policy for zip and tar: no release needs a link, so none is unpacked (tests/test_archives.py
    has every shape)."""
    archive = _tar_with(tmp_path, _symlink("wayspots_bears/link", "readme.txt"))
    with pytest.raises(DataError, match=r"'wayspots_bears/link' \(symbolic link to 'readme\.txt'; links are never"):
        unpack_archive(archive, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_zip_symlink_chain_cannot_escape(tmp_path):
    """Links that each look harmless on paper but resolve outside together are refused."""
    path = tmp_path / "chain.zip"
    with zipfile.ZipFile(path, "w") as zf:
        for name, target in (("a/l3", "."), ("a/l2", "l3/.."), ("a/l1", "l2/..")):
            info = zipfile.ZipInfo(name)
            info.external_attr = (0o120777 << 16)
            zf.writestr(info, target)
        zf.writestr("a/l1/evil.txt", b"gotcha")
    with pytest.raises(DataError, match="unsafe archive member"):
        unpack_archive(path, tmp_path / "out")
    assert not any(p.name == "evil.txt" for p in tmp_path.rglob("*"))


def test_zip_bomb_stops_the_download_with_one_line_and_keeps_the_archive(server, cambridge, tmp_path, capsys):
    """A member inflating 1000-fold is refused by name before anything is unpacked; the download is
    kept (it is not damaged), so a rerun with a raised --max-ratio unpacks it without refetching."""
    raw, _ = cambridge
    path = zip_tree(raw.root, tmp_path / "archives" / "bomb" / "ShopFacade.zip")
    with zipfile.ZipFile(path, "a", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("ShopFacade/padding.bin", bytes(8 << 20))
    server.files[url_path("cambridge", "ShopFacade")] = path.read_bytes()
    root = tmp_path / "data"
    args = ("cambridge", "--scenes", "ShopFacade", "--mirror", server.url, "--height", "108")
    assert run_download(root, *args) == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err.splitlines()) == 1
    assert "member 'ShopFacade/padding.bin' inflates more than 100 times" in err and "--max-ratio" in err
    assert not (root / "cambridge").exists() and not list((root / ".scrbench-work").rglob("*.bin"))
    assert (root / DOWNLOADS_DIR / "cambridge" / "ShopFacade.zip").is_file()
    assert run_download(root, *args, "--max-ratio", "5000") == 0
    assert check_scene(root / "cambridge" / "ShopFacade", progress=False).ok
    assert len(server.requests) == 1


def test_max_unpacked_option_caps_the_total(cambridge, tmp_path, capsys):
    archive = tmp_path / "archives" / "ShopFacade.zip"
    root = tmp_path / "data"
    assert run_download(root, "cambridge", "--archive", str(archive), "--scenes", "ShopFacade",
                        "--max-unpacked", "10K") == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err.splitlines()) == 1 and "would take the unpacked size past 10 KiB (--max-unpacked" in err
    assert run_download(root, "cambridge", "--archive", str(archive), "--max-unpacked", "ten") == 2
    assert "expected a positive size such as 64G" in capsys.readouterr().err


def test_7scenes_nested_zip_bomb_is_refused_naming_both_archives(server, tmp_path, capsys):
    raw = write_7scenes_raw(tmp_path / "src" / "chess", zipped=True)
    inner = next(raw.root.glob("*.zip"))
    with zipfile.ZipFile(inner, "a", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(f"{inner.stem}/zeros.bin", bytes(4 << 20))
    server.files[url_path("7scenes", "chess")] = zip_tree(raw.root, tmp_path / "chess.zip").read_bytes()
    root = tmp_path / "data"
    assert run_download(root, "7scenes", "--scenes", "chess", "--mirror", server.url, "--height", "48") == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err.splitlines()) == 1 and f"(chess/{inner.name})" in err and "zeros.bin' inflates" in err
    assert not (root / "7scenes").exists()


# --------------------------------------------------------------------------------------------- reruns


def test_second_run_skips_and_force_redoes(server, cambridge, tmp_path, capsys):
    raw, data = cambridge
    path = url_path("cambridge", "ShopFacade")
    server.files[path] = data
    root = tmp_path / "data"
    args = ("cambridge", "--scenes", "ShopFacade", "--mirror", server.url, "--height", "108")
    assert run_download(root, *args) == 0
    scene_json = root / "cambridge" / "ShopFacade" / "scene.json"
    first = scene_json.stat().st_mtime_ns
    capsys.readouterr()
    assert run_download(root, *args) == 0
    assert "already prepared and checked, skipped" in capsys.readouterr().err
    assert len(server.requests_for(path)) == 1 and scene_json.stat().st_mtime_ns == first
    stale = root / "cambridge" / "ShopFacade" / "train" / "rgb" / "stale.png"
    stale.write_bytes(b"not an image")  # would fail check; --force rewrites the scene from scratch
    assert run_download(root, *args, "--force") == 0
    assert "cambridge/ShopFacade: prepared and checked" in capsys.readouterr().err
    assert not stale.exists()
    assert len(server.requests_for(path)) == 1  # the verified archive is reused
    assert_cambridge_scene(root / "cambridge" / "ShopFacade", raw, height=108)


def test_scene_failing_check_is_not_overwritten_without_force(server, cambridge, tmp_path, capsys):
    _, data = cambridge
    server.files[url_path("cambridge", "ShopFacade")] = data
    root = tmp_path / "data"
    args = ("cambridge", "--scenes", "ShopFacade", "--mirror", server.url, "--height", "108")
    assert run_download(root, *args) == 0
    image = next((root / "cambridge" / "ShopFacade" / "test" / "rgb").iterdir())
    image.write_bytes(image.read_bytes()[:50])
    capsys.readouterr()
    assert run_download(root, *args) == 2
    err = capsys.readouterr().err
    assert "fails `scrbench check`" in err and "rerun with --force" in err
    assert image.stat().st_size == 50  # left as it was


def test_archive_that_prepares_a_broken_scene_leaves_it_incomplete(tmp_path, capsys):
    raw = write_cambridge_raw(tmp_path / "src" / "ShopFacade")
    first = raw.root / raw.kept("test")[0].image
    first.write_bytes(first.read_bytes()[:-40])  # truncated PNG: copied as is, caught by check
    archive = zip_tree(raw.root, tmp_path / "ShopFacade.zip")
    root = tmp_path / "data"
    assert run_download(root, "cambridge", "--scenes", "ShopFacade", "--archive", str(archive),
                        "--height", "108") == 2
    assert "prepared scene fails `scrbench check`" in capsys.readouterr().err
    with pytest.raises(DataError, match="did not finish"):
        read_ace_scene(root / "cambridge" / "ShopFacade")
    assert not (root / MANIFEST_NAME).exists()  # nothing recorded for an archive that gave no scene


# --------------------------------------------------------------------------------------------- local archives, mirrors


def test_local_archive_and_mirror_env(server, cambridge, tmp_path, monkeypatch):
    raw, data = cambridge
    root = tmp_path / "data"
    local = tmp_path / "archives" / "ShopFacade.zip"
    assert run_download(root, "cambridge", "--scenes", "shopfacade", "--archive", str(local), "--height", "108") == 0
    assert_cambridge_scene(root / "cambridge" / "ShopFacade", raw, height=108)
    assert not server.requests
    manifest = json.loads((root / MANIFEST_NAME).read_text())
    assert manifest["archives"]["cambridge/ShopFacade.zip"]["source"] == str(local.resolve())

    server.files[url_path("cambridge", "ShopFacade")] = data
    monkeypatch.setenv(MIRROR_ENV, server.url + "mirror/")
    server.files["/mirror" + url_path("cambridge", "ShopFacade")] = data
    assert run_download(tmp_path / "data2", "cambridge", "--scenes", "ShopFacade", "--height", "108") == 0
    assert [r.path for r in server.requests] == ["/mirror" + url_path("cambridge", "ShopFacade")]


def test_mirror_replaces_scheme_and_host():
    url = "https://www.repository.cam.ac.uk/bitstream/handle/1810/251336/ShopFacade.zip"
    assert mirrored(url, "http://127.0.0.1:8000/") == "http://127.0.0.1:8000/bitstream/handle/1810/251336/ShopFacade.zip"
    assert mirrored(url, "https://m.example.org/scr") == "https://m.example.org/scr/bitstream/handle/1810/251336/ShopFacade.zip"
    assert mirrored(url, None) == url
    with pytest.raises(Exception, match="mirror must be an http"):
        mirrored(url, "ftp://x")


def test_unknown_dataset_and_scene(tmp_path, capsys):
    assert run_download(tmp_path, "nope") == 2
    assert "unknown dataset 'nope'" in capsys.readouterr().err
    assert run_download(tmp_path, "cambridge", "--scenes", "Kings") == 2
    assert "unknown cambridge scene 'Kings'; known: KingsCollege" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------- other datasets


def test_7scenes_download_with_nested_zips_and_depth(server, tmp_path):
    raw = write_7scenes_raw(tmp_path / "src" / "chess", zipped=True)
    server.files[url_path("7scenes", "chess")] = zip_tree(raw.root, tmp_path / "chess.zip").read_bytes()
    root = tmp_path / "data"
    assert run_download(root, "7scenes", "--scenes", "chess", "--mirror", server.url, "--depth", "--height", "48") == 0
    path = root / "7scenes" / "chess"
    assert check_scene(path, progress=False).ok
    scene = read_ace_scene(path)
    assert [f.id for f in scene.mapping] == raw.splits["train"]
    assert [f.id for f in scene.queries] == raw.splits["test"]
    for frame in scene.frames:
        assert np.allclose(frame.cam_to_world, raw.cam_to_world[frame.id], atol=1e-12)
        assert np.allclose(frame.K, [[525.0, 0, 32.0], [0, 525.0, 24.0], [0, 0, 1]])
        stored = cv2.imread(str(frame.depth), cv2.IMREAD_UNCHANGED)
        source = raw.depth_mm[frame.id]
        assert stored.dtype == np.uint16
        assert np.array_equal(stored, np.where(source == 65535, 0, source))
        assert np.allclose(load_depth(frame.depth)[source != 65535], source[source != 65535] / 1000.0)


def test_12scenes_download_one_archive_two_rooms(server, tmp_path, capsys):
    building = tmp_path / "src" / "apt1"
    kitchen = write_12scenes_raw(building / "kitchen")
    living = write_12scenes_raw(building / "living", lost_frames=(), zero_frames=(), seed=8)
    (building / "README.txt").write_text("12-Scenes apt1\n")
    server.files[url_path("12scenes", "apt1_kitchen")] = zip_tree(building, tmp_path / "apt1.zip").read_bytes()
    root = tmp_path / "data"
    assert run_download(root, "12scenes", "--scenes", "apt1_kitchen,apt1_living", "--mirror", server.url,
                        "--height", "72") == 0
    out = capsys.readouterr().err
    assert f"dropped {kitchen.lost} frames: pose marked invalid" in out
    assert len(server.requests) == 1  # both rooms from one archive
    for name, raw in (("apt1_kitchen", kitchen), ("apt1_living", living)):
        path = root / "12scenes" / name
        assert check_scene(path, progress=False).ok
        scene = read_ace_scene(path)
        assert scene.name == name
        assert [f.id for f in scene.queries] == raw.splits["test"]
        assert [f.id for f in scene.mapping] == raw.splits["train"]
        for frame in scene.frames:
            assert np.allclose(frame.cam_to_world, raw.cam_to_world[frame.id], atol=1e-12)
            f = (raw.fx + raw.fy) / 2
            assert np.allclose(frame.K, [[f, 0, 48.0], [0, f, 36.0], [0, 0, 1]])
    assert read_ace_scene(root / "12scenes" / "apt1_kitchen").metadata["dropped"] == {
        "pose marked invalid (lost tracking: infinite, NaN or all-zero matrix)": kitchen.lost}


def test_wayspots_download_from_one_tarball(server, tmp_path):
    bears = write_wayspots_scene(tmp_path / "src" / "wayspots_bears")
    cubes = write_wayspots_scene(tmp_path / "src" / "wayspots_cubes", seed=7)
    server.files[url_path("wayspots", "bears")] = tar_tree([bears.root, cubes.root],
                                                           tmp_path / "wayspots.tar.gz").read_bytes()
    root = tmp_path / "data"
    assert run_download(root, "wayspots", "--scenes", "bears", "--scenes", "cubes", "--mirror", server.url,
                        "--height", "64") == 0
    assert len(server.requests) == 1
    for name, raw in (("bears", bears), ("cubes", cubes)):
        path = root / "wayspots" / name
        assert check_scene(path, progress=False).ok
        scene = read_ace_scene(path)
        assert (scene.name, scene.dataset) == (name, "wayspots")
        assert [f.id for f in scene.mapping] == raw.splits["train"]
        for frame in scene.frames:
            assert np.allclose(frame.cam_to_world, raw.cam_to_world[frame.id], atol=1e-12)
            assert np.allclose(frame.K, raw.K[frame.id])


def test_indoor6_needs_local_archives(tmp_path, capsys):
    root = tmp_path / "data"
    assert run_download(root, "indoor6", "--scenes", "scene1") == 2
    err = capsys.readouterr().err
    assert "drive.google.com" in err and "--from DIR" in err
    raw = write_indoor6_raw(tmp_path / "src" / "scene1")
    zip_tree(raw.root, tmp_path / "zips" / "scene1.zip")
    assert run_download(root, "indoor6", "--scenes", "scene1", "--from", str(tmp_path / "zips"),
                        "--height", "72") == 0
    path = root / "indoor6" / "scene1"
    assert check_scene(path, progress=False).ok
    scene = read_ace_scene(path)
    assert [f.id for f in scene.queries] == raw.splits["test"]
    for frame in scene.frames:
        assert np.allclose(frame.world_to_cam, raw.world_to_cam[frame.id], atol=1e-9)
        assert np.allclose(frame.K, raw.K)
    assert run_download(root, "indoor6", "--scenes", "scene2a", "--from", str(tmp_path / "zips")) == 2
    assert "scene2a.zip: archive not found" in capsys.readouterr().err


@pytest.mark.parametrize("dataset", ["cambridge", "7scenes", "12scenes", "indoor6"])
def test_suites_name_the_scenes_download_makes(dataset):
    """`scrbench download DATASET` writes exactly the <dataset>/<Scene> folders the built-in suite runs."""
    from scrbench.benchmark.suites import load_suite

    suite = load_suite(dataset)
    assert sorted(suite.scenes) == sorted(f"{dataset}/{s}" for s in get_dataset(dataset).scenes)
    if dataset in ("7scenes", "12scenes"):
        assert suite.tables == () and suite.profile == "paper"
        assert suite.methods == ("ace", "retrieval", "nearest-camera")


def test_whole_partial_file_is_completed_without_refetching(server, tmp_path):
    data = b"x" * 5000
    server.files["/f.bin"] = data
    dest = tmp_path / "f.bin"
    (tmp_path / "f.bin.part").write_bytes(data)  # interrupted just before the rename
    (tmp_path / "f.bin.part.json").write_text(json.dumps({"url": server.url + "f.bin", "total": 5000}))
    fetched = download(server.url + "f.bin", dest, progress=False)
    assert dest.read_bytes() == data and fetched.resumed_from == 5000
    assert [r.range for r in server.requests] == ["bytes=5000-"]


def test_missing_file_on_server_is_one_line_error(server, tmp_path, capsys):
    root = tmp_path / "data"
    assert run_download(root, "cambridge", "--scenes", "ShopFacade", "--mirror", server.url) == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err.splitlines()) == 1 and err.endswith("ShopFacade.zip: HTTP 404 Not Found")
    assert not (root / "cambridge").exists()


def test_interrupted_prepare_resumes_from_the_unpacked_archive(server, cambridge, tmp_path, monkeypatch, capsys):
    """A failure after unpacking leaves an incomplete scene that check refuses; a rerun finishes it
    from the unpacked copy of the same archive (no second download, no second unpack)."""
    import scrbench.datasets.download.pipeline as pipeline

    raw, data = cambridge
    server.files[url_path("cambridge", "ShopFacade")] = data
    root = tmp_path / "data"
    args = ("cambridge", "--scenes", "ShopFacade", "--mirror", server.url, "--height", "108")
    real_check = pipeline.check_scene
    monkeypatch.setattr(pipeline, "check_scene", lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt()))
    assert run_download(root, *args) == 130
    monkeypatch.setattr(pipeline, "check_scene", real_check)
    # scene.json says complete only after every frame; here the frames are all written, so mark it as
    # an interrupted writer leaves it
    meta_path = root / "cambridge" / "ShopFacade" / "scene.json"
    meta_path.write_text(json.dumps({**json.loads(meta_path.read_text()), "incomplete": True}))
    assert not check_scene(root / "cambridge" / "ShopFacade", progress=False).ok
    unpacked = root / ".scrbench-work" / "cambridge" / "ShopFacade"
    assert (unpacked / ".scrbench-unpacked").is_file()
    capsys.readouterr()
    assert run_download(root, *args) == 0
    out = capsys.readouterr().err
    assert "unpacking" not in out and "using the download" in out
    assert "0 written, 8 already done" in out
    assert not unpacked.exists()  # removed once the scene passed
    assert len(server.requests) == 1
    assert_cambridge_scene(root / "cambridge" / "ShopFacade", raw, height=108)


# --------------------------------------------------------------------------------------------- hostile servers

#: Small limits so that each hostile server costs the tests a fraction of a second.
QUICK = TransferLimits(deadline=20.0, min_rate=0.0, rate_window=5.0, timeout=0.3)


def _random(n: int, seed: int = 3) -> bytes:
    return np.random.default_rng(seed).integers(0, 256, n, dtype=np.uint8).tobytes()


def test_a_stall_mid_transfer_keeps_the_bytes_received(server, tmp_path):
    """The server sends 100 kB, then nothing: the bytes are kept and the retry asks for the rest."""
    data = _random(300_000)
    server.files["/f.bin"] = data
    server.stall_after = 100_000
    fetched = download(server.url + "f.bin", tmp_path / "f.bin", progress=False, backoff=0, limits=QUICK)
    assert (tmp_path / "f.bin").read_bytes() == data and fetched.attempts == 2
    assert [r.range for r in server.requests] == [None, "bytes=100000-"]


def test_a_stall_without_retries_says_the_byte_reached_and_keeps_it(server, tmp_path):
    data = _random(300_000)
    server.files["/f.bin"] = data
    server.stall_after = 100_000
    with pytest.raises(DataError, match=r"after 0 retries at byte 100000 of 300000 .*rerun to resume"):
        download(server.url + "f.bin", tmp_path / "f.bin", progress=False, retries=0, limits=QUICK)
    assert (tmp_path / "f.bin.part").read_bytes() == data[:100_000]
    download(server.url + "f.bin", tmp_path / "f.bin", progress=False, limits=QUICK)
    assert (tmp_path / "f.bin").read_bytes() == data and server.requests[-1].range == "bytes=100000-"


def test_a_drip_below_the_minimum_rate_is_dropped_and_resumed(server, tmp_path):
    data = _random(5000)
    server.files["/f.bin"] = data
    server.drip = 0.01  # ~100 bytes/s
    slow = TransferLimits(deadline=20.0, min_rate=10_000, rate_window=0.2, timeout=1.0)
    with pytest.raises(DataError, match=r"at byte \d+ of 5000 \(slower than 10000 bytes/s for"):
        download(server.url + "f.bin", tmp_path / "f.bin", progress=False, retries=0, limits=slow)
    kept = (tmp_path / "f.bin.part").stat().st_size
    assert 0 < kept < 5000
    server.drip = None
    download(server.url + "f.bin", tmp_path / "f.bin", progress=False, limits=slow)
    assert (tmp_path / "f.bin").read_bytes() == data and server.requests[-1].range == f"bytes={kept}-"


@pytest.mark.parametrize("stall", [False, True])
def test_the_deadline_bounds_every_transfer_all_retries_included(server, tmp_path, stall):
    data = _random(5000)
    server.files["/f.bin"] = data
    if stall:
        server.stall_after, server.stalls = 10, 1000
    else:
        server.drip = 0.01
    limits = TransferLimits(deadline=0.4, min_rate=0.0, rate_window=5.0, timeout=0.2)
    with pytest.raises(DataError, match=r"did not finish within its 0.4 s deadline \(--deadline\), at byte \d+"):
        download(server.url + "f.bin", tmp_path / "f.bin", progress=False, retries=100, backoff=0, limits=limits)
    assert (tmp_path / "f.bin.part").stat().st_size > 0


def test_deadline_option_on_the_command_line(server, cambridge, tmp_path, capsys):
    _, data = cambridge
    server.files[url_path("cambridge", "ShopFacade")] = data
    server.drip = 0.01
    root = tmp_path / "data"
    assert run_download(root, "cambridge", "--scenes", "ShopFacade", "--mirror", server.url, "--deadline", "0.3") == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err.splitlines()) == 1 and "0.3 s deadline (--deadline)" in err
    assert (root / DOWNLOADS_DIR / "cambridge" / "ShopFacade.zip.part").stat().st_size > 0


def test_a_redirect_to_another_host_is_recorded_with_the_scene(server, cambridge, tmp_path, capsys):
    raw, data = cambridge
    path = url_path("cambridge", "ShopFacade")
    with ArchiveServer() as other:
        other.files["/elsewhere/ShopFacade.zip"] = data
        server.redirects[path] = other.url + "elsewhere/ShopFacade.zip"
        root = tmp_path / "data"
        assert run_download(root, "cambridge", "--scenes", "ShopFacade", "--mirror", server.url,
                            "--height", "108") == 0
    final = other.url + "elsewhere/ShopFacade.zip"
    assert f"redirected to {final}" in capsys.readouterr().err
    meta = read_ace_scene(root / "cambridge" / "ShopFacade").metadata
    assert meta["source"] == server.url + path.lstrip("/") and meta["redirected_to"] == final
    entry = json.loads((root / MANIFEST_NAME).read_text())["archives"]["cambridge/ShopFacade.zip"]
    assert entry["redirected_to"] == final
    assert_cambridge_scene(root / "cambridge" / "ShopFacade", raw, height=108)


def test_a_redirect_is_still_recorded_when_a_later_run_uses_the_download(server, cambridge, tmp_path, monkeypatch):
    """The first run stops after downloading; the rerun takes the kept archive and still records where
    its bytes came from."""
    import scrbench.datasets.download.pipeline as pipeline

    _, data = cambridge
    path = url_path("cambridge", "ShopFacade")
    root = tmp_path / "data"
    args = ("cambridge", "--scenes", "ShopFacade", "--mirror", server.url, "--height", "108")
    with ArchiveServer() as other:
        other.files["/x/ShopFacade.zip"] = data
        server.redirects[path] = other.url + "x/ShopFacade.zip"
        monkeypatch.setattr(pipeline.Downloader, "unpack", lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt()))
        assert run_download(root, *args) == 130
    monkeypatch.undo()
    assert run_download(root, *args) == 0  # the other server is gone: the download is reused
    meta = read_ace_scene(root / "cambridge" / "ShopFacade").metadata
    assert meta["redirected_to"] == other.url + "x/ShopFacade.zip"


def test_a_redirect_away_from_http_is_refused(server, tmp_path):
    server.redirects["/f.bin"] = "ftp://127.0.0.1/f.bin"
    with pytest.raises(DataError, match=r"redirected to 'ftp://127.0.0.1/f.bin', which is not an http\(s\) URL"):
        download(server.url + "f.bin", tmp_path / "f.bin", progress=False, limits=QUICK)
    assert list(tmp_path.iterdir()) == []


def test_manifest_read_modify_write_keeps_both_checksums(tmp_path):
    """Two downloads that loaded the manifest before either recorded: both entries survive."""
    from scrbench.datasets.download.manifest import Manifest

    (tmp_path / "a.zip").write_bytes(b"a")
    (tmp_path / "b.zip").write_bytes(b"bb")
    first, second = Manifest.load(tmp_path), Manifest.load(tmp_path)
    first.record("cambridge/a.zip", tmp_path / "a.zip", "1" * 64, "src-a")
    second.record("cambridge/b.zip", tmp_path / "b.zip", "2" * 64, "src-b")
    assert sorted(json.loads((tmp_path / MANIFEST_NAME).read_text())["archives"]) == ["cambridge/a.zip",
                                                                                       "cambridge/b.zip"]
    with pytest.raises(DataError, match="by another download meanwhile"):
        Manifest(tmp_path / MANIFEST_NAME).record("cambridge/a.zip", tmp_path / "a.zip", "3" * 64, "src-c")


def _record_many(root: str, prefix: str, n: int) -> None:
    from scrbench.datasets.download.manifest import Manifest

    for i in range(n):
        Manifest.load(Path(root)).record(f"{prefix}/{i}.zip", Path(root) / "a.zip", f"{i:064d}", prefix)


def test_concurrent_processes_keep_every_checksum(tmp_path):
    import multiprocessing

    (tmp_path / "a.zip").write_bytes(b"a")
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_record_many, args=(str(tmp_path), name, 25)) for name in ("cambridge", "7scenes")]
    for proc in procs:
        proc.start()
    for proc in procs:
        proc.join(60)
        assert proc.exitcode == 0
    archives = json.loads((tmp_path / MANIFEST_NAME).read_text())["archives"]
    assert len(archives) == 50


def test_a_full_disk_names_the_file_and_leaves_no_empty_part(server, tmp_path, monkeypatch):
    import errno

    import scrbench.datasets.download.http as http

    server.files["/f.bin"] = _random(100_000)
    real_open = open

    def full_open(path, mode="r", *args, **kwargs):
        fh = real_open(path, mode, *args, **kwargs)
        if str(path).endswith(".part") and ("a" in mode or "w" in mode):
            def write(_data):
                raise OSError(errno.ENOSPC, "No space left on device")
            fh.write = write
        return fh

    monkeypatch.setattr(http, "open", full_open, raising=False)
    with pytest.raises(DataError, match=r"f\.bin\.part: cannot write the download \(disk full\) at byte 0$"):
        download(server.url + "f.bin", tmp_path / "f.bin", progress=False, limits=QUICK)
    assert list(tmp_path.iterdir()) == []


def test_a_real_full_disk_leaves_no_empty_part(server, tmp_path):
    """On a tiny tmpfs, filled first (skipped where mounting is not allowed)."""
    import subprocess

    from test_reliability_faults import _fill, _tmpfs

    disk = tmp_path / "tiny"
    if not _tmpfs(disk, "256k"):
        pytest.skip("cannot mount a small tmpfs here (needs root and mount)")
    try:
        server.files["/f.bin"] = _random(100_000)
        _fill(disk)
        with pytest.raises(DataError, match=r"f\.bin\.part(\.json)?: cannot write .*\(disk full\)"):
            download(server.url + "f.bin", disk / "f.bin", progress=False, limits=QUICK)
        assert sorted(p.name for p in disk.iterdir()) == ["filler"]
    finally:
        subprocess.run(["umount", str(disk)], check=True)


# --------------------------------------------------------------------------------------------- sizes (issue 33 item 6)


def test_a_body_without_length_stops_at_the_cap_and_the_passing_chunk_is_not_written(server, tmp_path):
    data = _random(3_000_000)
    server.files["/f.bin"] = data
    server.no_length = True
    limits = dataclasses.replace(QUICK, max_bytes=1_000_000)
    with pytest.raises(DataError, match=r"would pass the 977 KiB \(1000000 bytes\) it may take \(--max-download"):
        download(server.url + "f.bin", tmp_path / "f.bin", progress=False, limits=limits)
    kept = (tmp_path / "f.bin.part").read_bytes()
    assert len(kept) <= 1_000_000 and kept == data[:len(kept)]  # never past the cap, and kept to resume
    assert not (tmp_path / "f.bin").exists()


def test_an_announced_size_above_the_cap_is_refused_before_a_byte(server, tmp_path):
    server.files["/f.bin"] = _random(300_000)
    with pytest.raises(DataError, match=r"announces 300000 bytes .*more than the 97.7 KiB \(100000 bytes\) this"):
        download(server.url + "f.bin", tmp_path / "f.bin", progress=False,
                 limits=dataclasses.replace(QUICK, max_bytes=100_000))
    assert list(tmp_path.iterdir()) == []


def test_the_cap_is_the_datasets_own_and_max_download_raises_it(server, cambridge, tmp_path, capsys, monkeypatch):
    from scrbench.datasets.download import catalog

    _, data = cambridge
    server.files[url_path("cambridge", "ShopFacade")] = data
    server.no_length = True  # the worst case: nothing announced, the cap alone stops the body
    monkeypatch.setitem(catalog.UNPACK_ESTIMATES, "cambridge", (len(data) // 8, len(data) // 2))
    root = tmp_path / "data"
    args = ("cambridge", "--scenes", "ShopFacade", "--mirror", server.url, "--height", "108")
    assert run_download(root, *args) == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err.splitlines()) == 1 and "--max-download raises it" in err
    assert not (root / MANIFEST_NAME).exists()
    assert run_download(root, *args, "--max-download", "100M", "--max-unpacked", "1G") == 0
    assert (root / DOWNLOADS_DIR / "cambridge" / "ShopFacade.zip").read_bytes() == data
    assert get_dataset("cambridge").max_download == len(data) // 2  # the cap follows the estimate


@pytest.mark.parametrize("kind", ["zip", "tar.gz"])
def test_a_connection_closed_before_the_archives_end_is_incomplete(server, cambridge, tmp_path, kind):
    """No length stated: the close is the only end the client sees. A cut archive is resumed with a
    Range request, never renamed as whole."""
    raw, data = cambridge
    if kind == "tar.gz":
        data = tar_tree([raw.root], tmp_path / "ShopFacade.tar.gz").read_bytes()
    server.files["/a"] = data
    server.no_length = True
    server.drop_after = len(data) // 2
    fetched = download(server.url + "a", tmp_path / f"a.{kind}", progress=False, backoff=0, limits=QUICK,
                       complete=end_problem)
    assert (tmp_path / f"a.{kind}").read_bytes() == data and fetched.attempts == 2
    assert [r.range for r in server.requests] == [None, f"bytes={len(data) // 2}-"]


def test_a_cut_archive_without_length_is_never_taken_as_whole(server, cambridge, tmp_path, capsys):
    raw, data = cambridge
    # a server that cuts every answer and cannot resume: the part file is kept, never renamed as whole
    server.files["/cut.zip"] = data[: len(data) // 2]
    server.no_length = server.ignore_range = True
    with pytest.raises(DataError, match=r"after 2 retries at byte \d+ \(connection closed at byte \d+ before the "
                                        r"archive's end \(a zip without its end record\)\); rerun to resume"):
        download(server.url + "cut.zip", tmp_path / "cut.zip", progress=False, retries=2, backoff=0, limits=QUICK,
                 complete=end_problem)
    assert not (tmp_path / "cut.zip").exists() and (tmp_path / "cut.zip.part").exists()
    # through `scrbench download`: the cut is resumed, and the scene comes from the whole archive
    server.ignore_range = False
    server.files[url_path("cambridge", "ShopFacade")] = data
    server.drop_after = len(data) // 3
    root = tmp_path / "data"
    assert run_download(root, "cambridge", "--scenes", "ShopFacade", "--mirror", server.url, "--height", "108") == 0
    assert f"ShopFacade.zip: {len(data)} bytes (2 connections)" in capsys.readouterr().err
    assert_cambridge_scene(root / "cambridge" / "ShopFacade", raw, height=108)


def test_a_first_download_that_gives_no_checked_scene_is_not_reused(server, cambridge, tmp_path, capsys):
    """A whole zip of the wrong content (no manifest entry yet): it is deleted, and the rerun fetches
    again instead of reusing it."""
    raw, _ = cambridge
    other = tmp_path / "src" / "Elsewhere"
    other.mkdir(parents=True)
    (other / "README.txt").write_text("not a scene\n")
    server.files[url_path("cambridge", "ShopFacade")] = zip_tree(other, tmp_path / "wrong.zip").read_bytes()
    root = tmp_path / "data"
    args = ("cambridge", "--scenes", "ShopFacade", "--mirror", server.url, "--height", "108")
    assert run_download(root, *args) == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err.splitlines()) == 1 and "no Cambridge Landmarks scene 'ShopFacade' in the archive" in err
    assert "gave no checked scene and was deleted" in err
    assert not (root / DOWNLOADS_DIR / "cambridge" / "ShopFacade.zip").exists()
    assert not (root / ".scrbench-work" / "cambridge" / "ShopFacade").exists()
    assert not (root / MANIFEST_NAME).exists()
    _, data = cambridge
    server.files[url_path("cambridge", "ShopFacade")] = data  # the server fixed
    assert run_download(root, *args) == 0
    assert "using the download" not in capsys.readouterr().err
    assert len(server.requests) == 2
    assert_cambridge_scene(root / "cambridge" / "ShopFacade", raw, height=108)


def test_end_problem_names_each_kind_of_cut(tmp_path, cambridge):
    raw, data = cambridge
    tgz = tar_tree([raw.root], tmp_path / "s.tar.gz").read_bytes()
    tar = gzip.decompress(tgz)
    cases = {"z.zip": data, "t.tar.gz": tgz, "t.tar": tar, "t.tar.bz2": bz2.compress(tar),
             "t.tar.xz": lzma.compress(tar)}
    expected = {"z.zip": "a zip without its end record", "t.tar.gz": "a gzip stream without its end",
                "t.tar": "no zip, compressed stream or tar end found", "t.tar.bz2": "a bzip2 stream without its end",
                "t.tar.xz": "a xz stream without its end"}
    for name, blob in cases.items():
        (tmp_path / name).write_bytes(blob)
        assert end_problem(tmp_path / name) is None, name
        (tmp_path / name).write_bytes(blob[: len(blob) * 2 // 3])
        assert end_problem(tmp_path / name) == expected[name], name
    (tmp_path / "two.gz").write_bytes(gzip.compress(b"a" * 1000) + gzip.compress(b"b" * 100_000) + b"\0" * 600)
    assert end_problem(tmp_path / "two.gz") is None  # every member, then zero padding
