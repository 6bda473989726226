"""Frame names: the one rule that finds a scene's frame from a name another tool wrote.

A prepared frame has an id (its file stem in the ACE layout, e.g. ``seq-03-frame-000000``) and a
*source name*, the image's path in the raw dataset relative to the raw scene folder, as the dataset
and the papers that evaluate on it name it (``seq-03/frame-000000.color.png`` for 7-Scenes,
``data/frame-000000.color.jpg`` for 12-Scenes, ``seq1/frame00001.png`` for Cambridge). Pose files
made elsewhere use either, so every poses reader matches a line's name through ``FrameIndex``:

1. the name is normalised: ``\\`` becomes ``/``, surrounding blanks and a leading ``./`` go, and
   names compare in Unicode NFC (a decomposed ``é`` finds a composed one);
2. it matches a frame whose id, source name, or source name without its extension is that name,
   with or without the name's own extension (the extension is everything from the first dot of the
   file name, so ``frame-000000.color.png`` and ``frame-000000`` are one name);
3. failing that, leading folders are dropped one at a time (``/data/chess/seq-03/frame-000000.png``
   finds ``seq-03/frame-000000``, ``test/rgb/seq1_frame00001.png`` finds the id ``seq1_frame00001``);
4. a bare file name (no folder) also matches the file name of a source name
   (``frame00001.png`` finds ``seq1/frame00001.png``).

A folder the name states is never dropped to reach a frame of another folder of the scene: when a
match leaves out folders of the frame's source name (it came through the id, the image file name or
the bare file name), no dropped folder may look like one of them and differ from it ("look like":
equal once every run of digits is one digit, so ``seq-02`` looks like ``seq-01``, ``chess`` and
``data`` do not). ``seq-02/frame-000768.color.png`` is then unknown in a scene that holds only
``seq-01/frame-000768.color.png`` (a partial raw folder, a release file listing every sequence),
instead of that other sequence's frame; folders outside the scene (``/data/chess/``) and layouts whose
ids carry no folder keep matching.

The first step that finds anything decides; when what it finds is more than one frame (two
sequences with a ``frame-000000``) the name is ambiguous and an error lists the frames it matches.

Where the names come from: ``scrbench prepare`` records them per split in
``<split>/source_names.txt`` (``SOURCE_NAMES_FILE``: one ``<stem><TAB><source name>`` per line).
For a scene prepared before that file existed, the readers' naming is undone where it can be
(``derive_source_name``: 7-Scenes, 12-Scenes, Indoor6, Cambridge); elsewhere the frame answers to
its id and image file name only, and an unknown name's error says to re-run ``scrbench prepare``.
"""

from __future__ import annotations

import difflib
import re
import unicodedata
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from scrbench.errors import DataError

#: Per split of an ACE-layout scene: ``<stem>\t<source name>`` lines, written by ``scrbench prepare``.
SOURCE_NAMES_FILE = "source_names.txt"
#: How many close names an "unknown frame" error shows.
CLOSEST = 3


def normalize(name: str) -> str:
    """A name as written, with ``/`` for ``\\``, without surrounding blanks or a leading ``./``."""
    name = name.strip().replace("\\", "/")
    while name.startswith("./"):
        name = name[2:]
    return name


def without_extension(name: str) -> str:
    """``seq-03/frame-000000.color.png`` -> ``seq-03/frame-000000``: the file name cut at its first
    dot (a leading dot, as in ``.hidden``, does not count)."""
    folder, sep, file = name.rpartition("/")
    dot = file.find(".", 1)
    return name if dot < 0 else folder + sep + file[:dot]


def _variants(name: str) -> tuple[str, ...]:
    # compared in Unicode NFC: macOS writes file names decomposed (e + U+0301 for é), most tools composed,
    # and the two look identical in an error message that says the frame is unknown
    name = unicodedata.normalize("NFC", name)
    bare = without_extension(name)
    return (name,) if bare == name else (name, bare)


# -- source names of scenes prepared before they were recorded ---------------------------------------------

_SEVEN = re.compile(r"^(seq-\d+)-(frame-\d+)$")
_TWELVE = re.compile(r"^frame-\d+$")
_INDOOR6 = re.compile(r"^image-\d+$")
_CAMBRIDGE = re.compile(r"^([^_/]+)_(.+)$")

#: dataset -> stem -> the source name the dataset's reader turned into that stem (None: not its naming).
_DERIVATIONS: dict[str, Callable[[str], str | None]] = {
    "7scenes": lambda s: (m := _SEVEN.match(s)) and f"{m.group(1)}/{m.group(2)}.color.png",
    "12scenes": lambda s: f"data/{s}.color.jpg" if _TWELVE.match(s) else None,
    "indoor6": lambda s: f"images/{s}.color.jpg" if _INDOOR6.match(s) else None,
    "cambridge": lambda s: (m := _CAMBRIDGE.match(s)) and f"{m.group(1)}/{m.group(2)}.png",
}


def derive_source_name(dataset: str, stem: str) -> str | None:
    """The source name of a frame of a scene prepared without ``source_names.txt``, where the reader's
    naming of ``dataset`` can be undone (None elsewhere)."""
    derive = _DERIVATIONS.get(dataset)
    return (derive(stem) or None) if derive is not None else None


# -- the record on disk ------------------------------------------------------------------------------------


def format_source_names(names: Mapping[str, str]) -> str:
    """The text of ``source_names.txt`` for stem -> source name (sorted by stem)."""
    lines = []
    for stem in sorted(names):
        name = normalize(names[stem])
        if "\t" in name or "\n" in name or "\t" in stem:
            raise ValueError(f"frame {stem!r}: a source name may not hold a tab or a line break: {name!r}")
        lines.append(f"{stem}\t{name}\n")
    return "".join(lines)


def parse_source_names(path: Path, lines: Iterable[str]) -> dict[str, str]:
    """stem -> source name from the lines of ``source_names.txt``; a malformed line is a DataError."""
    names: dict[str, str] = {}
    for line_no, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        stem, sep, name = line.rstrip("\r\n").partition("\t")
        if not sep or not stem or not name.strip():
            raise DataError(f"{path}:{line_no}", "expected '<frame stem><TAB><source name>'")
        if stem in names:
            raise DataError(f"{path}:{line_no}", f"frame {stem!r} is listed twice")
        names[stem] = normalize(name)
    return names


# -- matching ----------------------------------------------------------------------------------------------


_DIGITS = re.compile(r"\d+")


def _looks(folder: str) -> str:
    """What kind of folder a name is, for telling sequences apart: digit runs made one (``seq-02`` ->
    ``seq-0``), so two sequences of one dataset look alike and a folder outside the scene does not."""
    return _DIGITS.sub("0", unicodedata.normalize("NFC", folder))


def _names_another(dropped: Sequence[str], unstated: tuple[str, ...]) -> bool:
    """Whether a folder dropped from a name states another folder than one of ``unstated``, the folders
    of the frame's source name that the matching key left out (``seq-02`` against ``seq-01``)."""
    if not unstated or not dropped:
        return False
    said = {unicodedata.normalize("NFC", d) for d in dropped}
    held = set(unstated)
    kinds = {_looks(u) for u in held}
    return any(d not in held and _looks(d) in kinds for d in said)


class FrameIndex:
    """Finds frames by the names other tools write (the module docstring's rule).

    ``frames``: objects with ``id``, ``image`` (a Path) and ``source_name`` (str or None), e.g.
    ``datasets.scene.Frame``. ``recorded``: whether the names came from ``source_names.txt`` (or a
    derivation), which decides whether an unknown name's message suggests re-running prepare.
    """

    def __init__(self, frames: Sequence, *, recorded: bool = True, where: str | Path | None = None):
        self.frames = list(frames)
        self.recorded = recorded
        self.where = where
        # key -> (frame, the folders of its source name the key does not hold) for each frame it names
        self._full: dict[str, list[tuple[Any, tuple[str, ...]]]] = {}
        self._bare: dict[str, list[tuple[Any, tuple[str, ...]]]] = {}
        for f in self.frames:
            source_keys: set[str] = set()
            folders: tuple[str, ...] = ()
            if f.source_name:
                source = unicodedata.normalize("NFC", normalize(f.source_name))
                folders = tuple(p for p in source.split("/")[:-1] if p)
                source_keys = set(_variants(f.source_name))
            other_keys = {unicodedata.normalize("NFC", f.id), *_variants(f.image.name)} - source_keys
            bare_keys = set(_variants(f.source_name.rpartition("/")[2])) if f.source_name else set()
            for key in source_keys:
                self._full.setdefault(key, []).append((f, ()))
            for key in other_keys:
                self._full.setdefault(key, []).append((f, folders))
            for key in bare_keys - source_keys - other_keys:
                self._bare.setdefault(key, []).append((f, folders))

    def lookup(self, name: str) -> list:
        """Every frame the first matching step of the rule finds (empty: none)."""
        name = normalize(name)
        parts = name.split("/")
        for start in range(len(parts)):
            suffix = "/".join(parts[start:])
            dropped = parts[:start]
            for key in _variants(suffix):
                hit = [f for f, unstated in self._full.get(key, ()) if not _names_another(dropped, unstated)]
                if hit:
                    return hit
        if len(parts) == 1:
            for key in _variants(name):
                hit = [f for f, _ in self._bare.get(key, ())]
                if hit:
                    return hit
        return []

    def find(self, name: str, where: str) -> Any:
        """The one frame ``name`` names, or a DataError at ``where`` (unknown, with the closest names;
        ambiguous, with the frames it matches)."""
        hit = self.lookup(name)
        if len(hit) == 1:
            return hit[0]
        if len(hit) > 1:
            shown = ", ".join(repr(f.source_name or f.id) for f in hit[:3]) + (", ..." if len(hit) > 3 else "")
            raise DataError(where, f"frame name {name!r} matches {len(hit)} frames ({shown}); give more of its path")
        raise DataError(where, f"unknown frame {name!r}{self.closest_text(name)}")

    def closest_text(self, name: str) -> str:
        """`` (closest: a, b, c)`` and, for a scene without recorded source names, what to do."""
        candidates = sorted({n for f in self.frames for n in (f.id, f.source_name) if n})
        close = difflib.get_close_matches(normalize(name), candidates, n=CLOSEST, cutoff=0.4)
        text = f" (closest: {', '.join(close)})" if close else ""
        if not self.recorded:
            text += ("; this scene records no source frame names (prepared before they were): re-run "
                     "`scrbench prepare` to match the dataset's own names")
        return text
