"""The results store: round trip, uniqueness of done runs, atomicity, concurrent writers, bad files."""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import shutil
import sqlite3

import numpy as np
import pytest
from helpers.store import make_results, make_run

from scrbench.benchmark.results.store import SCHEMA_VERSION, ResultStore, StoreError
from scrbench.benchmark.scoring.metrics import summarize


def _record(store: ResultStore, **kw) -> int:
    res = make_results(seed=kw.pop("res_seed", 0))
    run = make_run(**kw)
    summary = None if run.status == "failed" else summarize(*res.errors(), res.seconds)
    return store.record(run, res if run.status == "done" else None, summary)


def test_round_trip(tmp_path):
    res = make_results(n=15, n_failed=3)
    with ResultStore(tmp_path / "s.sqlite") as store:
        run_id = store.record(make_run(), res, summarize(*res.errors(), res.seconds))
        runs = store.runs()
        assert len(runs) == 1
        row = runs.iloc[0]
        assert row["run_id"] == run_id and row["method"] == "ace" and row["status"] == "done"
        assert row["config"] == {"name": "ace", "lr": 5e-3}
        assert row["size_mib"] == pytest.approx(4.0) and row["mapping_min"] == pytest.approx(2.0)
        expected = summarize(*res.errors(), res.seconds)
        for key in ("median_t_cm", "median_r_deg", "recall_5cm_5deg_pct", "localized_pct", "n_queries"):
            assert row[key] == pytest.approx(expected[key])
        q = store.queries(run_id)
        assert q["frame_id"].tolist() == res.frame_ids
        t, r = res.errors()
        np.testing.assert_array_equal(q["t_err_m"].to_numpy(), t)
        np.testing.assert_array_equal(q["r_err_deg"].to_numpy(), r)
        assert np.isinf(q["t_err_m"].iloc[0])  # a failed query keeps its infinite error
        back = store.query_results(run_id)
        np.testing.assert_array_equal(back.est_c2w, res.est_c2w)  # NaN rows survive (assert_array_equal: NaN==NaN)
        np.testing.assert_array_equal(back.gt_c2w, res.gt_c2w)
        np.testing.assert_array_equal(back.inliers, res.inliers)


def test_filters_and_has_done(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        _record(store, method="ace", scene="a")
        _record(store, method="egfs", scene="a")
        _record(store, method="egfs", scene="b", status="failed")
        assert store.has_done("demo", "ace", "abc123", "a", 0)
        assert not store.has_done("demo", "egfs", "abc123", "b", 0)  # failed is not done
        assert not store.has_done("demo", "ace", "other-hash", "a", 0)
        assert len(store.runs(method="egfs")) == 2
        assert len(store.runs(method=["ace", "egfs"], status="done")) == 2
        assert len(store.runs(seed=np.int64(0), scene=np.str_("a"))) == 2  # numpy scalars bind too
        assert store.runs(status="failed").iloc[0]["error"] == "RuntimeError: boom"
        with pytest.raises(StoreError, match="unknown run filter"):
            store.runs(colour="red")


def test_done_replaces_failed_and_never_duplicates(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        failed_id = _record(store, status="failed")
        _record(store, status="failed")  # a second failure replaces the first
        assert len(store.runs()) == 1
        done_id = _record(store)
        assert done_id != failed_id
        runs = store.runs()
        assert runs["status"].tolist() == ["done"]
        # a second done record of the same key (another process finished it too) writes nothing
        again = _record(store, res_seed=5)
        assert again == done_id and len(store.runs()) == 1
        assert len(store.queries(done_id)) == 20
        # a late failure does not shadow the success
        assert _record(store, status="failed") == done_id
        assert store.runs()["status"].tolist() == ["done"]
        # an explicit replace swaps it
        res = make_results(seed=9)
        new_id = store.record(make_run(), res, summarize(*res.errors()), replace=True)
        assert new_id != done_id and store.runs()["run_id"].tolist() == [new_id]
        assert store.queries(done_id).empty  # the old run's queries went with it


def test_exception_inside_transaction_leaves_nothing(tmp_path, monkeypatch):
    path = tmp_path / "s.sqlite"
    with ResultStore(path) as store:
        _record(store, method="ace")
        res = make_results()

        class Boom(RuntimeError):
            pass

        # make the summary insert fail half-way through the transaction (after run + query rows)
        def bad_items():
            yield "median_t_cm", 1.0
            raise Boom("disk on fire")

        class BadSummary(dict):
            def items(self):
                return bad_items()

        with pytest.raises(Boom):
            store.record(make_run(method="egfs"), res, BadSummary(a=1))
        assert store.runs()["method"].tolist() == ["ace"]
    db = sqlite3.connect(path)
    assert db.execute("SELECT COUNT(*) FROM queries").fetchone()[0] == 20
    assert db.execute("SELECT COUNT(*) FROM summaries WHERE run_id NOT IN (SELECT id FROM runs)").fetchone()[0] == 0
    db.close()


def test_bad_records_are_refused(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        with pytest.raises(StoreError, match="status"):
            store.record(make_run(status="running"), None, None)
        with pytest.raises(StoreError, match="needs its query results or a summary"):
            store.record(make_run(), None, None)
        assert store.runs().empty


def _writer(path: str, worker: int, n: int, queue) -> None:
    try:
        with ResultStore(path) as store:
            for i in range(n):
                # every worker records its own runs plus a shared key that both try to record
                _record(store, method=f"m{worker}", scene=f"s{i}")
                _record(store, method="shared", scene=f"s{i}", res_seed=worker)
        queue.put("ok")
    except Exception as exc:  # pragma: no cover - reported to the parent
        queue.put(repr(exc))


def test_concurrent_writers_lose_and_duplicate_nothing(tmp_path):
    path = tmp_path / "s.sqlite"
    ResultStore(path).close()
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    n = 15
    procs = [ctx.Process(target=_writer, args=(str(path), w, n, queue)) for w in range(2)]
    for p in procs:
        p.start()
    outcomes = [queue.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(timeout=60)
    assert outcomes == ["ok", "ok"]
    with ResultStore(path) as store:
        runs = store.runs()
        assert len(runs) == 3 * n
        assert sorted(runs.groupby("method").size().to_dict().items()) == [("m0", n), ("m1", n), ("shared", n)]
        assert not runs.duplicated(["suite", "method", "config_hash", "scene", "seed"]).any()
        for run_id in runs["run_id"]:
            assert len(store.queries(int(run_id))) == 20


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_not_a_database_is_reported_and_untouched(tmp_path):
    path = tmp_path / "notes.sqlite"
    path.write_text("these are my notes, not a database\n" * 50)
    before = _digest(path)
    with pytest.raises(StoreError, match=r"notes\.sqlite: not a SQLite database"):
        ResultStore(path)
    assert _digest(path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.sqlite"]


def test_newer_schema_is_reported_and_untouched(tmp_path):
    path = tmp_path / "future.sqlite"
    ResultStore(path).close()
    db = sqlite3.connect(path)
    db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION + 1),))
    db.commit()
    db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    db.close()
    before = _digest(path)
    with pytest.raises(StoreError, match=rf"future\.sqlite: .*schema version {SCHEMA_VERSION + 1}, newer"):
        ResultStore(path)
    assert _digest(path) == before


def test_foreign_and_corrupt_databases(tmp_path):
    other = tmp_path / "other.sqlite"
    db = sqlite3.connect(other)
    db.execute("CREATE TABLE photos (id INTEGER)")
    db.commit()
    db.close()
    before = _digest(other)
    with pytest.raises(StoreError, match="without scrbench tables"):
        ResultStore(other)
    assert _digest(other) == before

    corrupt = tmp_path / "corrupt.sqlite"
    with ResultStore(corrupt) as store:
        for i in range(30):
            _record(store, scene=f"s{i}")
    db = sqlite3.connect(corrupt)
    db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    db.close()
    data = bytearray(corrupt.read_bytes())
    page = 4096
    data[page * 2: page * 2 + 600] = b"\xff" * 600  # garbage over an interior page
    corrupt.write_bytes(bytes(data))
    before = _digest(corrupt)
    with pytest.raises(StoreError, match=r"corrupt\.sqlite: .*(corrupt|malformed)"):
        ResultStore(corrupt)
    assert _digest(corrupt) == before


def test_empty_file_becomes_a_store(tmp_path):
    path = tmp_path / "empty.sqlite"
    path.touch()
    with ResultStore(path) as store:
        assert store.runs().empty


# -- schema version 3: DCRE per query --------------------------------------------------------------------

_VERSION_2_SCHEMA = """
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
CREATE TABLE queries (
    run_id INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
    idx INTEGER NOT NULL, frame_id TEXT NOT NULL,
    est_c2w BLOB, gt_c2w BLOB NOT NULL,
    t_err_m REAL, r_err_deg REAL, inliers INTEGER NOT NULL, seconds REAL NOT NULL,
    PRIMARY KEY (run_id, idx)
);
CREATE TABLE summaries (
    run_id INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
    key TEXT NOT NULL, value REAL,
    PRIMARY KEY (run_id, key)
);
INSERT INTO meta VALUES ('schema_version', '2');
"""


def _schema_version(path) -> str:
    """The schema version a store file says it has, read without scrbench (which would migrate it)."""
    raw = sqlite3.connect(path)
    try:
        return str(raw.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0])
    finally:
        raw.close()


def _copy_with_rows(original, copy) -> dict[str, list]:
    """Copy a store file; the rows of its runs, queries and summaries, as the copy holds them before
    scrbench opens it."""
    shutil.copyfile(original, copy)
    raw = sqlite3.connect(copy)
    try:
        return {t: raw.execute(f"SELECT * FROM {t} ORDER BY 1, 2").fetchall() for t in ("runs", "queries", "summaries")}
    finally:
        raw.close()


def _old_store(path, schema: str, config_hash: str, code_version: str, queries: list[tuple]) -> int:
    """A store made with an old version's ``schema``: one done run of suite 'old' (ace on chess, seed 0,
    fingerprint f00d) with the given ``queries`` rows (each without its leading run id), ``n_queries``
    summarised. Returns the run's id."""
    db = sqlite3.connect(path)
    db.executescript(schema)
    with db:
        run_id = db.execute(
            "INSERT INTO runs (suite, method, family, config, config_hash, scene, dataset, seed, profile, "
            "code_version, device, host, started_at, finished_at, status, scene_fingerprint) VALUES "
            "('old', 'ace', 'ace', '{}', ?, 'chess', '7scenes', 0, 'cpu', ?, 'cpu', 'h', 1, 2, 'done', 'f00d')",
            (config_hash, code_version)).lastrowid
        for row in queries:
            db.execute(f"INSERT INTO queries VALUES (?, {', '.join('?' * len(row))})", (run_id, *row))
        db.execute("INSERT INTO summaries VALUES (?, 'n_queries', ?)", (run_id, len(queries)))
    db.execute("PRAGMA journal_mode = DELETE")
    db.close()
    return int(run_id)


def _version_2_store(path) -> int:
    """A store exactly as schema version 2 wrote it (no DCRE columns), with one done run of 2 queries."""
    eye = np.eye(4).astype("<f8").tobytes()
    return _old_store(path, _VERSION_2_SCHEMA, "h2", "0.1.0", [
        (0, "seq-03-frame-000000", eye, eye, 0.01, 0.5, 10, 0.1),
        (1, "seq-03-frame-000001", None, eye, None, None, 0, 0.1)])


def test_a_copy_of_a_version_2_store_migrates_and_keeps_everything(tmp_path):
    original = tmp_path / "v2.sqlite"
    run_id = _version_2_store(original)
    copy = tmp_path / "copy.sqlite"
    shutil.copyfile(original, copy)
    with ResultStore(copy) as store:
        q = store.queries(run_id)
        assert q["frame_id"].tolist() == ["seq-03-frame-000000", "seq-03-frame-000001"]
        assert q["t_err_m"].iloc[0] == 0.01 and np.isinf(q["t_err_m"].iloc[1])
        assert q["dcre_mean_px"].isna().all() and q["dcre_max_px"].isna().all()  # not computed before
        assert not store.query_results(run_id).has_dcre
        assert store.has_done("old", "ace", "h2", "chess", 0, "f00d")
        # a new run stores its DCRE beside the old one
        base = make_results(n=4, n_failed=1)
        res = type(base)(base.frame_ids, base.est_c2w, base.gt_c2w, base.inliers, base.seconds,
                         dcre_mean_px=[np.inf, 1.5, 2.0, np.nan], dcre_max_px=[np.inf, 3.0, 4.0, np.nan])
        new = store.record(make_run(suite="new"), res, {"n_queries": 4})
        back = store.query_results(new)
        np.testing.assert_array_equal(back.dcre_max_px, [np.inf, 3.0, 4.0, np.nan])  # inf = failed, NaN = none
        np.testing.assert_array_equal(back.dcre_mean_px, [np.inf, 1.5, 2.0, np.nan])
    raw = sqlite3.connect(copy)
    try:
        assert raw.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0] == str(SCHEMA_VERSION)
        assert {"dcre_mean_px", "dcre_max_px"} <= {r[1] for r in raw.execute("PRAGMA table_info(queries)")}
        assert raw.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        raw.close()
    # the original version-2 file is untouched (migration happens only on the file opened)
    raw = sqlite3.connect(original)
    try:
        assert raw.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0] == "2"
    finally:
        raw.close()


def test_a_version_2_store_read_only_reads_without_dcre(tmp_path):
    path = tmp_path / "v2.sqlite"
    run_id = _version_2_store(path)
    with ResultStore(path, readonly=True) as store:
        q = store.queries(run_id)
        assert len(q) == 2 and q["dcre_max_px"].isna().all()


def test_dcre_arrays_come_in_pairs_and_with_the_query_count():
    res = make_results(n=3)
    args = (res.frame_ids, res.est_c2w, res.gt_c2w, res.inliers, res.seconds)
    with pytest.raises(Exception, match="both or neither"):
        type(res)(*args, dcre_mean_px=np.zeros(3))
    with pytest.raises(Exception, match="3 frame ids but 2 rows in dcre_max_px"):
        type(res)(*args, dcre_mean_px=np.zeros(3), dcre_max_px=np.zeros(2))


# -- schema version 4: run indexes, 12-number poses, checks that do not read every page ---------------------

#: Schema version 3 exactly as it was written (a copy: the migration test must not follow later edits).
_VERSION_3_SCHEMA = _VERSION_2_SCHEMA.replace(
    "t_err_m REAL, r_err_deg REAL, inliers INTEGER NOT NULL, seconds REAL NOT NULL,\n",
    "t_err_m REAL, r_err_deg REAL, inliers INTEGER NOT NULL, seconds REAL NOT NULL,\n"
    "    dcre_mean_px REAL, dcre_max_px REAL,\n").replace("('schema_version', '2')", "('schema_version', '3')")


def _version_3_store(path) -> tuple[int, bytes]:
    """A store exactly as schema version 3 wrote it: one done run of 2 queries, poses as 16 float64."""
    assert "dcre_mean_px REAL" in _VERSION_3_SCHEMA
    pose = np.eye(4)
    pose[:3, 3] = [1.0 / 3.0, -2.5e-7, 1e5]
    blob = pose.astype("<f8").tobytes()
    run_id = _old_store(path, _VERSION_3_SCHEMA, "h3", "0.2.0", [
        (0, "f0", blob, blob, 0.01, 0.5, 10, 0.1, 1.5, 3.0), (1, "f1", None, blob, None, None, 0, 0.1, None, None)])
    return run_id, blob


def test_a_copy_of_a_version_3_store_migrates_to_4_and_loses_nothing(tmp_path):
    original = tmp_path / "v3.sqlite"
    run_id, blob = _version_3_store(original)
    copy = tmp_path / "copy.sqlite"
    before = _copy_with_rows(original, copy)
    with ResultStore(copy) as store:
        back = store.query_results(run_id)  # the 16-number blobs read as they were written
        np.testing.assert_array_equal(back.gt_c2w[0], np.frombuffer(blob, "<f8").reshape(4, 4))
        assert np.isnan(back.est_c2w[1]).all()
        np.testing.assert_array_equal(back.dcre_mean_px, [1.5, np.nan])
        assert store.has_done("old", "ace", "h3", "chess", 0, "f00d")
        new = store.record(make_run(suite="new"), make_results(n=3, n_failed=1), {"n_queries": 3})
    raw = sqlite3.connect(copy)
    try:
        assert raw.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0] == str(SCHEMA_VERSION)
        # every row of version 3 is there, byte for byte; the new run beside it
        for table, rows in before.items():
            key = "id" if table == "runs" else "run_id"
            assert raw.execute(f"SELECT * FROM {table} WHERE {key} = ? ORDER BY 1, 2", (run_id,)).fetchall() == rows
        indexes = {r[0] for r in raw.execute("SELECT name FROM sqlite_master WHERE type = 'index'")}
        assert {"runs_method_scene", "runs_scene", "runs_key", "runs_done_key"} <= indexes
        lengths = {r[0] for r in raw.execute("SELECT length(gt_c2w) FROM queries WHERE run_id = ?", (new,))}
        assert lengths == {96}  # new rigid poses as 12 numbers
        assert raw.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        raw.close()
    assert _schema_version(original) == "3"  # the original is untouched


# -- schema version 5: derived results (kept bootstrap samples) -------------------------------------------

#: Schema version 4 exactly as it was written (a copy: the migration test must not follow later edits).
_VERSION_4_SCHEMA = _VERSION_3_SCHEMA.replace(
    "CREATE INDEX runs_key ON runs (suite, method, config_hash, scene, seed);\n",
    "CREATE INDEX runs_key ON runs (suite, method, config_hash, scene, seed);\n"
    "CREATE INDEX runs_method_scene ON runs (method, scene, seed);\n"
    "CREATE INDEX runs_scene ON runs (scene, seed);\n").replace("('schema_version', '3')", "('schema_version', '4')")


def _version_4_store(path) -> int:
    """A store exactly as schema version 4 wrote it: one done run of 2 queries (12-number poses)."""
    assert "runs_scene" in _VERSION_4_SCHEMA and "derived" not in _VERSION_4_SCHEMA
    blob = np.eye(4)[:3].astype("<f8").tobytes()
    return _old_store(path, _VERSION_4_SCHEMA, "h4", "0.3.0", [
        (0, "f0", blob, blob, 0.01, 0.5, 10, 0.1, 1.5, 3.0), (1, "f1", None, blob, None, None, 0, 0.1, None, None)])


def test_a_copy_of_a_version_4_store_migrates_to_5_and_loses_nothing(tmp_path):
    original = tmp_path / "v4.sqlite"
    run_id = _version_4_store(original)
    # read-only, a version-4 store answers and keeps nothing (it has no derived table)
    with ResultStore(original, readonly=True) as store:
        assert store.derived("k") is None and store.store_derived("k", b"v") is False
        assert store.query_errors(run_id)["t_err_m"].tolist() == [0.01, np.inf]
    copy = tmp_path / "copy.sqlite"
    before = _copy_with_rows(original, copy)
    with ResultStore(copy) as store:
        assert store.derived("k") is None
        assert store.store_derived("k", b"\x00v") is True and store.derived("k") == b"\x00v"
    raw = sqlite3.connect(copy)
    try:
        assert raw.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0] == "5"
        for table, rows in before.items():
            assert raw.execute(f"SELECT * FROM {table} ORDER BY 1, 2").fetchall() == rows
        assert raw.execute("SELECT key, value FROM derived").fetchall() == [("k", b"\x00v")]
        assert raw.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        raw.close()
    assert _schema_version(original) == "4"  # the original is untouched


def test_rigid_poses_are_stored_as_12_numbers_bit_for_bit_and_others_as_16(tmp_path):
    res = make_results(n=6, n_failed=1)
    est = res.est_c2w.copy()
    est[2, 3] = [1e-300, 0.0, 0.0, 1.0]  # not rigid: kept whole
    est[3, 3] = [0.0, 0.0, 0.0, 1.0 + 2**-52]
    res = type(res)(res.frame_ids, est, res.gt_c2w, res.inliers, res.seconds)
    with ResultStore(tmp_path / "s.sqlite") as store:
        run_id = store.record(make_run(), res, {"n_queries": 6})
        back = store.query_results(run_id)
        np.testing.assert_array_equal(back.est_c2w, est)
        np.testing.assert_array_equal(back.gt_c2w, res.gt_c2w)
        lengths = [r[0] for r in store._conn.execute(
            "SELECT length(est_c2w) FROM queries WHERE run_id = ? ORDER BY idx", (run_id,))]
        assert lengths == [None, 96, 128, 128, 96, 96]
        # a blob of another length is a damaged store: one line naming it, not a reshape error
        store._conn.execute("UPDATE queries SET gt_c2w = x'00' WHERE run_id = ? AND idx = 1", (run_id,))
        with pytest.raises(StoreError, match=r"s\.sqlite: results database is corrupt; .*run .*1 bytes") as err:
            store.queries(run_id)
        assert err.value.cause == "corrupt"


def test_query_centres_are_the_ground_truth_positions_whatever_the_stored_layout(tmp_path):
    res = make_results(n=5, n_failed=1)
    gt = res.gt_c2w.copy()
    with ResultStore(tmp_path / "s.sqlite") as store:
        rigid = store.record(make_run(seed=0), res, {"n_queries": 5})
        gt[:, 3] = [1e-300, 0.0, 0.0, 1.0]  # every pose kept as 16 numbers
        full = store.record(make_run(seed=2), type(res)(res.frame_ids, res.est_c2w, gt, res.inliers, res.seconds),
                            {"n_queries": 5})
        gt[0, 3] = [0.0, 0.0, 0.0, 1.0]  # 12 and 16 numbers in one run: the row-by-row path
        mixed = store.record(make_run(seed=1), type(res)(res.frame_ids, res.est_c2w, gt, res.inliers, res.seconds),
                             {"n_queries": 5})
        for run_id in (rigid, full, mixed):
            frames, centres = store.query_centres(run_id)
            assert frames == res.frame_ids
            np.testing.assert_array_equal(centres, res.gt_c2w[:, :3, 3])
        store._conn.execute("UPDATE queries SET gt_c2w = x'00' WHERE run_id = ? AND idx = 2", (mixed,))
        with pytest.raises(StoreError, match=r"s\.sqlite: results database is corrupt; .*run \d+ .*1 bytes") as err:
            store.query_centres(mixed)
        assert err.value.cause == "corrupt"


def test_history_and_scene_lookups_use_an_index(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        _record(store)
        plans = {sql: " ".join(r[-1] for r in store._conn.execute("EXPLAIN QUERY PLAN " + sql, params))
                 for sql, params in (("SELECT * FROM runs WHERE method = ? AND scene = ?", ("ace", "a")),
                                     ("SELECT * FROM runs WHERE scene = ?", ("a",)),
                                     ("SELECT * FROM runs WHERE suite = ?", ("demo",)),
                                     ("SELECT t_err_m FROM queries WHERE run_id = ? ORDER BY idx", (1,)))}
    assert all("USING" in plan and "SCAN" not in plan for plan in plans.values()), plans


def _large_store(tmp_path, monkeypatch) -> tuple[object, int]:
    """A store opened as a large one is (FULL_CHECK_BYTES made 0), with 30 runs, checkpointed."""
    import scrbench.benchmark.results.store as store_module

    path = tmp_path / "large.sqlite"
    with ResultStore(path) as store:
        ids = [_record(store, scene=f"s{i}") for i in range(30)]
    db = sqlite3.connect(path)
    db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    db.close()
    monkeypatch.setattr(store_module, "FULL_CHECK_BYTES", 0)
    return path, ids[-1]


def _page_of(path, table: str) -> int:
    """The page number of a table's root page: where garbage damages that table."""
    db = sqlite3.connect(path)
    try:
        return int(db.execute("SELECT rootpage FROM sqlite_master WHERE name = ?", (table,)).fetchone()[0])
    finally:
        db.close()


def test_a_large_store_checks_its_small_tables_on_opening_and_queries_when_read(tmp_path, monkeypatch):
    path, _ = _large_store(tmp_path, monkeypatch)
    data = bytearray(path.read_bytes())
    good = bytes(data)
    page = 4096
    root = _page_of(path, "runs")
    data[(root - 1) * page + 8: root * page] = b"\xff" * (page - 8)  # the runs table damaged: refused on opening
    path.write_bytes(bytes(data))
    with pytest.raises(StoreError, match=r"large\.sqlite: .*corrupt") as err:
        ResultStore(path)
    assert err.value.cause == "corrupt" and path.read_bytes() == bytes(data)

    # a damaged page of queries: opening is quick (not every page read), the read that meets it says so
    data = bytearray(good)
    db = sqlite3.connect(path)
    db.close()
    path.write_bytes(good)
    db = sqlite3.connect(path)
    pages = [r[0] for r in db.execute("SELECT pageno FROM dbstat WHERE name = 'queries' AND pagetype = 'leaf'")] \
        if _has_dbstat(db) else []
    db.close()
    if not pages:
        pytest.skip("this SQLite has no dbstat table to find a page of queries")
    victim = pages[-1]
    data[(victim - 1) * page: victim * page] = b"\xff" * page
    path.write_bytes(bytes(data))
    with ResultStore(path, readonly=True) as store:
        assert len(store.runs()) == 30
        with pytest.raises(StoreError, match=r"large\.sqlite: results database is corrupt; cannot read the queries"):
            for run_id in store.runs()["run_id"]:
                store.queries(int(run_id))


def _has_dbstat(db) -> bool:
    try:
        db.execute("SELECT 1 FROM dbstat LIMIT 1").fetchall()
        return True
    except sqlite3.Error:
        return False


def test_a_truncated_large_store_is_corrupt_on_opening(tmp_path, monkeypatch):
    path, _ = _large_store(tmp_path, monkeypatch)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(StoreError, match=r"large\.sqlite: results database is corrupt \(truncated: "):
        ResultStore(path)


# -- issue 37 item 3: commands that only read never migrate; `scrbench migrate` -----------------------------


def _store_state(path) -> tuple[str, str, list]:
    """What a reader must leave as it found: the file's bytes, its schema version and its runs."""
    raw = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        version = raw.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0]
        runs = raw.execute("SELECT * FROM runs ORDER BY id").fetchall()
    finally:
        raw.close()
    return _digest(path), version, runs


def _wal_version_2_store(path) -> int:
    """A version-2 store in WAL mode, as scrbench's writers leave one."""
    run_id = _version_2_store(path)
    raw = sqlite3.connect(path)
    raw.execute("PRAGMA journal_mode = WAL")
    raw.close()
    return run_id


#: Every command that only reads a store, as argv (``{s}``: the store, ``{o}``: a folder for outputs).
_READ_COMMANDS = {
    "runs": ["runs", "--store", "{s}"],
    "tables": ["tables", "--store", "{s}", "--out", "{o}"],
    "compare": ["compare", "{s}", "{s}"],
    "claims": ["claims", "--store", "{s}", "--suite", "old"],
    "history": ["history", "--store", "{s}", "--figure", "n_queries"],
    "export": ["export", "{o}/q.csv", "--store", "{s}"],
    "report": ["report", "old", "--store", "{s}", "--out", "{o}"],
    "report --html": ["report", "--html", "--store", "{s}", "--out", "{o}"],
}


@pytest.mark.parametrize("journal", ["delete", "wal"])
@pytest.mark.parametrize("command", sorted(_READ_COMMANDS))
def test_a_command_that_only_reads_leaves_an_older_store_as_it_is(command, journal, tmp_path, capsys):
    from scrbench.benchmark.cli import main

    store = tmp_path / "v2.sqlite"
    (_wal_version_2_store if journal == "wal" else _version_2_store)(store)
    before = _store_state(store)
    argv = [a.format(s=store, o=tmp_path / "out") for a in _READ_COMMANDS[command]]
    status = main(argv)
    err = capsys.readouterr().err
    assert status in (0, 2) and "Traceback" not in err, err
    if status == 2:  # a command that cannot read this store as it is says how to migrate it
        assert f"scrbench migrate {store}" in err, err
    assert _store_state(store) == before
    assert "migrated" not in err


def test_a_reader_keeps_derived_results_in_a_store_of_todays_schema_only(tmp_path, capsys):
    from scrbench.benchmark.cli import main

    old = tmp_path / "v4.sqlite"
    _version_4_store(old)
    current = tmp_path / "v5.sqlite"
    shutil.copyfile(old, current)
    with ResultStore(current) as db:  # migrated by a writer
        assert db.migrated_from == 4
    for store in (old, current):
        assert main(["tables", "--store", str(store), "--out", str(tmp_path / store.stem)]) == 0
    with ResultStore(current, readonly=True) as db:
        assert db._conn.execute("SELECT COUNT(*) FROM derived").fetchone()[0] > 0  # the cache is kept
    assert _schema_version(old) == "4"  # computed without keeping


def test_a_writer_migrates_and_says_so_on_stderr(tmp_path, capsys):
    from scrbench.benchmark.results.store import open_for_writing

    store = tmp_path / "v2.sqlite"
    _version_2_store(store)
    open_for_writing(store)  # what `scrbench run` does before it trains anything
    err = capsys.readouterr().err
    assert f"{store}: migrated the results database from schema version 2 to {SCHEMA_VERSION}" in err
    assert "dcre_mean_px" in err and len(err.strip().splitlines()) == 1
    assert _schema_version(store) == str(SCHEMA_VERSION)
    open_for_writing(store)  # a current store: nothing said
    assert capsys.readouterr().err == ""


def test_migrate_keeps_a_backup_and_says_what_changed(tmp_path, capsys):
    from scrbench.benchmark.cli import main

    store = tmp_path / "v2.sqlite"
    run_id = _wal_version_2_store(store)
    before = _copy_with_rows(store, tmp_path / "rows.sqlite")
    assert main(["migrate", str(store)]) == 0
    err = capsys.readouterr().err
    backup = tmp_path / "v2.sqlite.schema2.bak"
    assert f"migrated from schema version 2 to {SCHEMA_VERSION}" in err and str(backup) in err
    assert "dcre_mean_px" in err and "derived table" in err
    assert _schema_version(store) == str(SCHEMA_VERSION) and _schema_version(backup) == "2"
    for path in (store, backup):  # every row in both
        raw = sqlite3.connect(path)
        try:
            assert raw.execute("SELECT * FROM runs ORDER BY 1").fetchall()[0][:3] == before["runs"][0][:3]
            assert len(raw.execute("SELECT * FROM queries WHERE run_id = ?", (run_id,)).fetchall()) == 2
        finally:
            raw.close()
    # a second call has nothing to do; a second backup never overwrites the first
    assert main(["migrate", str(store), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["backup"] is None
    other = tmp_path / "other.sqlite"
    _version_4_store(other)
    (tmp_path / "other.sqlite.schema4.bak").write_text("not mine")
    assert main(["migrate", str(other)]) == 0
    assert (tmp_path / "other.sqlite.schema4.bak").read_text() == "not mine"
    assert _schema_version(tmp_path / "other.sqlite.schema4.1.bak") == "4"


def test_migrate_refuses_what_is_no_store_in_one_line(tmp_path, capsys):
    from scrbench.benchmark.cli import main

    missing = tmp_path / "none.sqlite"
    assert main(["migrate", str(missing)]) == 2
    assert capsys.readouterr().err.strip() == f"error: {missing}: results database not found"
    assert not missing.exists()
    text = tmp_path / "t.sqlite"
    text.write_text("hello")
    assert main(["migrate", str(text)]) == 2
    assert "not a SQLite database" in capsys.readouterr().err and text.read_text() == "hello"


def test_a_reader_that_needs_a_newer_schema_says_to_migrate(tmp_path):
    store = tmp_path / "v2.sqlite"
    _version_2_store(store)
    with ResultStore(store, migrate=False) as db:
        assert db.readonly
        with pytest.raises(StoreError) as caught, db._reading("reading the DCRE"):
            db._conn.execute("SELECT dcre_mean_px FROM queries").fetchall()  # a column version 3 added
    text = str(caught.value)
    assert f"schema version 2, older than this scrbench's {SCHEMA_VERSION}" in text
    assert f"run `scrbench migrate {store}`" in text and "\n" not in text
    assert _schema_version(store) == "2"


def test_every_migration_says_what_it_changes():
    """`scrbench migrate` and a writer that migrates list each step's change: a new migration adds
    its sentence to ``MIGRATION_NOTES``."""
    from scrbench.benchmark.results.store import _MIGRATIONS, MIGRATION_NOTES

    assert set(MIGRATION_NOTES) == set(_MIGRATIONS) == set(range(1, SCHEMA_VERSION))
