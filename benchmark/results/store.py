"""The results store: one SQLite file holding every run, its per-query estimates and its summary.

Why SQLite: one file that several processes (a process pool, SLURM jobs on a shared disk) can write to
at once, with transactions so that an interrupted run leaves nothing half-written. WAL mode lets
readers (``scrbench tables``) proceed while a runner writes; ``busy_timeout`` makes concurrent
writers queue instead of failing; every write is one ``BEGIN IMMEDIATE`` transaction, taken before
the first read so two writers never deadlock on a lock upgrade.

Tables (schema version ``SCHEMA_VERSION``, kept in ``meta``):

- ``runs``: one row per run (suite, method, family, config JSON and its hash, scene, dataset, seed,
  profile, code version, device, host, backbone, start/end, status "done"/"failed", error,
  mapping seconds, model bytes, scene path, scene fingerprint, extra JSON). Among *done* runs the
  key (suite, method, config_hash, scene, scene_fingerprint, seed) is unique (a partial unique
  index): a cached run belongs to the scene's content, not to its name. The fingerprint is ''
  for runs recorded before fingerprints were (schema version 1) and for runs without a scene.
- ``queries``: per run and query: frame id, estimated and ground-truth camera-to-world poses
  (float64 little-endian, row-major: the top 3 rows, 12 numbers, where the last row is exactly
  0 0 0 1, as for every rigid pose, else all 16; NULL estimate = failed; schema version 3 and
  before always wrote 16, and those blobs read as they are), translation/rotation error, inliers,
  seconds, and the DCRE (mean and max dense correspondence reprojection error in px,
  ``scoring.dcre``; NULL where it was not computed, +inf for a failed query; added by schema
  version 3). This table is the one copy of per-query results: every command that shows a
  query's figure reads it here.
- ``summaries``: per run, ``key -> value`` (``median_t_cm``, ``recall_5cm_5deg_pct``, ...). Key-value,
  not fixed columns, so a suite that registers a threshold, or ``scrbench bench`` storing its timing
  figures, needs no schema change.
- ``derived``: results computed from runs, ``key -> value`` (a blob) and when it was stored: the
  bootstrap samples of ``scrbench tables`` / ``claims`` (``presentation.claims.PairSamples``), so that
  a second call on an unchanged store reads them instead of resampling (bit for bit the same). A key
  is a hash of everything the value depends on: the runs' ids (a run's rows are never updated, and
  ``AUTOINCREMENT`` never gives an id twice, so an id names one content within its file), the
  settings and the code that computes it; a new or replaced run has a new id, so a stale value is
  never looked up. A cache, not a copy of ``queries``: it can be emptied at any time. Written best
  effort (``store_derived``): a read-only store, or one whose lock another writer holds, just does
  not keep the value. Also ``tables``' files (``presentation.tables.export.write_kept_store_tables``),
  one entry per set of options, replaced when the store changes. Bounded: beyond
  ``DERIVED_MAX_BYTES`` the oldest entries are deleted (a stale key is never read again, so without
  a bound replaced runs would leave their samples behind for ever). Added by schema version 5.

Indexes, for the lookups the commands make: runs by (suite, method, config_hash, scene, seed)
(the runner's cache, ``--suite``), by (method, scene, seed) (``history``, ``--method``) and by
(scene, seed) (``--scene``); a run's queries and summaries by their primary keys (run_id, idx) and
(run_id, key). Settings (``PRAGMA``) of a writable connection: ``journal_mode = WAL`` (readers
never wait for the writer), ``synchronous = NORMAL`` (WAL's safe setting: a power cut may lose
the last commits, never corrupt the file), ``foreign_keys = ON`` (deleting a run deletes its
queries and summaries), ``busy_timeout`` 60 s (writers queue). Size, measured on a synthetic store
of 1,000 runs x 2,000 queries (docs/performance.md): about 290 bytes per query, 192 of them the
two poses.

Opening checks the file without writing to it: its header and length (a truncated file is
corrupt), the schema version, and SQLite's ``quick_check``: of the whole file up to
``FULL_CHECK_BYTES``, of the tables other than ``queries`` beyond (a full check reads every page:
2 s for a 700 MB store, which would be most of ``scrbench runs``); a damaged page of
``queries`` in a larger store is reported (``corrupt``, one line) by the read that meets it.

Opening a file that is not a SQLite database, is corrupt, is some other program's database, or has
a newer schema version raises ``StoreError`` naming the file, without writing to it. An older schema
is migrated in place, in one transaction, on the first writable open that allows it (``migrate``: the
commands that record runs, and ``migrate_store``, which keeps a backup); the commands that only read
open it with ``migrate=False`` and read it as it is, read-only (``open_for_reading``).

A store that cannot be written (its file or folder is read-only) opens read-only: every reading
works (WAL needs a writable folder for its shared-memory file, so such a store is opened
``immutable``), and a write raises ``StoreError`` saying "read-only". Write failures say what went
wrong, as ``StoreError.cause``: ``locked`` (another process held the lock past the busy timeout
and the retries), ``read-only``, ``disk full``, ``corrupt``, or ``I/O error``. A lock that is
still held after the busy timeout is retried a few times with backoff before it is reported.
"""

from __future__ import annotations

import errno
import itertools
import json
import math
import os
import socket
import sqlite3
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from scrbench.benchmark.results.harness import EXTRA_KEY, harness_info
from scrbench.errors import ScrbenchError
from scrbench.faults import fault_point
from scrbench.files import note_input
from scrbench.version import __version__

if TYPE_CHECKING:
    import numpy as np
    import pandas as pd

    from scrbench.benchmark.scoring.records import QueryResults

# NumPy and pandas are imported by the functions that use them (``import numpy as np`` in the
# body): ``scrbench runs`` reads its listing with sqlite3 alone (``run_rows``), and pandas' import
# (0.5-0.9 CPU s) would be most of its start-up.

SCHEMA_VERSION = 5
#: Stores up to this size are checked whole (``PRAGMA quick_check``) on opening; larger ones have
#: their small tables checked (see the module docstring).
FULL_CHECK_BYTES = 64 * 2**20
_SQLITE_MAGIC = b"SQLite format 3\x00"
_BUSY_TIMEOUT_MS = 60_000
#: Seconds to wait before each new attempt of a write that found the store locked past the busy
#: timeout (a long ``scrbench tables`` reading on a slow disk, a stuck writer on NFS).
_LOCK_RETRY_S = (1.0, 5.0, 20.0)
T = TypeVar("T")
_INT64_MAX = 2**63 - 1
_RUN_FILTERS = ("run_id", "suite", "method", "family", "scene", "dataset", "status", "config_hash", "seed", "profile")

_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE runs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    suite TEXT NOT NULL, method TEXT NOT NULL, family TEXT NOT NULL,
    config TEXT NOT NULL, config_hash TEXT NOT NULL,
    scene TEXT NOT NULL, dataset TEXT NOT NULL, seed INTEGER NOT NULL,
    profile TEXT NOT NULL, code_version TEXT NOT NULL, device TEXT NOT NULL, host TEXT NOT NULL,
    backbone TEXT, started_at REAL NOT NULL, finished_at REAL NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('done', 'failed')), error TEXT,
    mapping_s REAL, model_bytes INTEGER, scene_path TEXT, extra TEXT NOT NULL DEFAULT '{}',
    scene_fingerprint TEXT NOT NULL DEFAULT ''
);
CREATE UNIQUE INDEX runs_done_key ON runs (suite, method, config_hash, scene, scene_fingerprint, seed)
    WHERE status = 'done';
CREATE INDEX runs_key ON runs (suite, method, config_hash, scene, seed);
CREATE INDEX runs_method_scene ON runs (method, scene, seed);
CREATE INDEX runs_scene ON runs (scene, seed);
CREATE TABLE queries (
    run_id INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
    idx INTEGER NOT NULL, frame_id TEXT NOT NULL,
    est_c2w BLOB, gt_c2w BLOB NOT NULL,
    t_err_m REAL, r_err_deg REAL, inliers INTEGER NOT NULL, seconds REAL NOT NULL,
    dcre_mean_px REAL, dcre_max_px REAL,
    PRIMARY KEY (run_id, idx)
);
CREATE TABLE summaries (
    run_id INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
    key TEXT NOT NULL, value REAL,
    PRIMARY KEY (run_id, key)
);
CREATE TABLE derived (key TEXT PRIMARY KEY, value BLOB NOT NULL, created_at REAL NOT NULL);
"""


#: Migrations from schema version N to N + 1 (run in one transaction, with the version update).
_MIGRATIONS: dict[int, tuple[str, ...]] = {
    1: ("ALTER TABLE runs ADD COLUMN scene_fingerprint TEXT NOT NULL DEFAULT ''",
        "DROP INDEX runs_done_key",
        "CREATE UNIQUE INDEX runs_done_key ON runs (suite, method, config_hash, scene, scene_fingerprint, seed) "
        "WHERE status = 'done'"),
    # DCRE per query (NULL: not computed, as for every run stored before)
    2: ("ALTER TABLE queries ADD COLUMN dcre_mean_px REAL",
        "ALTER TABLE queries ADD COLUMN dcre_max_px REAL"),
    # run lookups by method/scene; poses of rigid transforms as 12 numbers (older 16-number blobs
    # stay as they are and read as before: nothing is rewritten)
    3: ("CREATE INDEX IF NOT EXISTS runs_method_scene ON runs (method, scene, seed)",
        "CREATE INDEX IF NOT EXISTS runs_scene ON runs (scene, seed)"),
    # results derived from runs (bootstrap samples), kept by a content key (``derived``)
    4: ("CREATE TABLE IF NOT EXISTS derived (key TEXT PRIMARY KEY, value BLOB NOT NULL, created_at REAL NOT NULL)",),
}
#: What each migration changes, said by ``scrbench migrate`` and by a writing command that migrates.
MIGRATION_NOTES: dict[int, str] = {
    1: "runs gain scene_fingerprint (done runs unique per scene content)",
    2: "queries gain dcre_mean_px and dcre_max_px (NULL for the runs stored before)",
    3: "runs gain indexes by (method, scene, seed) and (scene, seed)",
    4: "a derived table (kept bootstrap samples, a cache)",
}
#: How long a best-effort write of a derived result waits for another writer's lock, in ms (the
#: result is only a cache: a reader never queues behind a runner for it).
_DERIVED_TIMEOUT_MS = 200
#: The most bytes of derived results a store keeps (``ResultStore.store_derived``): 40 times what
#: ``tables`` and ``compare`` keep for a store of 1,000 runs x 2,000 queries (7.3 MB); the oldest go
#: first, and an entry deleted is only computed again.
DERIVED_MAX_BYTES = 256 * 2**20
#: The DCRE columns of ``queries`` (schema version 3; ``QueryResults.dcre_mean_px`` / ``dcre_max_px``).
_DCRE_COLUMNS = ("dcre_mean_px", "dcre_max_px")


class StoreError(ScrbenchError):
    """The results database cannot be used (not a database, corrupt, newer schema, bad record).

    ``cause`` says why when SQLite or the file system said: ``locked``, ``read-only``, ``disk full``,
    ``corrupt``, ``I/O error`` (None for the other problems)."""

    def __init__(self, message: str, cause: str | None = None):
        super().__init__(message)
        self.cause = cause


_SQLITE_CAUSES = {"SQLITE_BUSY": "locked", "SQLITE_LOCKED": "locked", "SQLITE_READONLY": "read-only",
                  "SQLITE_PERM": "read-only", "SQLITE_FULL": "disk full", "SQLITE_CORRUPT": "corrupt",
                  "SQLITE_NOTADB": "corrupt", "SQLITE_IOERR": "I/O error", "SQLITE_CANTOPEN": "cannot open"}
_OS_CAUSES = {errno.ENOSPC: "disk full", errno.EDQUOT: "disk full", errno.EROFS: "read-only",
              errno.EACCES: "read-only", errno.EPERM: "read-only"}
_CAUSE_TEXT = {
    "locked": "is locked by another process (waited past the busy timeout and retries)",
    "read-only": "is read-only (the file or its folder cannot be written)",
    "disk full": "cannot grow: the disk is full",
    "corrupt": "is corrupt",
    "I/O error": "cannot be read or written (I/O error)",
    "cannot open": "cannot be opened",
}


def failure_cause(exc: BaseException) -> str | None:
    """``locked``, ``read-only``, ``disk full``, ``corrupt``, ``I/O error``, ``cannot open``, or None:
    what a SQLite or OS error says about the store."""
    if isinstance(exc, OSError):
        return _OS_CAUSES.get(exc.errno or 0, "I/O error")
    name = getattr(exc, "sqlite_errorname", "") or ""
    for prefix, cause in _SQLITE_CAUSES.items():
        if name == prefix or name.startswith(prefix + "_"):
            return cause
    text = str(exc).lower()  # older SQLite bindings give only the message
    for needle, cause in (("locked", "locked"), ("readonly", "read-only"), ("read-only", "read-only"),
                          ("disk is full", "disk full"), ("malformed", "corrupt"), ("not a database", "corrupt"),
                          ("disk i/o", "I/O error"), ("unable to open", "cannot open")):
        if needle in text:
            return cause
    return None

@dataclass
class RunRecord:
    """What the runner knows about one job (method x scene x seed) besides its per-query results."""

    suite: str
    method: str
    family: str
    config: dict
    config_hash: str
    scene: str
    dataset: str
    seed: int
    profile: str
    code_version: str
    device: str
    host: str
    backbone: str | None
    started_at: float
    finished_at: float
    status: str
    error: str | None = None
    mapping_s: float | None = None
    model_bytes: int | None = None
    scene_path: str | None = None
    extra: dict = field(default_factory=dict)
    scene_fingerprint: str = ""

    @property
    def key(self) -> tuple[str, str, str, str, str, int]:
        """What makes a done run unique: the job (suite, method, configuration, scene, seed) and the
        content of the scene it ran on."""
        return (self.suite, self.method, self.config_hash, self.scene, self.scene_fingerprint or "", int(self.seed))


def this_host() -> str:
    """The one name of this machine every record carries (the runner, imports and ``bench`` alike)."""
    return socket.gethostname()


def new_run_record(*, extra: dict | None = None, **fields: Any) -> RunRecord:
    """A ``RunRecord`` made here: this harness's version, this host, and the harness's facts (its
    code's commit, ``harness.EXTRA_KEY`` in ``extra``) filled in, so that every writer of runs (the
    runner, ``import``, ``bench``) records them alike; ``fields`` are the record's other fields."""

    return RunRecord(code_version=__version__, host=this_host(), extra={**(extra or {}), EXTRA_KEY: harness_info()},
                     **fields)


_RIGID_ROW = (0.0, 0.0, 0.0, 1.0)  # the last row of a rigid pose
_POSE_BYTES = {12 * 8: 3, 16 * 8: 4}  # blob length -> rows stored


def _pose_blobs(T: np.ndarray) -> list[bytes | None]:
    """Each pose of an (N, 4, 4) stack as little-endian float64 (None for a failed, non-finite one):
    its top 3 rows where the last row is exactly 0 0 0 1 (bit for bit what it was, 96 bytes instead
    of 128), else all 16 numbers; the tests and the byte order done once for the stack, not per row."""
    import numpy as np
    stack = np.ascontiguousarray(T, dtype="<f8")
    finite = np.isfinite(stack).all(axis=(1, 2)).tolist()
    rigid = (stack[:, 3] == _RIGID_ROW).all(axis=1).tolist()
    top = np.ascontiguousarray(stack[:, :3])
    return [None if not ok else (short.tobytes() if r else pose.tobytes())
            for pose, short, ok, r in zip(stack, top, finite, rigid, strict=True)]


def _blob_pose(b: bytes | None) -> np.ndarray:
    """A stored pose as 4x4 (NaN for a failed one, NULL); a blob of another length than 12 or 16
    float64 raises ``ValueError`` (the store names itself in the caller's error)."""
    import numpy as np
    if b is None:
        return np.full((4, 4), np.nan)
    rows = _POSE_BYTES.get(len(b))
    if rows is None:
        raise ValueError(f"a stored pose of {len(b)} bytes (12 or 16 float64 expected)")
    if rows == 4:
        return np.frombuffer(b, dtype="<f8").reshape(4, 4).copy()
    pose = np.empty((4, 4))
    pose[:3] = np.frombuffer(b, dtype="<f8").reshape(3, 4)
    pose[3] = _RIGID_ROW
    return pose


def _finite_or_none(x: Any) -> float | None:
    """SQLite stores NaN as NULL anyway; saying so explicitly keeps infinities (failed medians) intact."""
    if x is None:
        return None
    x = float(x)
    return None if math.isnan(x) else x


#: What each column of ``runs`` holds: (Python types sqlite3 returns for it, whether NULL is allowed);
#: config and extra are also JSON objects. A column not named here (a later version's) is not checked.
_RUN_COLUMNS: dict[str, tuple[tuple[type, ...], bool]] = {
    **dict.fromkeys(("run_id", "seed"), ((int,), False)),
    **dict.fromkeys(("suite", "method", "family", "config", "config_hash", "scene", "dataset", "profile",
                     "code_version", "device", "host", "status", "extra", "scene_fingerprint"), ((str,), False)),
    **dict.fromkeys(("backbone", "error", "scene_path"), ((str,), True)),
    **dict.fromkeys(("started_at", "finished_at"), ((int, float), False)),
    "mapping_s": ((int, float), True),
    "model_bytes": ((int,), True),
}
_NUMBER_OR_NULL: frozenset[type] = frozenset({float, int, type(None)})
#: What sqlite3 may return for each column of ``queries`` (``ResultStore._check_query_columns``).
_QUERY_KINDS: dict[str, frozenset[type]] = {
    "frame_id": frozenset({str}), "est_c2w": frozenset({bytes, type(None)}), "gt_c2w": frozenset({bytes, type(None)}),
    "t_err_m": _NUMBER_OR_NULL, "r_err_deg": _NUMBER_OR_NULL, "inliers": frozenset({int}),
    "seconds": frozenset({float, int}), "dcre_mean_px": _NUMBER_OR_NULL, "dcre_max_px": _NUMBER_OR_NULL,
}
#: The longest stored value a warning shows (its start).
_SHOWN_CHARS = 40


def _sql_kind(value: Any) -> str:
    """The SQLite storage class of a value sqlite3 returned: what a message says a column holds."""
    return {type(None): "NULL", int: "INTEGER", float: "REAL", str: "TEXT", bytes: "BLOB"}.get(type(value), "a value")


def _shown(value: Any) -> str:
    """A stored value for a one-line message: its repr (control characters escaped), cut short."""
    text = repr(value)
    return text if len(text) <= _SHOWN_CHARS else text[:_SHOWN_CHARS] + "..."


def _is_number(value: Any, nullable: bool) -> bool:
    return (value is None and nullable) or (isinstance(value, (int, float)) and not isinstance(value, bool))


def _run_row_problem(row: dict[str, Any], parse_json: bool) -> str | None:
    """What is wrong with a ``runs`` row as sqlite3 returned it (None: nothing); with ``parse_json``
    its config and extra are replaced by the dicts they hold."""
    for column, (kinds, nullable) in _RUN_COLUMNS.items():
        value = row.get(column)
        if column not in row or (value is None and nullable):
            continue
        if not isinstance(value, kinds):
            wanted = "a number" if float in kinds else ("an integer" if int in kinds else "text")
            return f"column {column} holds {_sql_kind(value)} {_shown(value)}, not {wanted}"
    for column in ("config", "extra"):
        try:
            parsed = json.loads(row[column])
        except (ValueError, RecursionError) as exc:
            return f"column {column} is not JSON ({str(exc).splitlines()[0][:80]})"
        if not isinstance(parsed, dict):
            return f"column {column} holds JSON {type(parsed).__name__}, not an object"
        if parse_json:
            row[column] = parsed
    return None


def _writable(path: Path) -> bool:
    """Whether this process may write ``path`` (a file: it and its folder, for the WAL files)."""
    folder = path if path.is_dir() else path.parent
    return os.access(folder, os.W_OK) and (path.is_dir() or not path.exists() or os.access(path, os.W_OK))


def _disk_full(folder: Path) -> bool:
    """Whether the file system holding ``folder`` has (next to) no space left for this process."""
    try:
        st = os.statvfs(folder)
    except (OSError, AttributeError):  # AttributeError: no statvfs (not POSIX)
        return False
    return st.f_bavail * st.f_frsize < 64 * 1024


def _read_only_uri(path: Path) -> str:
    """A SQLite URI that reads ``path`` without writing anything: ``mode=ro``, plus ``immutable=1``
    where the folder is not writable (WAL would need to create its shared-memory file there; nobody
    can write the store then, so treating it as unchanging is safe). An immutable store is read
    without its WAL file, so a WAL holding runs not yet merged into the store is read through its
    shared-memory file when that exists, and refused (one line) when it does not."""
    uri = path.resolve().as_uri() + "?mode=ro"
    if _writable(path.parent):
        return uri
    wal, shm = Path(f"{path}-wal"), Path(f"{path}-shm")
    if wal.is_file() and wal.stat().st_size > 0:
        if shm.is_file():
            return uri
        raise StoreError(f"{path}: results database has runs in its WAL file not yet merged into it, and its "
                         "folder is read-only; open it once where it can be written", "read-only")
    return uri + "&immutable=1"


def _check_record_values(path: Path, run: RunRecord, results: QueryResults | None) -> None:
    """What SQLite would refuse with an exception naming no run (NOT NULL seconds, 64-bit inliers):
    refused with one line naming the run and the query instead."""
    if results is None:
        return
    import numpy as np

    bad = ~np.isfinite(results.seconds) | (results.seconds < 0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise StoreError(f"{path}: run {run.method} @ {run.scene}: query {results.frame_ids[i]!r} has seconds "
                         f"{results.seconds[i]!r} (must be finite and >= 0)")
    bad = (results.inliers < 0) | (results.inliers > _INT64_MAX)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise StoreError(f"{path}: run {run.method} @ {run.scene}: query {results.frame_ids[i]!r} has "
                         f"{results.inliers[i]} inliers (must be >= 0)")


def _plain(value: Any) -> Any:
    """A NumPy scalar as the Python scalar sqlite3 binds (NumPy is not imported to ask: without
    it loaded, no value is one)."""
    numpy = sys.modules.get("numpy")
    return value.item() if numpy is not None and isinstance(value, numpy.generic) else value


def _run_where(filters: dict[str, Any]) -> tuple[str, list[Any]]:
    """The ``WHERE`` clause (with its leading space; '' for no filter) and parameters of the run
    filters of ``ResultStore.runs``: equality, a list or tuple meaning "any of these"."""
    unknown = sorted(set(filters) - set(_RUN_FILTERS))
    if unknown:
        raise StoreError(f"unknown run filter(s) {', '.join(unknown)}; known: {', '.join(_RUN_FILTERS)}")
    where, params = [], []
    for name, value in filters.items():
        if value is None:
            continue
        value = _plain(value)
        name = "id" if name == "run_id" else name  # the column's name in SQL
        if isinstance(value, (list, tuple, set)):
            values = [_plain(v) for v in value]
            if not values:
                where.append("0")
                continue
            where.append(f"{name} IN ({', '.join('?' * len(values))})")
            params.extend(values)
        else:
            where.append(f"{name} = ?")
            params.append(value)
    return (" WHERE " + " AND ".join(where) if where else ""), params


def open_for_writing(path: Path | str) -> None:
    """Create the store at ``path`` or check that the existing one can take new runs (one line naming
    the cause otherwise: read-only, locked, corrupt, newer schema): what ``scrbench run`` asks before
    it trains anything."""
    with ResultStore(path) as store:
        if store.readonly:
            raise StoreError(f"{store.path}: results database {_CAUSE_TEXT['read-only']}; a suite cannot record "
                             "its runs there (give another --store)", "read-only")


def migration_changes(version: int) -> list[str]:
    """What migrating a store of schema ``version`` to today's changes, one phrase per step."""
    return [MIGRATION_NOTES.get(step, f"schema step {step} -> {step + 1}") for step in range(version, SCHEMA_VERSION)]


def open_for_reading(path: Path | str) -> ResultStore:
    """The store as a command that only reads opens it (``runs``, ``tables``, ``compare``, ``claims``,
    ``history``, ``export``, ``report``, ...): never created, never migrated (an older schema is
    read as it is, read-only, and keeps no derived results), writable only for the derived cache
    when its schema is today's."""
    return ResultStore(path, migrate=False)


@dataclass(frozen=True)
class Migration:
    """What ``migrate_store`` did: the versions, the backup it kept (None: nothing to migrate), and
    the changes (``MIGRATION_NOTES``)."""

    path: Path
    from_version: int
    to_version: int
    backup: Path | None
    changes: tuple[str, ...]


def _backup_path(path: Path, version: int) -> Path:
    """A name beside ``path`` that no file holds: ``F.schema<version>.bak``, then ``.1.bak``, ..."""
    for n in itertools.count():
        candidate = path.with_name(f"{path.name}.schema{version}{'' if n == 0 else f'.{n}'}.bak")
        if not os.path.lexists(candidate):
            return candidate
    raise AssertionError("unreachable")  # pragma: no cover


def migrate_store(path: Path | str) -> Migration:
    """Migrate the store at ``path`` to today's schema, after copying it whole (its WAL's runs
    included, through SQLite's backup API) to a backup beside it; a store already of today's
    schema is left alone. Refused with one line (``StoreError``) when the store cannot be read or
    written (nothing changed then)."""
    path = Path(path)
    with open_for_reading(path) as old:
        version = old._version
        if version == SCHEMA_VERSION:
            return Migration(path, version, version, None, ())
        if not _writable(path):
            raise StoreError(f"{path}: results database {_CAUSE_TEXT['read-only']}; cannot migrate it", "read-only")
        backup = _backup_path(path, version)
        partial = backup.with_name(backup.name + ".partial")
        try:
            copy = sqlite3.connect(partial)
            try:
                old._conn.backup(copy)
            finally:
                copy.close()
            os.replace(partial, backup)
        except (sqlite3.Error, OSError) as exc:
            with suppress(OSError):
                partial.unlink()
            raise old._error(exc, f"cannot write the backup {backup.name}") from None
    with ResultStore(path, announce=False) as store:
        if store.migrated_from is None and store._version != SCHEMA_VERSION:  # pragma: no cover - guarded above
            raise StoreError(f"{path}: results database was not migrated")
    return Migration(path, version, SCHEMA_VERSION, backup, tuple(migration_changes(version)))


class ResultStore:
    """Create or open a results database. Use as a context manager, or call ``close``.

    ``readonly``: True opens for reading only (never creates, migrates or writes); None (default)
    does so by itself when the existing file or its folder is not writable.

    ``migrate``: whether an older schema is migrated in place (what a command that records runs
    needs; said on stderr unless ``announce`` is False). False opens an older store read-only, to be
    read as it is: the store of a team sharing it across versions stays readable by the version that
    wrote it (``open_for_reading``, what the commands that only read use). A store of today's schema
    opens writable either way, so a reader may still keep derived results in it."""

    def __init__(self, path: Path | str, readonly: bool | None = None, *, migrate: bool = True,
                 announce: bool = True):
        self.path = Path(path)
        self._db: sqlite3.Connection | None = None
        self._derived_trimmed = False
        self._announce = announce
        self._warned: set[Any] = set()
        #: The schema version this open migrated the store from (None: it did not migrate it).
        self.migrated_from: int | None = None
        for suffix in ("", "-wal", "-shm"):  # no output of the running command may replace them
            note_input(f"{self.path}{suffix}")
        version = self._check_existing()
        if readonly is None:
            readonly = self.path.exists() and not _writable(self.path)
        if not migrate and version is None:
            raise StoreError(f"{self.path}: results database not found")
        if not migrate and version == 0:  # a reader never writes a schema into a file that holds none
            raise StoreError(f"{self.path}: empty file, not a results database (`scrbench run --store FILE` makes one)")
        if not migrate and version is not None and 0 < version < SCHEMA_VERSION:
            readonly = True  # read as it is: a reader never changes the schema another version wrote
        self.readonly = bool(readonly)
        if self.readonly and not self.path.is_file():
            raise StoreError(f"{self.path}: results database not found")
        try:
            if self.readonly:
                self._db = sqlite3.connect(_read_only_uri(self.path), uri=True, isolation_level=None,
                                           timeout=_BUSY_TIMEOUT_MS / 1000)
                self._db.execute(f"PRAGMA busy_timeout = {_BUSY_TIMEOUT_MS}")
                self._version = self._schema_version()
                if self._version == 0:
                    raise StoreError(f"{self.path}: results database is empty and read-only", "read-only")
                return
            self._make_folder()
            self._db = sqlite3.connect(self.path, timeout=_BUSY_TIMEOUT_MS / 1000, isolation_level=None)
            self._db.execute(f"PRAGMA busy_timeout = {_BUSY_TIMEOUT_MS}")
            self._db.execute("PRAGMA foreign_keys = ON")
            if self._db.execute("PRAGMA journal_mode").fetchone()[0].lower() != "wal":
                self._db.execute("PRAGMA journal_mode = WAL")
            self._db.execute("PRAGMA synchronous = NORMAL")
            self._init_schema()
        except sqlite3.Error as exc:
            self.close()
            raise self._error(exc, "cannot open results database") from None
        except BaseException:
            self.close()
            raise

    # -- opening ------------------------------------------------------------------------------

    def _make_folder(self) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise StoreError(f"{self.path}: cannot create the results database: {self.path.parent} is a file, "
                             "not a folder") from None
        except OSError as exc:
            cause = failure_cause(exc)
            raise StoreError(f"{self.path}: cannot create the results database's folder "
                             f"({exc.strerror or exc})", cause) from None

    def _error(self, exc: BaseException, doing: str) -> StoreError:
        """One line naming the store, what failed and why (locked / read-only / disk full / corrupt)."""
        cause = failure_cause(exc)
        if cause == "cannot open" and self.path.parent.is_dir() and not _writable(self.path.parent):
            cause = "read-only"
        if cause in ("I/O error", "cannot open") and _disk_full(self.path.parent):
            cause = "disk full"  # SQLite says "disk I/O error" when it cannot even create its WAL files
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        version = getattr(self, "_version", SCHEMA_VERSION)
        if version < SCHEMA_VERSION and ("no such column" in detail or "no such table" in detail):
            # an older store read as it is, by a reader that needs what a migration adds
            return StoreError(f"{self.path}: results database has schema version {version}, older than this "
                              f"scrbench's {SCHEMA_VERSION}, and {doing} needs the newer one: run `scrbench migrate "
                              f"{self.path}` (it keeps a backup; older scrbench versions cannot read the result)")
        if cause is None:
            return StoreError(f"{self.path}: {doing}: {detail}")
        return StoreError(f"{self.path}: results database {_CAUSE_TEXT[cause]}; {doing} ({detail})", cause)

    def _check_existing(self) -> int | None:
        """Validate an existing file read-only, so that a wrong file is reported, never modified; its
        schema version (0: an empty database; None: no file)."""
        if not self.path.exists():
            return None
        if self.path.is_dir():
            raise StoreError(f"{self.path}: is a directory, not a results database")
        if not self.path.is_file():
            raise StoreError(f"{self.path}: not a regular file (a pipe or device), not a results database")
        try:
            with open(self.path, "rb") as fh:
                header = fh.read(100)
            head = header[: len(_SQLITE_MAGIC)]
        except OSError as exc:
            raise StoreError(f"{self.path}: cannot read the results database ({exc.strerror or exc})",
                             failure_cause(exc)) from None
        if not head:
            return 0  # an empty file is an empty database
        if head != _SQLITE_MAGIC:
            raise StoreError(f"{self.path}: not a SQLite database (not a scrbench results store)")
        self._check_length(header)
        try:
            db = sqlite3.connect(_read_only_uri(self.path), uri=True, timeout=_BUSY_TIMEOUT_MS / 1000)
        except sqlite3.Error as exc:
            raise self._error(exc, "cannot open results database") from None
        try:
            tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if not tables:
                return 0
            if "meta" not in tables or "runs" not in tables:
                raise StoreError(f"{self.path}: SQLite database without scrbench tables (not a results store)")
            row = db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
            if row is None:
                raise StoreError(f"{self.path}: results database has no schema version")
            version = int(row[0])
            if version > SCHEMA_VERSION:
                raise StoreError(
                    f"{self.path}: results database has schema version {version}, newer than this "
                    f"scrbench's {SCHEMA_VERSION}; upgrade scrbench to read it"
                )
            self._check_pages(db, tables)
            return version
        except sqlite3.Error as exc:
            raise self._error(exc, "cannot read results database") from None
        except ValueError:
            raise StoreError(f"{self.path}: results database has a malformed schema version") from None
        finally:
            db.close()

    def _check_length(self, header: bytes) -> None:
        """The file's length against the page count its header (its first 100 bytes) gives: a
        truncated file is corrupt, whatever SQLite would make of it."""
        if len(header) < 100:
            return
        page_size = int.from_bytes(header[16:18], "big")
        page_size = 65536 if page_size == 1 else page_size
        pages = int.from_bytes(header[28:32], "big")
        size = self.path.stat().st_size
        # the header's page count is valid when its change counters agree (every SQLite since 3.7.0)
        if page_size and pages and header[24:28] == header[92:96] and size < pages * page_size:
            raise StoreError(f"{self.path}: results database is corrupt (truncated: {size} bytes, its header "
                             f"announces {pages} pages of {page_size})", "corrupt")

    def _check_pages(self, db: sqlite3.Connection, tables: set[str]) -> None:
        """SQLite's ``quick_check`` of the whole file up to ``FULL_CHECK_BYTES``, of every table but
        ``queries`` beyond (a whole check reads every page; the module docstring says why)."""
        size = self.path.stat().st_size
        if size <= FULL_CHECK_BYTES or sqlite3.sqlite_version_info < (3, 33, 0):
            checks = ["PRAGMA quick_check(1)"]
        else:  # quick_check(TABLE): that table and its indexes (SQLite 3.33+)
            checks = [f'PRAGMA quick_check("{name}")' for name in sorted(tables - {"queries"})]
        for check in checks:
            ok = db.execute(check).fetchone()[0]
            if ok != "ok":
                raise StoreError(f"{self.path}: results database is corrupt ({ok})", "corrupt")

    def _schema_version(self) -> int:
        """The schema version of an open store (0: no tables yet)."""
        db = self._conn
        exists = db.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'meta'").fetchone()
        if not exists:
            return 0
        return int(db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0])

    def _init_schema(self) -> None:
        """Create the tables of a new store, or migrate an older one; a current store is only read
        (so opening one never waits for another process's write lock)."""
        self._version = self._schema_version()
        if self._version == SCHEMA_VERSION:
            return
        with self._transaction() as db:
            version = self._schema_version()  # another process may have done it meanwhile
            if version == 0:
                for statement in _SCHEMA.split(";"):
                    if statement.strip():
                        db.execute(statement)
                db.execute("INSERT INTO meta (key, value) VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
                db.execute("INSERT INTO meta (key, value) VALUES ('created_at', ?)", (str(time.time()),))
            else:
                for step in range(version, SCHEMA_VERSION):
                    for statement in _MIGRATIONS[step]:
                        db.execute(statement)
                db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION),))
                db.execute("INSERT OR REPLACE INTO meta (key, value) VALUES ('migrated_at', ?)", (str(time.time()),))
                self.migrated_from = version
        self._version = SCHEMA_VERSION
        if self.migrated_from is not None and self._announce:
            print(f"{self.path}: migrated the results database from schema version {self.migrated_from} to "
                  f"{SCHEMA_VERSION} ({'; '.join(migration_changes(self.migrated_from))}); scrbench versions "
                  "before that schema can no longer read it", file=sys.stderr)

    @property
    def _conn(self) -> sqlite3.Connection:
        if self._db is None:
            raise StoreError(f"{self.path}: results database is closed")
        return self._db

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        """One write transaction: all of it commits, or (on any exception, a failed commit included)
        none of it."""
        db = self._conn
        db.execute("BEGIN IMMEDIATE")
        try:
            yield db
            db.execute("COMMIT")
        except BaseException:
            if db.in_transaction:
                with suppress(sqlite3.Error):  # SQLite may have rolled back by itself (after SQLITE_FULL)
                    db.execute("ROLLBACK")
            raise

    @contextmanager
    def _reading(self, doing: str) -> Iterator[None]:
        """A read that meets a damaged page (or a pose blob of the wrong length) raises one line
        naming the store and the cause, instead of SQLite's exception."""
        try:
            yield
        except sqlite3.Error as exc:
            raise self._error(exc, doing) from None
        except ValueError as exc:  # a pose blob of the wrong length
            raise StoreError(f"{self.path}: results database is corrupt; {doing} ({exc})", "corrupt") from None

    def _write(self, doing: str, write: Callable[[], T]) -> T:
        """Run ``write`` (one transaction); retry it while the store is locked past the busy timeout,
        then raise one line saying why the write failed."""
        if self.readonly:
            raise StoreError(f"{self.path}: results database {_CAUSE_TEXT['read-only']}; {doing}", "read-only")
        for delay in (*_LOCK_RETRY_S, None):
            try:
                return write()
            except sqlite3.Error as exc:
                if failure_cause(exc) == "locked" and delay is not None:
                    time.sleep(delay)
                    continue
                raise self._error(exc, doing) from None
            except OSError as exc:
                raise self._error(exc, doing) from None
        raise AssertionError("unreachable")  # pragma: no cover

    # -- writing ------------------------------------------------------------------------------

    def _done_where(self, scene_fingerprint: str | None) -> str:
        return ("SELECT id FROM runs WHERE status = 'done' AND suite = ? AND method = ? AND config_hash = ? "
                "AND scene = ? AND seed = ?" + ("" if scene_fingerprint is None else " AND scene_fingerprint = ?"))

    def _done_params(self, key: tuple, scene_fingerprint: str | None) -> tuple:
        suite, method, config_hash, scene, seed = key
        params = (suite, method, config_hash, scene, int(seed))
        return params if scene_fingerprint is None else (*params, scene_fingerprint)

    def has_done(self, suite: str, method: str, config_hash: str, scene: str, seed: int,
                 scene_fingerprint: str | None = None) -> bool:
        """Whether the job is done (on a scene with this fingerprint; None: on any)."""
        return self.done_run_id(suite, method, config_hash, scene, seed, scene_fingerprint) is not None

    def done_run_id(self, suite: str, method: str, config_hash: str, scene: str, seed: int,
                    scene_fingerprint: str | None = None) -> int | None:
        """The id of the job's done run (on a scene with this fingerprint; None: the latest on any)."""
        key = (suite, method, config_hash, scene, seed)
        row = self._conn.execute(self._done_where(scene_fingerprint) + " ORDER BY id DESC",
                                 self._done_params(key, scene_fingerprint)).fetchone()
        return None if row is None else int(row[0])

    def done_runs(self, suite: str, method: str, config_hash: str, scene: str, seed: int) -> list[dict[str, Any]]:
        """The job's done runs on any content of the scene, latest first: run_id, scene_fingerprint,
        scene_path (how the runner tells a changed scene from a cached one) and extra (whether the
        suite's cache served it: a cold rerun does not count such a run)."""
        key = (suite, method, config_hash, scene, seed)
        column = "scene_fingerprint" if self._version >= 2 else "''"
        rows = self._conn.execute(
            self._done_where(None).replace("SELECT id", f"SELECT id, {column}, scene_path, extra")
            + " ORDER BY id DESC", self._done_params(key, None)).fetchall()
        return [{"run_id": int(r[0]), "scene_fingerprint": r[1] or "", "scene_path": r[2], "extra": r[3]}
                for r in rows]

    def record(
        self,
        run: RunRecord,
        results: QueryResults | None,
        summary: dict | None,
        *,
        replace: bool = False,
    ) -> int:
        """Store a run, its per-query results and its summary in one transaction; return its id.

        A done run replaces earlier *failed* runs of its key. If a done run of the key exists already
        (another process finished the same job first), nothing is written and that run's id is
        returned, unless ``replace`` is set, which swaps the old done run for this one. A failed run
        replaces earlier failed runs of its key and is refused (returns the done id) when the key is
        already done, so a late failure never shadows a success.

        A write that fails (the store is read-only, its disk full, locked past the retries, corrupt)
        raises ``StoreError`` with that ``cause``; nothing of the run is stored then.
        """
        if run.status not in ("done", "failed"):
            raise StoreError(f"{self.path}: run status must be 'done' or 'failed', got {run.status!r}")
        if run.status == "done" and results is None and not summary:
            # (a run without queries, e.g. the timing figures of `scrbench bench`, carries a summary)
            raise StoreError(f"{self.path}: a done run needs its query results or a summary")
        row = asdict(run)
        try:
            config_json = json.dumps(row.pop("config"), sort_keys=True, default=str)
            extra_json = json.dumps(row.pop("extra"), sort_keys=True, default=str)
        except (TypeError, ValueError) as exc:
            raise StoreError(f"{self.path}: run config/extra is not JSON-serialisable: {exc}") from None
        _check_record_values(self.path, run, results)
        return self._write(f"cannot record {run.method} @ {run.scene} (seed {run.seed})",
                           lambda: self._record_once(run, results, summary, replace, config_json, extra_json))

    def _record_once(self, run: RunRecord, results: QueryResults | None, summary: dict | None, replace: bool,
                     config_json: str, extra_json: str) -> int:
        import numpy as np
        fingerprint = run.scene_fingerprint or ""
        job = (run.suite, run.method, run.config_hash, run.scene, int(run.seed))
        with self._transaction() as db:
            done = db.execute(self._done_where(fingerprint), self._done_params(job, fingerprint)).fetchone()
            if done is not None and not (replace and run.status == "done"):
                return int(done[0])
            # earlier failures of the job (on any content of the scene) give way; a replaced done run too
            db.execute(
                "DELETE FROM runs WHERE suite = ? AND method = ? AND config_hash = ? AND scene = ? AND seed = ? "
                "AND (status = 'failed' OR (? AND scene_fingerprint = ?))",
                (*job, run.status == "done" and replace, fingerprint),
            )
            cur = db.execute(
                "INSERT INTO runs (suite, method, family, config, config_hash, scene, dataset, seed, profile, "
                "code_version, device, host, backbone, started_at, finished_at, status, error, mapping_s, "
                f"model_bytes, scene_path, extra, scene_fingerprint) VALUES ({', '.join('?' * 22)})",
                (
                    run.suite, run.method, run.family, config_json, run.config_hash, run.scene, run.dataset,
                    int(run.seed), run.profile, run.code_version, run.device, run.host, run.backbone,
                    float(run.started_at), float(run.finished_at), run.status, run.error,
                    _finite_or_none(run.mapping_s), None if run.model_bytes is None else int(run.model_bytes),
                    run.scene_path, extra_json, fingerprint,
                ),
            )
            run_id = int(cur.lastrowid)  # type: ignore[arg-type]  # the INSERT above set it
            if results is not None:
                t_err, r_err = results.errors()
                dcre_mean, dcre_max = results.dcre_columns()
                db.executemany(
                    "INSERT INTO queries (run_id, idx, frame_id, est_c2w, gt_c2w, t_err_m, r_err_deg, inliers, "
                    "seconds, dcre_mean_px, dcre_max_px) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    zip(itertools.repeat(run_id), itertools.count(), results.frame_ids, _pose_blobs(results.est_c2w),
                        _pose_blobs(results.gt_c2w), t_err.tolist(), r_err.tolist(), results.inliers.tolist(),
                        results.seconds.tolist(), map(_finite_or_none, dcre_mean.tolist()),
                        map(_finite_or_none, dcre_max.tolist())),
                )
            if summary:
                db.executemany(
                    "INSERT INTO summaries (run_id, key, value) VALUES (?, ?, ?)",
                    ((run_id, str(k), _finite_or_none(v)) for k, v in summary.items()
                     if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)),
                )
            fault_point("store:record")  # reliability tests: die with every row written, uncommitted
        return run_id

    # -- reading ------------------------------------------------------------------------------

    def runs(self, **filters: Any) -> pd.DataFrame:
        """One row per run with its summary keys as extra columns (NaN where a run lacks one).

        Filters are equality on ``run_id``, ``suite``, ``method``, ``family``, ``scene``, ``dataset``, ``status``,
        ``config_hash``, ``seed``, ``profile``; a list or tuple value means "any of these". Adds
        ``size_mib`` (model bytes / 2**20) and ``mapping_min``. A run whose row does not hold what its
        columns must (written by another program or a damaged file) is left out, said once on stderr
        (``_checked_runs``).
        """
        import pandas as pd

        names, rows = self._checked_runs(filters, parse_json=True)
        runs = pd.DataFrame(rows) if rows else pd.DataFrame(columns=names)
        runs["size_mib"] = runs["model_bytes"].astype(float) / 2**20
        runs["mapping_min"] = runs["mapping_s"].astype(float) / 60.0
        return runs

    def run_rows(self, **filters: Any) -> list[dict[str, Any]]:
        """The runs ``filters`` select (as ``runs``), as plain rows read with sqlite3 alone: each a
        dict of the ``runs`` columns (``id`` as ``run_id``; config and extra as stored, JSON text),
        then the summary keys (a float; NaN where the run lacks the key; ``summary_`` before a key
        that is also a column's name), in ``run_id`` order. What ``runs`` holds, without its
        derived columns (``size_mib``, ``mapping_min``), for ``scrbench runs`` to list a store
        without importing pandas; a bad run is left out as there."""
        return self._checked_runs(filters, parse_json=False)[1]

    def _checked_runs(self, filters: dict[str, Any], parse_json: bool) -> tuple[list[str], list[dict[str, Any]]]:
        """(the column names, the rows) of the runs ``filters`` select, each row checked where it is
        read: a run whose columns hold what no scrbench writes (text in a number's column, a BLOB
        for a name, config or extra that is not a JSON object, a summary that is no number) is left
        out with one warning line naming the run and the column, so the other runs are still
        listed. ``parse_json``: config and extra as dicts (else their JSON text, checked)."""
        where, params = _run_where(filters)
        with self._reading("cannot read the runs"):
            cur = self._conn.execute("SELECT * FROM runs" + where + " ORDER BY id", params)
            names = ["run_id" if d[0] == "id" else d[0] for d in cur.description]
            rows = [dict(zip(names, r, strict=True)) for r in cur.fetchall()]
            summaries = self._conn.execute(
                "SELECT s.run_id, s.key, s.value FROM summaries s JOIN runs ON runs.id = s.run_id" + where,
                params).fetchall() if rows else []
        if "scene_fingerprint" not in names:  # a version-1 store opened read-only (not migrated)
            names.append("scene_fingerprint")
        bad: dict[Any, str] = {}
        for row in rows:
            row.setdefault("scene_fingerprint", "")
            problem = _run_row_problem(row, parse_json)
            if problem is not None:
                bad[row["run_id"]] = problem
        for run_id, key, value in summaries:
            if run_id not in bad and (not isinstance(key, str) or not _is_number(value, nullable=True)):
                bad[run_id] = f"summary {_shown(key)} holds {_sql_kind(value)} {_shown(value)}, not a number"
        for run_id, problem in bad.items():
            self._warn_once(("run", run_id), f"run {_shown(run_id)}: {problem}; the run is left out")
        rows = [row for row in rows if row["run_id"] not in bad]
        summaries = [s for s in summaries if s[0] not in bad]
        keys = sorted({key for _, key, _ in summaries})
        columns = {key: f"summary_{key}" if key in names else key for key in keys}
        by_id = {row["run_id"]: row for row in rows}
        for row in rows:
            row.update(dict.fromkeys(columns.values(), math.nan))
        for run_id, key, value in summaries:
            by_id[run_id][columns[key]] = math.nan if value is None else float(value)
        return names + list(columns.values()), rows

    def _warn_once(self, what: Any, message: str) -> None:
        """One ``warning:`` line on stderr per problem and open store (a command reads its runs
        several times)."""
        if what not in self._warned:
            self._warned.add(what)
            print(f"warning: {self.path}: {message}", file=sys.stderr)

    def latest_runs(self, *, scored: bool = False, **filters: Any) -> pd.DataFrame:
        """The latest done run per (method, scene, seed) among the runs ``filters`` select (as
        ``runs``): a rerun with new code supersedes the old run of its key. ``scored`` keeps only
        runs with per-query results (not, say, the stored figures of ``scrbench bench``)."""
        import numpy as np
        import pandas as pd
        filters.setdefault("status", "done")
        runs = self.runs(**filters)
        runs = runs[runs["status"] == "done"]
        if scored:
            n_queries = runs["n_queries"] if "n_queries" in runs.columns else pd.Series(np.nan, index=runs.index)
            runs = runs[n_queries.fillna(0) > 0]
        runs = runs.sort_values(["finished_at", "run_id"]).drop_duplicates(["method", "scene", "seed"], keep="last")
        return runs.reset_index(drop=True)

    def queries(self, run_id: int) -> pd.DataFrame:
        """Per-query rows of a run, in the order recorded: frame_id, est_c2w / gt_c2w (4x4 arrays,
        NaN for a failed estimate), t_err_m, r_err_deg (inf when failed), inliers, seconds,
        dcre_mean_px / dcre_max_px (NaN where not computed, inf for a failed query)."""
        import numpy as np
        import pandas as pd
        columns = ["frame_id", "est_c2w", "gt_c2w", "t_err_m", "r_err_deg", "inliers", "seconds"]
        # a version-2 store opened read-only (not migrated) has no DCRE columns: they read as NULL
        dcre = list(_DCRE_COLUMNS) if self._version >= 3 else [f"NULL AS {c}" for c in _DCRE_COLUMNS]
        with self._reading(f"cannot read the queries of run {run_id}"):
            rows = self._conn.execute(
                f"SELECT {', '.join(columns + dcre)} FROM queries WHERE run_id = ? ORDER BY idx",
                (int(run_id),),
            ).fetchall()
            self._check_query_columns(run_id, columns + list(_DCRE_COLUMNS), list(zip(*rows, strict=True)))
            df = pd.DataFrame(rows, columns=columns + list(_DCRE_COLUMNS))
            df["est_c2w"] = df["est_c2w"].map(_blob_pose)
            df["gt_c2w"] = df["gt_c2w"].map(_blob_pose)
        for col in ("t_err_m", "r_err_deg"):
            df[col] = df[col].astype(float).fillna(np.inf)
        for col in _DCRE_COLUMNS:
            df[col] = df[col].astype(float)
        return df

    def _check_query_columns(self, run_id: int, columns: list[str], values_of: list[tuple] | tuple) -> None:
        """Refuse, in one line naming the run, the query and the column, a query row holding what
        no scrbench writes (a BLOB frame id, text in a number's column), which would otherwise end
        in a conversion's traceback or be shown as it is. ``values_of``: each column's values (the
        rows transposed, as the readers hold them). The types of a column are compared as a set: 2 ms
        for the five columns of a 2,000-query run, 8 % of ``query_errors`` (measured at load 7)."""
        if not values_of:  # no rows
            return
        for column, values in zip(columns, values_of, strict=True):
            allowed = _QUERY_KINDS[column]
            if set(map(type, values)) <= allowed:
                continue
            n, value = next((n, v) for n, v in enumerate(values) if type(v) not in allowed)
            frames = values_of[0] if columns[0] == "frame_id" else ()
            frame = frames[n] if frames and isinstance(frames[n], str) else None
            where = f"query {n}" + ("" if frame is None else f" ({_shown(frame)})")
            wanted = "text" if str in allowed else "a pose (BLOB)" if bytes in allowed else "a number"
            raise StoreError(f"{self.path}: run {run_id}, {where}: column {column} holds {_sql_kind(value)} "
                             f"{_shown(value)}, not {wanted} (the store was written by another program or "
                             "is damaged)")

    def query_errors(self, run_id: int, dcre: bool = False) -> pd.DataFrame:
        """A run's per-query rows without the poses (frame_id, t_err_m, r_err_deg with inf when
        failed, inliers, seconds; with ``dcre`` also dcre_mean_px / dcre_max_px, NaN where not
        computed), in the order recorded: what the report ranks queries by and ``export`` writes,
        read without decoding two 4x4 matrices per query."""
        import numpy as np
        import pandas as pd
        columns = ["frame_id", "t_err_m", "r_err_deg", "inliers", "seconds"]
        extra = list(_DCRE_COLUMNS) if dcre else []
        selected = extra if self._version >= 3 else [f"NULL AS {c}" for c in extra]  # see ``queries``
        with self._reading(f"cannot read the queries of run {run_id}"):
            rows = self._conn.execute(f"SELECT {', '.join(columns + selected)} FROM queries WHERE run_id = ? "
                                      "ORDER BY idx", (int(run_id),)).fetchall()
        if not rows:
            df = pd.DataFrame(rows, columns=columns + extra)
            return df.astype({c: float for c in ("t_err_m", "r_err_deg", *extra)})
        # column arrays built directly (NULL reads as NaN), 5x faster than a frame of row tuples:
        # the paired bootstrap reads every run of a 1,000-run store this way
        values_of = list(zip(*rows, strict=True))
        self._check_query_columns(run_id, columns + extra, values_of)
        frames, t, r, inliers, seconds, *more = values_of
        t_m, r_deg = np.array(t, dtype=np.float64), np.array(r, dtype=np.float64)
        return pd.DataFrame({"frame_id": list(frames), "t_err_m": np.where(np.isnan(t_m), np.inf, t_m),
                             "r_err_deg": np.where(np.isnan(r_deg), np.inf, r_deg),
                             "inliers": np.array(inliers, dtype=np.int64),
                             "seconds": np.array(seconds, dtype=np.float64),
                             **{c: np.array(v, dtype=np.float64) for c, v in zip(extra, more, strict=True)}})

    def query_centres(self, run_id: int) -> tuple[list[str], np.ndarray]:
        """A run's query frame ids and ground-truth camera centres (N, 3), in the order recorded:
        what a trajectory shows, read without decoding the rest of either pose (the centre is the
        last column of the stored top rows; NaN where no ground truth is stored)."""
        import numpy as np
        with self._reading(f"cannot read the queries of run {run_id}"):
            rows = self._conn.execute("SELECT frame_id, gt_c2w FROM queries WHERE run_id = ? ORDER BY idx",
                                      (int(run_id),)).fetchall()
            self._check_query_columns(run_id, ["frame_id", "gt_c2w"], list(zip(*rows, strict=True)))
            frames = [str(r[0]) for r in rows]
            blobs = [r[1] for r in rows]
            lengths = {None if b is None else len(b) for b in blobs}
            if len(lengths) == 1 and (length := next(iter(lengths))) in _POSE_BYTES:  # one layout: one decode
                centres = np.frombuffer(b"".join(blobs), dtype="<f8").reshape(-1, length // 8)[:, 3:12:4].copy()
            else:  # mixed layouts, a missing or a damaged pose: each through the one decoder of a blob
                centres = np.array([_blob_pose(b)[:3, 3] for b in blobs]).reshape(-1, 3)
        return frames, centres

    def error_range(self, run_ids: list[int]) -> tuple[float, float] | None:
        """(smallest, largest) finite translation error in metres over the queries of ``run_ids``
        (None when none is finite): a scene's colour scale, computed by SQLite, not in Python."""
        ids = [int(r) for r in run_ids]
        if not ids:
            return None
        row = self._conn.execute(
            f"SELECT MIN(t_err_m), MAX(t_err_m) FROM queries WHERE run_id IN ({', '.join('?' * len(ids))}) "
            "AND t_err_m IS NOT NULL AND t_err_m < 1e308", ids).fetchone()
        return None if row is None or row[0] is None else (float(row[0]), float(row[1]))

    def derived(self, key: str) -> bytes | None:
        """The derived result stored under ``key`` (module docstring), or None (never stored; a store
        of schema version 4 or older opened read-only has no such table; or an entry that is no
        blob, or larger than ``DERIVED_MAX_BYTES``: another program's, ignored, so that its caller
        computes the value again and keeps it in its place). SQLite checks the type and the length
        before any byte is read."""
        if self._version < 5:
            return None
        with self._reading("cannot read a derived result"):
            row = self._conn.execute("SELECT CASE WHEN typeof(value) = 'blob' AND length(value) <= ? THEN value END "
                                     "FROM derived WHERE key = ?", (DERIVED_MAX_BYTES, key)).fetchone()
        return None if row is None or row[0] is None else bytes(row[0])

    def store_derived(self, key: str, value: bytes, replaces: str | None = None) -> bool:
        """Keep ``value`` under ``key``, best effort: False, with nothing written, when the store is
        read-only or older than schema version 5 (opened read-only), its lock is held by another
        writer for more than a moment, or the write fails (a full disk): the value is only a cache.
        ``replaces``: a key prefix; the other entries under it are deleted in the same transaction
        (a result that supersedes its earlier versions, as ``tables``' files of the same options do).
        The first write of a connection also trims the table to ``DERIVED_MAX_BYTES`` (the module
        docstring)."""
        if self.readonly or self._version < 5:
            return False
        db = self._conn
        try:
            db.execute(f"PRAGMA busy_timeout = {_DERIVED_TIMEOUT_MS}")
            with self._transaction():
                if replaces is not None:
                    db.execute("DELETE FROM derived WHERE substr(key, 1, ?) = ? AND key != ?",
                               (len(replaces), replaces, key))
                db.execute("INSERT OR REPLACE INTO derived (key, value, created_at) VALUES (?, ?, ?)",
                           (key, sqlite3.Binary(value), time.time()))
                if not self._derived_trimmed:
                    self._trim_derived(db)
            self._derived_trimmed = True
        except (sqlite3.Error, OSError):
            return False
        finally:
            with suppress(sqlite3.Error):
                db.execute(f"PRAGMA busy_timeout = {_BUSY_TIMEOUT_MS}")
        return True

    def _trim_derived(self, db: sqlite3.Connection) -> None:
        """Delete the oldest derived results beyond ``DERIVED_MAX_BYTES`` in all (newest first, by
        when each was stored; the newest is always kept). Once per connection, not per write: a
        command adds a few MB at most, so the table stays within the bound plus one command's."""
        sizes = db.execute("SELECT key, length(value) FROM derived ORDER BY created_at DESC, key").fetchall()
        total = list(itertools.accumulate(size for _, size in sizes))
        old = [(key,) for n, (key, _) in enumerate(sizes) if n > 0 and total[n] > DERIVED_MAX_BYTES]
        db.executemany("DELETE FROM derived WHERE key = ?", old)

    def run_ids(self) -> list[int]:
        """Every run's id, in order: within a store, what names its content (a run's rows are never
        updated and ``AUTOINCREMENT`` never gives an id twice; the module docstring)."""
        with self._reading("cannot read the runs"):
            return [int(r[0]) for r in self._conn.execute("SELECT id FROM runs ORDER BY id")]

    def query_results(self, run_id: int) -> QueryResults:
        """A run's per-query rows as the typed record the scorer takes (for re-scoring and plots)."""
        import numpy as np

        from scrbench.benchmark.scoring.records import QueryResults
        q = self.queries(run_id)
        est = np.stack(q["est_c2w"].tolist()) if len(q) else np.zeros((0, 4, 4))
        gt = np.stack(q["gt_c2w"].tolist()) if len(q) else np.zeros((0, 4, 4))
        computed = bool(len(q)) and bool(q[list(_DCRE_COLUMNS)].notna().to_numpy().any())
        dcre = {c: q[c].to_numpy(np.float64) for c in _DCRE_COLUMNS} if computed else {}
        return QueryResults(q["frame_id"].tolist(), est, gt, q["inliers"].to_numpy(np.int64),
                            q["seconds"].to_numpy(np.float64), **dcre)

    def run(self, run_id: int) -> pd.Series:
        hit = self.runs(run_id=int(run_id))
        if hit.empty:
            raise StoreError(f"{self.path}: no run with id {run_id}")
        return hit.iloc[0]

    def close(self) -> None:
        db = getattr(self, "_db", None)
        if db is not None:
            db.close()
            self._db = None

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"ResultStore({str(self.path)!r})"
