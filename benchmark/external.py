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
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np

from scrbench.benchmark.scoring.bootstrap import summarize_with_ci
from scrbench.benchmark.scoring.records import QueryResults
from scrbench.datasets.poses import invert_pose, pose_from, quaternion_to_matrix
from scrbench.datasets.scene import Frame, Scene, stack_poses
from scrbench.errors import DataError
from scrbench.files import iter_regular_lines
from scrbench.fingerprints import file_digest
from scrbench.methods.base import Estimate

FORMATS = ("auto", "ace", "csv")
CSV_POSE_COLUMNS = ("frame", "qw", "qx", "qy", "qz", "tx", "ty", "tz")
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
class PoseEntry:
    """One line of a poses file: where it stands (line number) and what it says, as the one
    estimate record (``frame_id`` is the name as written until it is matched to a query)."""

    line: int
    estimate: Estimate


@dataclass
class ImportedPoses:
    results: QueryResults
    summary: dict[str, float]
    missing: list[str] = field(default_factory=list)
    source: Path | None = None
    format: str = "ace"


def _where(path: Path, line: int) -> str:
    return f"{path}:{line}"


def _pose_from(q: Sequence[float], t: Sequence[float], path: Path, line: int) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if not (np.isfinite(q).all() and np.isfinite(t).all()):
        raise DataError(_where(path, line), "pose has infinite values")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
        raise DataError(_where(path, line), f"quaternion norm is {norm:.4g}, not 1 (expected qw qx qy qz)")
    return pose_from(quaternion_to_matrix(q), t)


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


def _numbers(fields: Sequence[str], path: Path, line: int, what: Sequence[str]) -> list[float]:
    out = []
    for name, text in zip(what, fields, strict=True):
        try:
            out.append(float(text))
        except ValueError:
            raise DataError(_where(path, line), f"{name} is not a number: {text!r}") from None
    return out


def read_ace_poses(path: Path | str, max_lines: int = MAX_LINES) -> list[PoseEntry]:
    """Entries of an ACE poses file, converted to camera-to-world."""
    path = Path(path)
    entries = []
    for line_no, raw in enumerate(_read_lines(path, max_lines), start=1):
        text = raw.strip()
        if not text or text.startswith("#"):
            continue
        fields = text.split()
        if len(fields) < 8:
            raise DataError(_where(path, line_no), f"expected 'name qw qx qy qz tx ty tz ...', got {len(fields)} "
                                                   "fields")
        q_t = _numbers(fields[1:8], path, line_no, ("qw", "qx", "qy", "qz", "tx", "ty", "tz"))
        inliers = 0
        if len(fields) >= 11 and fields[10].lstrip("+-").isdigit():  # an integer there is the inlier count
            inliers = _inliers(fields[10], path, line_no)
        if all(np.isnan(q_t)):  # a query the method failed on
            entries.append(PoseEntry(line_no, Estimate(fields[0], None, inliers)))
            continue
        if any(np.isnan(q_t)):
            raise DataError(_where(path, line_no), "pose is partly NaN (all 7 numbers NaN mark a failed query)")
        c2w = invert_pose(_pose_from(q_t[:4], q_t[4:], path, line_no))
        entries.append(PoseEntry(line_no, Estimate(fields[0], c2w, inliers)))
    return entries


def read_csv_poses(path: Path | str, max_lines: int = MAX_LINES) -> list[PoseEntry]:
    """Entries of a camera-to-world CSV (see the module docstring)."""
    path = Path(path)
    reader = csv.DictReader(_read_lines(path, max_lines))
    try:
        return _csv_entries(reader, path)
    except csv.Error as exc:
        raise DataError(_where(path, reader.line_num), f"malformed CSV: {exc}") from None


def _csv_entries(reader: csv.DictReader, path: Path) -> list[PoseEntry]:
    header = [h.strip() for h in (reader.fieldnames or [])]
    missing_cols = [c for c in CSV_POSE_COLUMNS if c not in header]
    if missing_cols:
        raise DataError(_where(path, 1), f"CSV header lacks column(s) {', '.join(missing_cols)} "
                                         f"(need {','.join(CSV_POSE_COLUMNS)})")
    reader.fieldnames = header
    entries = []
    for row in reader:
        line_no = reader.line_num
        if None in row:
            raise DataError(_where(path, line_no), "more fields than header columns")
        name = (row["frame"] or "").strip()
        if not name:
            raise DataError(_where(path, line_no), "empty frame name")
        fields = [(row[c] or "").strip() for c in CSV_POSE_COLUMNS[1:]]
        blank = [f == "" or f.lower() == "nan" for f in fields]
        failed = all(blank)
        if any(blank) and not failed:
            raise DataError(_where(path, line_no), "pose is partly empty/NaN (leave all 7 fields empty for a "
                                                   "failed query)")
        inliers, seconds = 0, 0.0
        if (row.get("inliers") or "").strip():
            inliers = _inliers(row["inliers"].strip(), path, line_no)
        if (row.get("seconds") or "").strip():
            seconds = _seconds(row["seconds"].strip(), path, line_no)
        if failed:
            entries.append(PoseEntry(line_no, Estimate(name, None, inliers, seconds)))
            continue
        q_t = _numbers(fields, path, line_no, CSV_POSE_COLUMNS[1:])
        pose = _pose_from(q_t[:4], q_t[4:], path, line_no)
        entries.append(PoseEntry(line_no, Estimate(name, pose, inliers, seconds)))
    return entries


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


def read_poses(path: Path | str, fmt: str = "auto", max_lines: int = MAX_LINES) -> tuple[list[PoseEntry], str]:
    """The entries of a poses file and its format (``fmt`` "auto": CSV by suffix or header)."""
    path = Path(path)
    if fmt not in FORMATS:
        raise DataError(path, f"unknown poses format {fmt!r}; use one of {', '.join(FORMATS)}")
    fmt = detect_format(path, max_lines) if fmt == "auto" else fmt
    reader = read_csv_poses if fmt == "csv" else read_ace_poses
    return reader(path, max_lines), fmt


class _FrameIndex:
    """Finds a query frame from a name as another tool wrote it (id, path, or stem)."""

    def __init__(self, scene: Scene):
        self.queries = list(scene.queries)
        self.by_id = {f.id: f for f in self.queries}
        self.by_stem: dict[str, list[Frame]] = {}
        for f in self.queries:
            for key in {PurePosixPath(f.id).stem, f.image.stem}:
                self.by_stem.setdefault(key, []).append(f)
        self.mapping_stems = {PurePosixPath(f.id).stem for f in scene.mapping} | {f.image.stem for f in scene.mapping}

    def find(self, name: str, where: str) -> Frame:
        if name in self.by_id:
            return self.by_id[name]
        posix = PurePosixPath(name.replace("\\", "/"))
        candidates = self.by_stem.get(posix.stem, [])
        if len(candidates) > 1:  # same stem in two folders: compare trailing path components
            tail = posix.with_suffix("").parts
            candidates = [f for f in candidates if f.image.with_suffix("").parts[-len(tail):] == tail]
        if len(candidates) == 1:
            return candidates[0]
        if len(candidates) > 1:
            raise DataError(where, f"frame name {name!r} matches {len(candidates)} queries; give its path")
        if posix.stem in self.mapping_stems:
            raise DataError(where, f"frame {name!r} is a mapping frame, not a query of this scene")
        raise DataError(where, f"unknown frame {name!r} (no query of this scene has that name)")


def match_entries(scene: Scene, entries: Sequence[PoseEntry], source: Path | str) -> tuple[QueryResults, list[str]]:
    """Align entries with the scene's queries; returns the record and the ids of the missing queries."""
    index = _FrameIndex(scene)
    matched: dict[str, PoseEntry] = {}
    for e in entries:
        where = _where(Path(source), e.line)
        frame = index.find(e.estimate.frame_id, where)
        if frame.id in matched:
            raise DataError(where, f"duplicate pose for frame {frame.id!r} (first on line {matched[frame.id].line})")
        matched[frame.id] = e
    estimates = [dataclasses.replace(e.estimate, frame_id=fid) for fid, e in matched.items()]
    results = QueryResults.from_estimates([f.id for f in index.queries], stack_poses(index.queries), estimates)
    return results, [f.id for f in index.queries if f.id not in matched]


def score_poses(scene: Scene, poses: Path | str, fmt: str = "auto", allow_empty: bool = False) -> ImportedPoses:
    """Read a poses file and score it against the scene's query ground truth (no store involved).
    A file without a single pose is refused unless ``allow_empty`` (then every query failed)."""
    entries, fmt = read_poses(poses, fmt, max_lines=LINES_PER_QUERY * len(scene.queries) + LINE_SLACK)
    if not entries and not allow_empty:
        raise DataError(poses, "holds no poses (an empty file?); with --allow-empty it is stored as a run in "
                               "which every query failed")
    results, missing = match_entries(scene, entries, poses)
    t, r = results.errors()
    return ImportedPoses(results, summarize_with_ci(t, r, results.seconds), missing, Path(poses), fmt)


def store_imported(store, scene: Scene, imported: ImportedPoses, method: str = "external",
                   suite: str = "external") -> int:
    """Record imported poses as a done run of ``method``. The configuration is the file's content hash,
    so importing the same file again is recognised (the existing run's id is returned)."""
    from scrbench.benchmark.store import new_run_record

    assert imported.source is not None
    digest = file_digest(imported.source)  # streamed: the file may be tens of megabytes
    now = time.time()
    run = new_run_record(
        suite=suite, method=method, family="external",
        config={"poses_file": str(imported.source.resolve()), "sha256": digest, "format": imported.format},
        config_hash=digest[:16], scene=scene.name, dataset=scene.dataset, seed=0, profile="external",
        device="external", backbone=None, started_at=now, finished_at=now, status="done",
        scene_path=None if scene.root is None else str(scene.root),
        extra={"n_missing": len(imported.missing), "missing": imported.missing[:100]},
        scene_fingerprint=_fingerprint(scene),
    )
    return store.record(run, imported.results, imported.summary)


def _fingerprint(scene: Scene) -> str:
    """The scene's content fingerprint when it is a folder in the ACE layout ("" otherwise)."""
    from scrbench.datasets.ace_layout import is_ace_layout
    from scrbench.datasets.fingerprint import scene_fingerprint

    return scene_fingerprint(scene.root) if scene.root is not None and is_ace_layout(scene.root) else ""
