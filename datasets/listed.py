"""Paths that a dataset's own text files name: resolved inside the raw scene, or refused.

Split lists (Cambridge's ``dataset_*.txt``, Indoor6's ``<scene>_*.txt``, 7-Scenes' ``*Split.txt``),
the Cambridge ``reconstruction.nvm`` and COLMAP's image list name files relative to the raw scene.
They come with the archive, so they are as hostile as the archive: a line naming
``../../../home/me/secret.png`` would copy that file into the prepared scene. Every reader turns
such a name into a path with ``listed_path`` (one rule, one place), which refuses an absolute name,
a NUL, and any name whose resolved path (links followed, after every link exists) lies outside
the folder, with one line naming the text file and line that named it.
"""

from __future__ import annotations

import os
import posixpath
import re
from pathlib import Path

from scrbench.errors import DataError

_DRIVE = re.compile(r"^[A-Za-z]:")


def listed_path(folder: str | Path, name: str, where: str | Path) -> Path:
    """``folder / name`` (``\\`` read as ``/``, ``.`` and ``..`` folded), checked to resolve inside
    ``folder``; ``where`` (``file:line``) is what the one-line DataError names. The file need not
    exist: a name the nvm gives with another extension is still checked."""
    text = name.replace("\\", "/")
    if "\x00" in text:
        raise DataError(where, f"path {name!r} holds a NUL character")
    if text.startswith("/") or _DRIVE.match(text):
        raise DataError(where, f"path {name!r} is absolute; paths must stay inside {folder}")
    normal = posixpath.normpath(text)
    if normal == ".." or normal.startswith("../"):
        raise DataError(where, f"path {name!r} leaves the scene folder {folder}")
    path = Path(folder) / normal
    root = os.path.realpath(folder)
    if os.path.commonpath([os.path.realpath(path), root]) != root:
        raise DataError(where, f"path {name!r} resolves outside the scene folder {folder} (through a link)")
    return path
