"""Files the report's pages point at: figures (SVG), plot data (JS), query thumbnails and EGFS pictures (JPEG).

Every file is named by a hash of what it shows (the runs and their finish times, the styles, the
plotting code), so a figure is drawn once per site and reused: by every page that shows it within
one render, and by the next render of an unchanged store into the same folder. Files a render no
longer uses are removed at its end (``prune``), so a site never grows with stale pictures.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
from collections.abc import Callable
from functools import cache
from pathlib import Path, PureWindowsPath
from typing import Any

import numpy as np

from scrbench.datasets.ace_layout import QUERY_SPLIT, frame_images
from scrbench.errors import ScrbenchError
from scrbench.files import atomic_write_bytes, atomic_write_text, ensure_folder, save_figure
from scrbench.names import file_name, inside

THUMB_WIDTH = 160
JPEG_QUALITY = 82


@cache
def _code_fingerprint() -> str:
    """A hash of the code that draws (the plots, the browser plots' data and the EGFS pictures): a
    change redraws everything."""

    methods = importlib.util.find_spec("scrbench.methods")  # located, not imported (that would load torch)
    here = Path(__file__).resolve().parent
    sources = [here.parent / "plots.py", here / "browser_plots.py"]
    if methods is not None and methods.submodule_search_locations:
        sources.append(Path(next(iter(methods.submodule_search_locations))) / "egfs" / "pictures.py")
    h = hashlib.sha256()
    for path in sources:
        if path.is_file():
            h.update(path.read_bytes())
    return h.hexdigest()[:12]


def content_key(*parts: Any) -> str:
    """A short hash of ``parts`` (JSON-serialisable) and the drawing code."""
    blob = json.dumps([_code_fingerprint(), *parts], sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:12]


def encode_jpeg(rgb: np.ndarray, path: Path, quality: int = JPEG_QUALITY) -> Path:
    # lazy: loads cv2 ~0.4 s (cold); not every user of this module needs it
    import cv2

    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError(f"{path}: cannot encode JPEG")
    ensure_folder(path.parent)
    atomic_write_bytes(path, buf.tobytes())
    return path


MANIFEST = ".scrbench-report.json"


class SiteFiles:
    """The report folder's generated files; ``figure``/``jpeg``/``thumbnail`` return paths relative to
    the site. ``MANIFEST`` lists what the last render wrote, so ``prune`` only ever deletes files a
    render made (a folder's other contents are never touched)."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.used: set[Path] = set()
        self.claimed: list[str] = []  # in claim order: a page's files are those claimed while it renders
        self.drawn = 0
        self.reused = 0
        self._digests: dict[Path, str] = {}
        #: page name -> {"key": what it showed, "assets": the files it points at}, of this render
        self.pages: dict[str, dict[str, Any]] = {}
        try:
            manifest = json.loads((self.root / MANIFEST).read_text())
            listed = manifest["generated"]
            self.previous = {self.root / rel for rel in listed if _inside(rel)}
            pages = manifest.get("pages", {})
            self.previous_pages = {name: entry for name, entry in pages.items() if _inside(name)
                                   and isinstance(entry, dict) and all(_inside(a) for a in entry.get("assets", []))}
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            self.previous = set()
            self.previous_pages = {}

    def _claim(self, rel: str, make: Callable[[Path], object]) -> str:
        path = self.root / rel
        if path not in self.used:
            inside(self.root, path)  # a link in the site (``thumbs/`` to elsewhere) is never written through
            if path.is_file() and path.stat().st_size > 0:
                self.reused += 1
            else:
                ensure_folder(path.parent)
                make(path)  # every maker writes through scrbench.files (atomic: never a half-written file)
                self.drawn += 1
            self.used.add(path)
        self.claimed.append(rel)
        return rel

    def figure(self, name: str, key: str, draw: Callable[[], Any]) -> str:
        """An SVG of the matplotlib ``Figure`` that ``draw`` returns, drawn only if not on disk."""
        return self._claim(f"figures/{file_name(name, suffix=f'-{key}.svg')}", lambda p: save_figure(draw(), p))

    def text(self, rel: str, make: Callable[[], str]) -> str:
        """A text file of the site (a plot's data script) that ``make`` returns, written only if not on disk."""
        return self._claim(rel, lambda p: atomic_write_text(p, make()))

    def jpeg(self, folder: str, name: str, key: str, rgb: Callable[[], np.ndarray]) -> str:
        return self._claim(f"{folder}/{file_name(name, suffix=f'-{key}.jpg')}", lambda p: encode_jpeg(rgb(), p))

    def thumbnail(self, scene_path: str | None, frame_id: str) -> str | None:
        """A small JPEG of a query image (``<scene>/test/rgb/<frame>.*``), or None when it is not there.
        Named by a hash of the image's bytes (and the thumbnail's size), so every run of a scene, and
        a copy of the scene elsewhere, shares one file, made once."""
        source = query_image(scene_path, frame_id)
        if source is None:
            return None
        try:
            digest = self._digests.get(source)
            if digest is None:  # an image shown by many runs is hashed once per render
                digest = self._digests[source] = hashlib.sha256(source.read_bytes()).hexdigest()[:20]
            return self._claim(f"thumbs/{digest}-w{THUMB_WIDTH}.jpg", lambda p: encode_jpeg(_thumb(source), p))
        except (OSError, ValueError):  # unreadable or undecodable: the page shows none, the report still renders
            return None

    def prune(self, keep: set[Path] | None = None) -> int:
        """Delete the files the previous render generated that this one did not use (nor ``keep``),
        record this render's in ``MANIFEST``; returns how many were deleted."""
        keep = self.used | (keep or set())
        removed = 0
        for path in self.previous - keep:
            if path.is_file() and _within(self.root, path):  # never deleted through a link out of the site
                path.unlink()
                removed += 1
        listed = sorted(str(p.relative_to(self.root)) for p in keep if p.is_relative_to(self.root))
        atomic_write_text(self.root / MANIFEST, json.dumps({"generated": listed, "pages": self.pages}, indent=0,
                                                        sort_keys=True))
        return removed


def _within(root: Path, path: Path) -> bool:
    """Whether ``path`` resolves inside ``root`` (``scrbench.names.inside`` as a test)."""
    try:
        inside(root, path)
    except ScrbenchError:
        return False
    return True


def _inside(rel: object) -> bool:
    """Whether a path the manifest lists stays inside the site (a hostile manifest names no others)."""
    return isinstance(rel, str) and ".." not in Path(rel).parts and not Path(rel).is_absolute()


def _plain_frame_id(frame_id: object) -> bool:
    """Whether a stored frame id names a file inside its scene's image folder: text, not absolute,
    no ``..`` part, no NUL (a store written elsewhere may hold ``../../secret``, whose "thumbnail"
    would publish an image from outside the scene)."""
    if not isinstance(frame_id, str) or not frame_id or "\x00" in frame_id:
        return False
    parts = frame_id.replace("\\", "/").split("/")
    return not frame_id.startswith(("/", "\\")) and ".." not in parts and not PureWindowsPath(frame_id).drive


def query_image(scene_path: str | None, frame_id: str) -> Path | None:
    """The image of query ``frame_id`` of the scene at ``scene_path`` (the ACE layout's one reader
    of its folder names, ``datasets.ace_layout.frame_images``), or None; None too for a frame id
    that would name a file outside the scene (``_plain_frame_id``)."""

    if not scene_path or not _plain_frame_id(frame_id):
        return None
    images = frame_images(scene_path, QUERY_SPLIT, frame_id)
    return images[0] if images else None


def _thumb(source: Path) -> np.ndarray:
    # lazy: loads cv2 ~0.4 s (cold); not every user of this module needs it
    import cv2

    bgr = cv2.imread(str(source), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"{source}: cannot decode image")
    h, w = bgr.shape[:2]
    width = min(THUMB_WIDTH, w)
    height = max(1, round(h * width / w))
    small = cv2.resize(bgr, (width, height), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(small, cv2.COLOR_BGR2RGB)
