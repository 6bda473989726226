"""Import poses estimated elsewhere, score them with the one scorer, and store them as a run.

Two formats:

**ACE poses file** (what ACE's ``test_ace.py`` writes), one query per line, whitespace-separated::

    name qw qx qy qz tx ty tz [r_err t_err inliers ...]

``(q, t)`` is the *world-to-camera* transform (rotation quaternion, w first; translation in metres).
``name`` may be a path (``test/rgb/seq1_frame00001.png``) or a stem; it is matched to the scene's
query frames by frame id, then by file stem (then by trailing path components where two queries
share a stem). Columns after the 7th are ignored except the 10th, read as the inlier count when it
is an integer (ACE writes ``r_err t_err inliers`` there). Blank lines and lines starting with ``#``
are skipped.

**CSV** (``.csv``), with a header row; columns::

    frame,qw,qx,qy,qz,tx,ty,tz[,inliers][,seconds]

``frame`` is matched like ``name`` above; ``(q, t)`` is the *camera-to-world* pose: ``q`` the
rotation of camera axes into the world (w first), ``t`` the camera centre in world coordinates
(metres), OpenCV camera axes (x right, y down, z forward). A row with empty or ``nan`` pose fields is
a query the method failed on. Other columns are ignored.

Both: a name that matches no query (or a mapping frame), a query named twice, a malformed line, a
quaternion whose norm is not 1 (within 1 %), seconds that are not a finite number >= 0 or an
inlier count outside 0..2^31-1 is an error naming the file and line. Queries the file does not
mention count as failures (``ImportedPoses.missing`` lists them; the command warns); a file that
mentions none is refused unless ``allow_empty`` (``scrbench score --allow-empty``) says it is meant.

Files are streamed line by line within limits (``MAX_POSES_BYTES``, ``MAX_LINE_BYTES``, and at most
``LINES_PER_QUERY`` lines per query of the scene, plus a little for headers and comments), so a
wrong file (a video, gigabytes of newlines) is refused with one line instead of filling the memory.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import math
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scrbench.benchmark.results.store import new_run_record
from scrbench.benchmark.scoring.bootstrap import summarize_with_ci
from scrbench.benchmark.scoring.dcre import DEFAULT_THRESHOLD_PX, dcre_summary, scene_dcre
from scrbench.benchmark.scoring.records import QueryResults
from scrbench.datasets.ace_layout import is_ace_layout
from scrbench.datasets.fingerprint import scene_fingerprint
from scrbench.datasets.frame_names import FrameIndex
from scrbench.datasets.poses import quaternions_to_matrices
from scrbench.datasets.scene import Scene, stack_poses
from scrbench.errors import DataError, ScrbenchError
from scrbench.files import iter_regular_lines
from scrbench.fingerprints import file_digest

FORMATS = ("auto", "ace", "csv")
CSV_POSE_COLUMNS = ("frame", "qw", "qx", "qy", "qz", "tx", "ty", "tz")
POSE_FIELDS = CSV_POSE_COLUMNS[1:]
QUAT_NORM_TOLERANCE = 0.01
#: Limits of a poses file: its size, one line's length, lines per query of the scene (+ slack for a
#: header and comments), and the lines of a file read without a scene.
MAX_POSES_BYTES = 64 << 20
MAX_LINE_BYTES = 64 << 10
LINES_PER_QUERY = 10
LINE_SLACK = 100
MAX_LINES = 10_000_000
MAX_INLIERS = 2**31 - 1


@dataclass
class PoseTable:
    """The lines of a poses file, column by column: line number, name as written, camera-to-world
    pose (all NaN for a failed query), inliers, seconds. Columns, not one object per line, because
    the 42 files of a dataset's published estimates hold 700,000 lines."""

    path: Path
    lines: list[int]
    names: list[str]
    c2w: np.ndarray
    inliers: np.ndarray
    seconds: np.ndarray

    def __len__(self) -> int:
        return len(self.lines)


@dataclass(frozen=True)
class DcreOptions:
    """DCRE with a score: the recall threshold in px at 640 px width and the pixel stride."""

    threshold_px: float = DEFAULT_THRESHOLD_PX
    stride: int = 1


@dataclass
class ImportedPoses:
    results: QueryResults
    summary: dict[str, float]
    missing: list[str] = field(default_factory=list)
    source: Path | None = None
    format: str = "ace"
    dcre: DcreOptions | None = None


def _where(path: Path, line: int) -> str:
    return f"{path}:{line}"


def _inliers(text: str, path: Path, line: int) -> int:
    """An inlier count: a whole number in 0..``MAX_INLIERS`` (a float that is one is accepted)."""
    try:
        value = float(text)
    except ValueError:
        raise DataError(_where(path, line), f"inliers is not a number: {text!r}") from None
    if not (math.isfinite(value) and value == int(value) and 0 <= value <= MAX_INLIERS):
        raise DataError(_where(path, line), f"inliers must be a whole number in 0..{MAX_INLIERS}, got {text!r}")
    return int(value)


def _seconds(text: str, path: Path, line: int) -> float:
    (value,) = _numbers([text], path, line, ("seconds",))
    if not (math.isfinite(value) and value >= 0):
        raise DataError(_where(path, line), f"seconds must be a finite number >= 0, got {text!r}")
    return value


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _refuse_spaced_name(fields: Sequence[str], path: Path, line: int) -> None:
    """A line whose second field is no number but whose seven numbers come after a few more words: a
    frame name with a space, which the ACE format (fields split on blanks) cannot hold. Said as such,
    instead of "qw is not a number"."""
    for k in range(2, len(fields) - 6):
        if all(_is_number(f) for f in fields[k:k + 7]):
            name = " ".join(fields[:k])
            raise DataError(_where(path, line), f"frame name {name!r} holds a space, and an ACE poses file splits "
                                                "fields on blanks; write the poses as CSV (frame,qw,qx,qy,qz,tx,"
                                                "ty,tz) instead")


def _numbers(fields: Sequence[str], path: Path, line: int, what: Sequence[str]) -> list[float]:
    out = []
    for name, text in zip(what, fields, strict=True):
        try:
            out.append(float(text))
        except ValueError:
            raise DataError(_where(path, line), f"{name} is not a number: {text!r}") from None
    return out


@dataclass
class _Rows:
    """The lines of a poses file as read, before their poses are converted all at once (one
    vectorised quaternion conversion per file instead of one per line: the 42 files of a dataset's
    published estimates hold 700,000 lines)."""

    path: Path
    lines: list[int] = field(default_factory=list)
    names: list[str] = field(default_factory=list)
    values: list[Sequence[str]] = field(default_factory=list)
    inliers: list[int] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)

    def add(self, line: int, name: str, values: Sequence[str], inliers: int = 0, seconds: float = 0.0) -> None:
        self.lines.append(line)
        self.names.append(name)
        self.values.append(values)
        self.inliers.append(inliers)
        self.seconds.append(seconds)

    def _array(self) -> np.ndarray:
        """The 7 pose numbers per line (NaN kept); a non-number is an error naming its line and column."""
        try:
            return np.array(self.values, dtype=np.float64).reshape(len(self.values), 7)
        except ValueError:
            for line, values in zip(self.lines, self.values, strict=True):
                _numbers(values, self.path, line, POSE_FIELDS)
            raise  # pragma: no cover (some line above is the culprit)

    def table(self, world_to_camera: bool, partial_message: str) -> PoseTable:
        """The lines as a table, poses camera-to-world; all 7 numbers NaN is a failed query."""
        q_t = self._array()
        nan = np.isnan(q_t)
        failed = nan.all(axis=1)
        for i in np.flatnonzero(nan.any(axis=1) & ~failed)[:1]:
            raise DataError(_where(self.path, self.lines[i]), partial_message)
        posed = np.flatnonzero(~failed)
        q, t = q_t[posed, :4], q_t[posed, 4:]
        for i in np.flatnonzero(~np.isfinite(q_t[posed]).all(axis=1))[:1]:
            raise DataError(_where(self.path, self.lines[posed[i]]), "pose has infinite values")
        norms = np.linalg.norm(q, axis=1)
        for i in np.flatnonzero(np.abs(norms - 1.0) > QUAT_NORM_TOLERANCE)[:1]:
            raise DataError(_where(self.path, self.lines[posed[i]]),
                            f"quaternion norm is {norms[i]:.4g}, not 1 (expected qw qx qy qz)")
        T = np.tile(np.eye(4), (len(posed), 1, 1))
        R = quaternions_to_matrices(q)
        if world_to_camera:  # p_cam = R p_world + t  ->  camera-to-world [R^T | -R^T t]
            T[:, :3, :3] = R.transpose(0, 2, 1)
            T[:, :3, 3] = -np.einsum("nji,nj->ni", R, t)
        else:
            T[:, :3, :3] = R
            T[:, :3, 3] = t
        c2w = np.full((len(self.lines), 4, 4), np.nan)
        c2w[posed] = T
        return PoseTable(self.path, self.lines, self.names, c2w, np.array(self.inliers, dtype=np.int64),
                         np.array(self.seconds, dtype=np.float64))


def read_ace_poses(path: Path | str, max_lines: int = MAX_LINES) -> PoseTable:
    """Entries of an ACE poses file, converted to camera-to-world."""
    path = Path(path)
    rows = _Rows(path)
    for line_no, raw in enumerate(_read_lines(path, max_lines), start=1):
        text = raw.strip()
        if not text or text.startswith("#"):
            continue
        fields = text.split()
        if len(fields) >= 9 and not _is_number(fields[1]):
            _refuse_spaced_name(fields, path, line_no)
        if len(fields) < 8:
            raise DataError(_where(path, line_no), f"expected 'name qw qx qy qz tx ty tz ...', got {len(fields)} "
                                                   "fields")
        inliers = 0
        if len(fields) >= 11 and fields[10].lstrip("+-").isdigit():  # an integer there is the inlier count
            inliers = _inliers(fields[10], path, line_no)
        rows.add(line_no, fields[0], fields[1:8], inliers)
    return rows.table(world_to_camera=True,
                        partial_message="pose is partly NaN (all 7 numbers NaN mark a failed query)")


def read_csv_poses(path: Path | str, max_lines: int = MAX_LINES) -> PoseTable:
    """Entries of a camera-to-world CSV (see the module docstring)."""
    path = Path(path)
    reader = csv.DictReader(_read_lines(path, max_lines))
    try:
        rows = _csv_rows(reader, path)
    except csv.Error as exc:
        raise DataError(_where(path, reader.line_num), f"malformed CSV: {exc}") from None
    return rows.table(world_to_camera=False, partial_message="pose is partly empty/NaN (leave all 7 fields "
                                                                "empty for a failed query)")


def _csv_rows(reader: csv.DictReader, path: Path) -> _Rows:
    header = [h.strip() for h in (reader.fieldnames or [])]
    missing_cols = [c for c in CSV_POSE_COLUMNS if c not in header]
    if missing_cols:
        raise DataError(_where(path, 1), f"CSV header lacks column(s) {', '.join(missing_cols)} "
                                         f"(need {','.join(CSV_POSE_COLUMNS)})")
    reader.fieldnames = header
    rows = _Rows(path)
    for row in reader:
        line_no = reader.line_num
        if None in row:
            raise DataError(_where(path, line_no), "more fields than header columns")
        name = (row["frame"] or "").strip()
        if not name:
            raise DataError(_where(path, line_no), "empty frame name")
        fields = [(row[c] or "").strip() or "nan" for c in CSV_POSE_COLUMNS[1:]]
        inliers, seconds = 0, 0.0
        if (row.get("inliers") or "").strip():
            inliers = _inliers(row["inliers"].strip(), path, line_no)
        if (row.get("seconds") or "").strip():
            seconds = _seconds(row["seconds"].strip(), path, line_no)
        rows.add(line_no, name, fields, inliers, seconds)
    return rows


def _read_lines(path: Path, max_lines: int = MAX_LINES):
    """The file's lines, streamed within the limits (a regular file only: a FIFO would block)."""
    if not path.exists() and not path.is_symlink():
        raise DataError(path, "poses file not found")
    return iter_regular_lines(path, max_bytes=MAX_POSES_BYTES, max_line=MAX_LINE_BYTES, max_lines=max_lines)


def detect_format(path: Path, max_lines: int = MAX_LINES) -> str:
    """The format of a poses file: csv for a .csv name or a first line (not blank, no comment) that is a CSV
    header, else ace."""
    if path.suffix.lower() == ".csv":
        return "csv"
    for raw in _read_lines(path, max_lines):
        text = raw.strip()
        if text and not text.startswith("#"):
            return "csv" if text.lower().startswith("frame,") else "ace"
    return "ace"


def read_poses(path: Path | str, fmt: str = "auto", max_lines: int = MAX_LINES) -> tuple[PoseTable, str]:
    """The lines of a poses file and its format (``fmt`` "auto": CSV by suffix or header)."""
    path = Path(path)
    if fmt not in FORMATS:
        raise DataError(path, f"unknown poses format {fmt!r}; use one of {', '.join(FORMATS)}")
    fmt = detect_format(path, max_lines) if fmt == "auto" else fmt
    reader = read_csv_poses if fmt == "csv" else read_ace_poses
    return reader(path, max_lines), fmt


def match_poses(scene: Scene, table: PoseTable,
                indexes: tuple[FrameIndex, FrameIndex] | None = None) -> tuple[QueryResults, list[str]]:
    """Align a file's lines with the scene's queries by the one naming rule (``datasets.frame_names``:
    prepared id or source name, with or without extension, ``/`` or ``\\``); returns the record and
    the ids of the missing queries. A name of a mapping frame, of no frame (the error shows the
    closest names), of two frames, or a second line for one query is a DataError naming the file and
    line. ``indexes`` (queries, mapping; ``scene_indexes``) are reused across the files of one scene."""
    queries, mapping = indexes or scene_indexes(scene)
    position = {f.id: i for i, f in enumerate(scene.queries)}
    first_line: dict[str, int] = {}
    rows = np.empty(len(table), dtype=np.int64)
    for k, (line, name) in enumerate(zip(table.lines, table.names, strict=True)):
        hit = queries.lookup(name)
        if len(hit) != 1:
            where = _where(table.path, line)
            if not hit and mapping.lookup(name):
                raise DataError(where, f"frame {name!r} is a mapping frame, not a query of this scene")
            queries.find(name, where)  # raises: ambiguous, or unknown with the closest names
        fid = hit[0].id
        if fid in first_line:
            raise DataError(_where(table.path, line),
                            f"duplicate pose for frame {fid!r} (first on line {first_line[fid]})")
        first_line[fid] = line
        rows[k] = position[fid]
    results = QueryResults.from_arrays([f.id for f in scene.queries], stack_poses(scene.queries), rows,
                                       table.c2w, table.inliers, table.seconds)
    return results, [f.id for f in scene.queries if f.id not in first_line]


def scene_indexes(scene: Scene) -> tuple[FrameIndex, FrameIndex]:
    """The name indexes (queries, mapping) of a scene, built once for all its poses files."""
    # a scene `scrbench prepare` wrote before source names were recorded: its errors say to prepare again
    recorded = any(f.source_name for f in scene.frames) or not scene.metadata.get("prepared_by")
    return (FrameIndex(scene.queries, recorded=recorded, where=scene.root),
            FrameIndex(scene.mapping, recorded=recorded, where=scene.root))


def score_poses(scene: Scene, poses: Path | str, fmt: str = "auto", allow_empty: bool = False,
                indexes: tuple[FrameIndex, FrameIndex] | None = None, dcre: DcreOptions | None = None,
                ) -> ImportedPoses:
    """Read a poses file and score it against the scene's query ground truth (no store involved).
    A file without a single pose is refused unless ``allow_empty`` (then every query failed).
    ``dcre`` adds the DCRE per query and its figures (``scoring.dcre``; the scene needs depth maps)."""
    table, fmt = read_poses(poses, fmt, max_lines=LINES_PER_QUERY * len(scene.queries) + LINE_SLACK)
    if not len(table) and not allow_empty:
        raise DataError(poses, "holds no poses (an empty file?); with --allow-empty it is stored as a run in "
                               "which every query failed")
    results, missing = match_poses(scene, table, indexes)
    t, r = results.errors()
    summary = summarize_with_ci(t, r, results.seconds, frame_ids=results.frame_ids)
    if dcre is not None:
        mean, top, widths = scene_dcre(scene, results, dcre.stride, where=poses)
        results = dataclasses.replace(results, dcre_mean_px=mean, dcre_max_px=top)
        summary.update(dcre_summary(mean, top, widths, dcre.threshold_px))
    return ImportedPoses(results, summary, missing, Path(poses), fmt, dcre)




def store_imported(store, scene: Scene, imported: ImportedPoses, method: str = "external",
                   suite: str = "external", fingerprint: str | None = None) -> int:
    """Record imported poses as a done run of ``method``. The configuration is the file's content hash,
    so importing the same file again is recognised (the existing run's id is returned). ``fingerprint``:
    the scene's (``scene_fingerprint``), when the caller stores many files of one scene (listing a
    scene of thousands of frames per file would cost more than scoring the file)."""

    assert imported.source is not None
    digest = file_digest(imported.source)  # streamed: the file may be tens of megabytes
    now = time.time()
    run = new_run_record(
        suite=suite, method=method, family="external",
        config={"poses_file": str(imported.source.resolve()), "sha256": digest, "format": imported.format,
                **({"dcre": dataclasses.asdict(imported.dcre)} if imported.dcre else {})},
        # the same file scored with DCRE is another configuration (it holds more per query)
        config_hash=digest[:16] if imported.dcre is None else
        hashlib.sha256(f"{digest} {imported.dcre}".encode()).hexdigest()[:16],
        scene=scene.name, dataset=scene.dataset, seed=0, profile="external",
        device="external", backbone=None,
        started_at=now, finished_at=now, status="done",
        scene_path=None if scene.root is None else str(scene.root),
        extra={"n_missing": len(imported.missing), "missing": imported.missing[:100],
               "gt_source": scene.metadata.get("gt_source")},
        scene_fingerprint=scene_fingerprint_of(scene) if fingerprint is None else fingerprint,
    )
    return store.record(run, imported.results, imported.summary)


def scene_fingerprint_of(scene: Scene) -> str:
    """The scene's content fingerprint when it is a folder in the ACE layout ("" otherwise)."""

    return scene_fingerprint(scene.root) if scene.root is not None and is_ace_layout(scene.root) else ""


# -- many files at once: the method (and scene) from each file's name -------------------------------------

FIELDS = ("scene", "method")


class NamePattern:
    """A file-name pattern such as ``{scene}_{method}.txt``: ``{method}`` takes the method's name from
    each file's name, ``{scene}`` says which scene the file belongs to (one of the scenes given: their
    store name or the dataset's own scene name, ``dataset_scene`` in scene.json, longest first, so
    ``apt1_kitchen_dsac_rgb.txt`` is scene ``apt1_kitchen`` and method ``dsac_rgb``). Any other text
    is literal; ``*`` matches anything.

    Matched without a regular expression: ``*`` as ``.*`` and ``{method}`` as ``.+`` made a
    backtracking regex that took minutes on a pattern of many ``*`` and a name it does not match.
    ``_match`` decides by dynamic programming over (piece of the pattern, position in the name), so
    the work is at most pieces x (name length + 1) steps whatever the pattern; where several splits
    fit, the method is the one the regex chose (each wildcard, first to last, as long as the rest
    still fits). ``steps`` counts the work of the last ``match``."""

    def __init__(self, pattern: str):
        self.pattern = pattern
        parts = re.split(r"(\{[^{}]*\})", pattern)
        fields = [p[1:-1] for p in parts if p.startswith("{") and p.endswith("}")]
        unknown = sorted(set(fields) - set(FIELDS))
        if unknown:
            raise ScrbenchError(f"--method-from {pattern!r}: unknown field {{{unknown[0]}}} (use {{scene}} and "
                                "{method})")
        if fields.count("method") != 1 or fields.count("scene") > 1:
            raise ScrbenchError(f"--method-from {pattern!r}: needs {{method}} once (and {{scene}} at most once)")
        self.has_scene = "scene" in fields
        self._parts = parts
        self.steps = 0

    def _pieces(self, scene: str | None) -> list[tuple[str, str]]:
        """The pattern for one scene as pieces: ("text", literal), ("any", "") for ``*`` (zero or more
        characters), ("method", "") for ``{method}`` (one or more); adjacent literals joined."""
        pieces: list[tuple[str, str]] = []

        def literal(text: str) -> None:
            if not text:
                return
            if pieces and pieces[-1][0] == "text":
                pieces[-1] = ("text", pieces[-1][1] + text)
            else:
                pieces.append(("text", text))

        for part in self._parts:
            if part == "{method}":
                pieces.append(("method", ""))
            elif part == "{scene}":
                literal(scene or "")
            else:
                for i, text in enumerate(part.split("*")):
                    if i:
                        pieces.append(("any", ""))
                    literal(text)
        return pieces

    def _match(self, pieces: list[tuple[str, str]], name: str) -> str | None:
        """The method a whole name gives under ``pieces`` (None: no match)."""
        n = len(name)
        # fits[i][k]: pieces[i:] match name[k:] exactly; filled from the last piece back
        fits: list[list[bool]] = [[False] * (n + 1) for _ in range(len(pieces) + 1)]
        fits[-1][n] = True
        for i in range(len(pieces) - 1, -1, -1):
            kind, text = pieces[i]
            here, after = fits[i], fits[i + 1]
            if kind == "text":
                for k in range(n - len(text) + 1):
                    here[k] = after[k + len(text)] and name.startswith(text, k)
            else:  # "any" ends anywhere from k on, "method" from k + 1 on: a running "or" from the right
                reach = False
                for k in range(n, -1, -1):
                    if kind == "any":
                        reach = reach or after[k]
                        here[k] = reach
                    else:
                        here[k] = reach
                        reach = reach or after[k]
            self.steps += n + 1
        if not fits[0][0]:
            return None
        # walk: each wildcard as long as the rest still fits (the regex's greedy choice)
        k, method = 0, None
        for i, (kind, text) in enumerate(pieces):
            if kind == "text":
                k += len(text)
                continue
            end = n
            while not fits[i + 1][end]:
                end -= 1
            self.steps += n - end + 1
            if kind == "method":
                method = name[k:end]
            k = end
        return method

    def match(self, file_name: str, scenes: dict[str, str]) -> tuple[str, str] | None:
        """(scene key, method) for a file name, or None when it does not match. ``scenes`` maps each
        name ``{scene}`` may take to the scene it stands for."""
        self.steps = 0
        candidates = sorted(scenes, key=len, reverse=True) if self.has_scene else [None]
        for alias in candidates:
            method = self._match(self._pieces(alias), file_name)
            if method:
                return (scenes[alias] if alias is not None else ""), method
        return None
