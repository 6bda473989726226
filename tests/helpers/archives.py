"""Hostile archives built in the tests: any mix of files, folders, symbolic and hard links, in zip
and tar alike, from one list of entries; and a snapshot of a folder tree that sees links as links
(to check that unpacking changed nothing outside its destination)."""

from __future__ import annotations

import hashlib
import io
import os
import stat
import tarfile
import zipfile
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Entry:
    """``kind``: "file" (``data``), "dir", "symlink" or "hardlink" (to ``target``)."""

    kind: str
    name: str
    target: str = ""
    data: bytes = b""


def file(name: str, data: bytes = b"gotcha") -> Entry:
    return Entry("file", name, data=data)


def link(name: str, target: str) -> Entry:
    return Entry("symlink", name, target)


def write_archive(path: Path, entries: list[Entry], fmt: str) -> Path:
    """``entries`` in order as a ``zip`` or ``tar`` (gzip) archive; duplicate names are kept, as a
    hostile archive may have them. A hard link in a zip (which has none) is written as a symlink."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "zip":
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
            for entry in entries:
                info = zipfile.ZipInfo(entry.name + ("/" if entry.kind == "dir" else ""))
                info.create_system = 3  # Unix, so the mode bits below count
                if entry.kind in ("symlink", "hardlink"):
                    info.external_attr = (stat.S_IFLNK | 0o777) << 16
                    data = entry.target.encode()
                elif entry.kind == "dir":
                    info.external_attr = (stat.S_IFDIR | 0o755) << 16 | 0x10
                    data = b""
                else:
                    info.external_attr = (stat.S_IFREG | 0o644) << 16
                    data = entry.data
                info.compress_type = zipfile.ZIP_DEFLATED
                with _quiet_duplicates():
                    zf.writestr(info, data)
        return path
    with tarfile.open(path, "w:gz") as tf:
        for entry in entries:
            info = tarfile.TarInfo(entry.name)
            info.type = {"file": tarfile.REGTYPE, "dir": tarfile.DIRTYPE, "symlink": tarfile.SYMTYPE,
                         "hardlink": tarfile.LNKTYPE}[entry.kind]
            info.linkname = entry.target
            info.size = len(entry.data) if entry.kind == "file" else 0
            info.mode = 0o755 if entry.kind == "dir" else 0o644
            tf.addfile(info, io.BytesIO(entry.data) if entry.kind == "file" else None)
    return path


class _quiet_duplicates:
    """zipfile warns on a duplicate member name; hostile archives have them on purpose."""

    def __enter__(self) -> None:
        import warnings

        self._catch = warnings.catch_warnings()
        self._catch.__enter__()
        warnings.simplefilter("ignore", UserWarning)

    def __exit__(self, *exc: object) -> None:
        self._catch.__exit__(*exc)


def snapshot(folder: Path, skip: Path | None = None) -> dict[str, tuple]:
    """Every entry under ``folder`` (not following links; ``skip`` and below left out) -> its kind
    and content: a file's sha256 and mode, a link's target, a folder's mode."""
    out: dict[str, tuple] = {}
    for current, dirs, files in os.walk(folder):
        for name in sorted(dirs + files):
            path = Path(current) / name
            if skip is not None and (path == skip or skip in path.parents):
                continue
            st = os.lstat(path)
            rel = str(path.relative_to(folder))
            if stat.S_ISLNK(st.st_mode):
                out[rel] = ("link", os.readlink(path))
            elif stat.S_ISDIR(st.st_mode):
                out[rel] = ("dir", st.st_mode)
            else:
                out[rel] = ("file", st.st_mode, hashlib.sha256(path.read_bytes()).hexdigest())
    return out
