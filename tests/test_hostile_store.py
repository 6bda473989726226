"""A store written by another process or an older version (issue 33 item 7): rows are checked where
they are read, so a bad run is one line naming the run and the column while the others are still
listed, a bad query row is one line naming its run, query and column, and a bad ``derived`` entry
(text, real, a huge integer, a blob of the wrong shape, a zlib bomb) is ignored, bounded when it is
inflated, and rebuilt. Every hostile store is made with sqlite3 here."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import sqlite3
import tracemalloc
import zlib

import pytest
from helpers.store import make_results, make_run

from scrbench.benchmark.cli import main
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.metrics import summarize


def _store(path):
    """Two done runs of one suite (ace and egfs on one scene), ids 1 and 2."""
    with ResultStore(path) as db:
        for method, seed in (("ace", 0), ("egfs", 1)):
            res = make_results(n=12, seed=seed, n_failed=1)
            db.record(make_run(method=method, scene="chess", dataset="7scenes"), res,
                      summarize(*res.errors(), res.seconds))
    return path


def _sql(path, statement, *params):
    raw = sqlite3.connect(path)
    try:
        with raw:
            raw.execute(statement, params)
    finally:
        raw.close()


@pytest.fixture
def store(tmp_path):
    return _store(tmp_path / "s.sqlite")


#: (column, SQL value) pairs that no scrbench writes into a run's row.
BAD_RUN_VALUES = [
    ("config", "'not json'"), ("config", "'[1, 2]'"), ("extra", "'{'"), ("extra", "'" + "[" * 100_000 + "'"),
    ("seed", "'abc'"), ("started_at", "'yesterday'"), ("mapping_s", "X'00'"), ("model_bytes", "'big'"),
    ("method", "X'616365'"), ("scene", "NULL"),
]


@pytest.mark.parametrize(("column", "value"), BAD_RUN_VALUES, ids=[f"{c}={v[:12]}" for c, v in BAD_RUN_VALUES])
def test_a_bad_run_row_is_one_line_and_the_others_are_still_listed(column, value, store, capsys):
    raw = sqlite3.connect(store)
    try:  # NOT NULL columns: a table rebuilt without the constraint, as another program might write it
        if value == "NULL":
            raw.execute("PRAGMA writable_schema = ON")
            raw.execute("UPDATE sqlite_master SET sql = replace(sql, 'scene TEXT NOT NULL', 'scene TEXT') "
                        "WHERE name = 'runs'")
            raw.commit()
            raw.close()
            raw = sqlite3.connect(store)
        with raw:
            raw.execute(f"UPDATE runs SET {column} = {value} WHERE id = 1")
    finally:
        raw.close()
    assert main(["runs", "--store", str(store), "--json"]) == 0
    captured = capsys.readouterr()
    assert [r["run_id"] for r in json.loads(captured.out)] == [2]
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"warning: {store}: run 1: column {column} "), lines
    # the commands that read runs through pandas leave it out alike
    assert main(["tables", "--store", str(store), "--out", str(store.parent / "out")]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("run 1: column") == 1, err
    with ResultStore(store) as db:
        assert db.runs()["run_id"].tolist() == [2]


def test_a_summary_that_is_no_number_leaves_its_run_out(store, capsys):
    _sql(store, "UPDATE summaries SET value = 'many' WHERE run_id = 1 AND key = 'n_queries'")
    assert main(["runs", "--store", str(store), "--json"]) == 0
    captured = capsys.readouterr()
    assert [r["run_id"] for r in json.loads(captured.out)] == [2]
    assert "run 1: summary 'n_queries' holds TEXT 'many', not a number" in captured.err


BAD_QUERY_VALUES = [("frame_id", "X'7130303030'", "BLOB"), ("t_err_m", "'abc'", "TEXT"),
                    ("inliers", "'many'", "TEXT"), ("seconds", "X'00'", "BLOB"),
                    ("gt_c2w", "'" + "x" * 96 + "'", "TEXT")]


@pytest.mark.parametrize(("column", "value", "kind"), BAD_QUERY_VALUES, ids=[c for c, _, _ in BAD_QUERY_VALUES])
def test_a_bad_query_row_is_one_line_naming_run_query_and_column(column, value, kind, store, capsys):
    _sql(store, f"UPDATE queries SET {column} = {value} WHERE run_id = 1 AND idx = 3")
    with ResultStore(store) as db:
        readers = ([db.queries] + ([db.query_errors] if column != "gt_c2w" else [])
                   + ([db.query_centres] if column in ("frame_id", "gt_c2w") else []))
        for read in readers:
            with pytest.raises(Exception) as caught:
                read(1)
            text = str(caught.value)
            assert type(caught.value).__name__ == "StoreError" and "\n" not in text
            assert "run 1, query 3" in text and f"column {column} holds {kind}" in text, text
        assert len(db.query_errors(2)) == 12  # the other run reads
    if column == "gt_c2w":  # export reads no poses
        return
    assert main(["export", str(store.parent / "q.csv"), "--store", str(store)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "run 1, query 3" in err[0] and "Traceback" not in err[0]


def _bomb(size: int) -> bytes:
    """zlib data that inflates to ``size`` zero bytes, made without holding them."""
    deflate = zlib.compressobj(9)
    chunk = bytes(2**20)
    return b"".join(deflate.compress(chunk) for _ in range(size // 2**20)) + deflate.flush()


#: (name, SQL value) of the derived entries another program could leave.
BAD_DERIVED = {"text": "'samples'", "real": "1.5", "huge int": str(2**63 - 1), "bytes": "X'FFFEFD00'",
               "no rows": "CAST('{\"shape\": [0, 2], \"names\": [\"a\", \"b\"], \"paired\": true, \"basis\": \"x\"}'"
                          " || char(10) AS BLOB)",
               "zlib bomb": "?"}
_READERS = {
    "tables": ["tables", "--store", "{s}", "--out", "{o}"],
    "compare": ["compare", "{s}", "{s}", "--json"],
    "claims": ["claims", "--store", "{s}", "--suite", "demo", "--json"],
    "report": ["report", "--html", "--store", "{s}", "--out", "{o}"],
}


def _run_readers(store, out, capsys=None) -> dict[str, str]:
    """Each reader of derived results on ``store``: what it printed on stdout."""
    outputs = {}
    for name, argv in _READERS.items():
        if capsys is None:
            out_text, err = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(out_text), contextlib.redirect_stderr(err):
                status = main([a.format(s=store, o=out) for a in argv])
            printed, errors = out_text.getvalue(), err.getvalue()
        else:
            status = main([a.format(s=store, o=out) for a in argv])
            captured = capsys.readouterr()
            printed, errors = captured.out, captured.err
        assert status == 0 and "Traceback" not in errors, (name, errors)
        outputs[name] = printed
    return outputs


@pytest.fixture(scope="module")
def kept_store(tmp_path_factory):
    """A store whose derived table every reader filled, and what they printed."""
    folder = tmp_path_factory.mktemp("kept")
    store = _store(folder / "s.sqlite")
    return store, _run_readers(store, folder / "out")


@pytest.mark.parametrize("bad", sorted(BAD_DERIVED))
def test_bad_derived_entries_are_ignored_and_rebuilt(bad, kept_store, tmp_path, capsys):
    original, first = kept_store
    store = tmp_path / "s.sqlite"
    shutil.copyfile(original, store)
    first = {k: v.replace(str(original), str(store)) for k, v in first.items()}
    raw = sqlite3.connect(store)
    keys = [k for (k,) in raw.execute("SELECT key FROM derived")]
    assert keys, "the readers keep derived results in a store of today's schema"
    with raw:
        params = (_bomb(8 * 2**20),) if bad == "zlib bomb" else ()
        raw.execute(f"UPDATE derived SET value = {BAD_DERIVED[bad]}", params)
    raw.close()
    assert _run_readers(store, tmp_path / "out", capsys) == first  # the same results, computed again
    raw = sqlite3.connect(store)
    try:
        kinds = {k: t for k, t in raw.execute("SELECT key, typeof(value) FROM derived")}
    finally:
        raw.close()
    assert all(kinds[k] == "blob" for k in keys if k in kinds), kinds  # rebuilt in their place
    with ResultStore(store) as db:
        for key in keys:
            assert db.derived(key) is not None or key not in kinds


def test_a_kept_tables_entry_is_inflated_within_a_bound(store, tmp_path, monkeypatch):
    from scrbench.benchmark.presentation.tables import export

    with ResultStore(store) as db:
        export.write_kept_store_tables(tmp_path / "a", db)
        (key,) = [k for (k,) in db._conn.execute("SELECT key FROM derived WHERE key LIKE 'tables:%'")]
    _sql(store, "UPDATE derived SET value = ? WHERE key = ?", _bomb(32 * 2**20), key)
    monkeypatch.setattr(export, "KEPT_MAX_BYTES", 2**20)
    with ResultStore(store) as db:
        tracemalloc.start()
        try:
            assert export._write_kept(tmp_path / "b", db.derived(key)) is None
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    assert peak < 8 * 2**20, peak  # inflated up to the bound, never the 32 MiB
