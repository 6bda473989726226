"""Content fingerprints of files: what a configuration records instead of a path, so the same
weights under another name give cached results and other weights under the same name do not."""

from __future__ import annotations

import functools
import hashlib
import os
import sys
import time
from collections.abc import Iterable
from importlib import metadata
from pathlib import Path

from scrbench.errors import DataError
from scrbench.progress import progress_bar


def sha256_of(path: str | Path, progress: bool = False) -> str:
    """sha256 of a file's content, streamed in 4 MiB blocks (downloaded archives are gigabytes), with
    a byte progress bar when asked; an unreadable file is one error line naming it."""
    path = Path(path)
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as fh, progress_bar(total=path.stat().st_size, unit="B", unit_scale=True,
                                                  unit_divisor=1024, desc=f"sha256 {path.name}",
                                                  disable=not progress, leave=False) as bar:
            while block := fh.read(1 << 22):
                digest.update(block)
                bar.update(len(block))
    except OSError as exc:
        raise DataError(path, f"cannot read: {exc.strerror or exc}") from None
    return digest.hexdigest()


@functools.lru_cache(maxsize=64)
def _digest(path: str, size: int, mtime_ns: int) -> str:
    return sha256_of(path)


def file_digest(path: str | Path) -> str:
    """sha256 of a file's content, cached per (path, size, mtime): methods are built once per job,
    and model files (a SAM encoder) can be hundreds of megabytes."""
    path = Path(path)
    try:
        stat = path.stat()
    except OSError as exc:
        raise DataError(path, f"cannot read: {exc.strerror or exc}") from None
    return _digest(str(path), stat.st_size, stat.st_mtime_ns)


def files_fingerprint(paths: Iterable[str | Path]) -> str:
    """One short fingerprint of several files' contents, in the given order."""
    return hashlib.sha256("".join(file_digest(p) for p in paths).encode()).hexdigest()[:16]


def tree_digest(root: str | Path) -> str:
    """sha256 of every file under ``root`` (relative names, sizes and bytes, in name order; links
    followed, a link loop walked once, ``__pycache__`` left out): a folder's content in one hash."""
    root = Path(root)
    h = hashlib.sha256()
    seen: set[str] = set()
    for folder, subfolders, files in os.walk(root, followlinks=True):  # an editable install links its subpackages
        real = os.path.realpath(folder)
        if real in seen:
            subfolders[:] = []
            continue
        seen.add(real)
        subfolders[:] = sorted(d for d in subfolders if d != "__pycache__")
        for name in sorted(files):
            path = Path(folder, name)
            try:
                data = path.read_bytes()
            except OSError:  # a dangling link, a file without read permission: named, not read
                data = b"\0unreadable"
            h.update(f"{path.relative_to(root).as_posix()}\0{len(data)}\0".encode() + data)
    return h.hexdigest()


@functools.cache
def package_fingerprint(*distributions: str) -> str:
    """A hash of every file of the installed ``scrbench`` package (``tree_digest``: its code and its
    data, the published numbers, the claims, the templates) and of the versions of Python and
    ``distributions`` (None for one not installed). What a result kept across calls that depends on
    much of the code (``tables``' files) is keyed by: naming the modules it reads would miss one, and a
    change anywhere costs only a recomputation. 1.4 MB of files: about 10 ms, once per process."""

    versions = [sys.version]
    for name in distributions:
        try:
            versions.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{name} None")
    root = Path(__file__).resolve().parent
    # a package imported from an archive (a zip) has no folder to hash: a value of this process's own,
    # so nothing kept under it is ever read back by another
    digest = tree_digest(root) if root.is_dir() else f"unhashed {os.getpid()} {time.time_ns()}"
    return hashlib.sha256("\0".join([*versions, digest]).encode()).hexdigest()[:16]
