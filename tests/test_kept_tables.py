"""``scrbench tables`` keeps its files in the store (``derived``, one entry per set of options): a second
call on an unchanged store writes the kept bytes without building a table or reading a run; a new run,
other options or other code miss; a damaged or hostile entry is never believed. The ``derived`` table
is bounded (``DERIVED_MAX_BYTES``), and ``scrbench claims`` keeps and reads the paired samples as the
tables do."""

from __future__ import annotations

import json
import shutil
import sqlite3
import zlib

import pytest
from click.testing import CliRunner
from helpers.store import make_results, make_run

from scrbench.benchmark.cli import cli
from scrbench.benchmark.perf.fixtures import synthetic_store
from scrbench.benchmark.presentation import claims as claims_module
from scrbench.benchmark.presentation.claims import judge_store, load_claims
from scrbench.benchmark.presentation.tables import export
from scrbench.benchmark.presentation.tables.export import write_kept_store_tables, write_store_tables
from scrbench.benchmark.results import store as store_module
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.bootstrap import query_difference
from scrbench.benchmark.scoring.metrics import summarize
from scrbench.fingerprints import tree_digest


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("kept")
    # 2 scenes x 4 methods x 2 seeds: marks and claims both resample pairs of methods
    return synthetic_store(root / "store.sqlite", 16, 40, n_scenes=2).path


@pytest.fixture
def store(built, tmp_path):
    path = tmp_path / "s.sqlite"
    shutil.copyfile(built, path)
    return path


def _files(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _kinds(path):
    with sqlite3.connect(path) as raw:
        return sorted(k for (k,) in raw.execute("SELECT key FROM derived"))


def _table_entries(path):
    return [k for k in _kinds(path) if k.startswith("tables:")]


class _Counting:
    """A function, counted."""

    def __init__(self, f):
        self.f, self.calls = f, 0

    def __call__(self, *args, **kwargs):
        self.calls += 1
        return self.f(*args, **kwargs)


def _forbid_reading_runs(monkeypatch):
    """Building a table, reading a run's rows or its per-query errors fails from here on."""

    def refuse(*args, **kwargs):
        raise AssertionError("read the runs")

    monkeypatch.setattr(export, "write_store_tables", refuse)
    for name in ("runs", "run_rows", "latest_runs", "query_errors", "queries"):
        monkeypatch.setattr(ResultStore, name, refuse)


def _cli_tables(store, out, *args):
    result = CliRunner().invoke(cli, ["tables", "--store", str(store), "--out", str(out), *args])
    assert result.exit_code == 0, result.output
    return result


def test_a_second_tables_writes_the_kept_files_without_reading_a_run(store, tmp_path, monkeypatch):
    first = _cli_tables(store, tmp_path / "one")
    files = _files(tmp_path / "one")
    assert any(name.endswith("claims.csv") for name in files) and len(_table_entries(store)) == 1
    _forbid_reading_runs(monkeypatch)
    again = _cli_tables(store, tmp_path / "two")
    assert _files(tmp_path / "two") == files  # byte for byte
    assert again.stdout == first.stdout  # the tables as printed
    assert again.stderr == first.stderr.replace(str(tmp_path / "one"), str(tmp_path / "two"))
    assert len(_table_entries(store)) == 1
    # --json: the same document, with the paths of this folder
    doc = json.loads(_cli_tables(store, tmp_path / "three", "--json").stdout)
    assert sorted(p for s in doc["suites"] for p in s["written"]) == sorted(
        str(tmp_path / "three" / name) for name in files)


def test_kept_files_are_what_a_store_without_them_gives(store, tmp_path):
    with ResultStore(store) as db:
        write_kept_store_tables(tmp_path / "one", db)  # computed and kept
        replayed = write_kept_store_tables(tmp_path / "two", db)  # read back
    with ResultStore(store, readonly=True) as db:
        plain = write_store_tables(tmp_path / "three", db)
    assert _files(tmp_path / "two") == _files(tmp_path / "three") == _files(tmp_path / "one")
    assert [(r.suite, [p.name for p in r.written], r.imported_left_out) for r in replayed] == \
        [(r.suite, [p.name for p in r.written], r.imported_left_out) for r in plain]
    assert [r.folder.relative_to(tmp_path / "two") for r in replayed] == \
        [r.folder.relative_to(tmp_path / "three") for r in plain]


def test_a_new_run_other_options_or_other_code_miss(store, tmp_path, monkeypatch):
    built_calls = _Counting(export.write_store_tables)
    monkeypatch.setattr(export, "write_store_tables", built_calls)
    _cli_tables(store, tmp_path / "one")
    _cli_tables(store, tmp_path / "one")
    assert built_calls.calls == 1
    # other options: an entry of their own, beside the first
    _cli_tables(store, tmp_path / "spread", "--spread")
    assert built_calls.calls == 2 and len(_table_entries(store)) == 2
    assert any(name.endswith("_spread_wide.csv") for name in _files(tmp_path / "spread"))
    # other code (any file of the package, or a library's version): computed again
    from scrbench import fingerprints
    monkeypatch.setattr(fingerprints, "package_fingerprint", lambda *names: "other code")
    _cli_tables(store, tmp_path / "one")
    assert built_calls.calls == 3
    # a new run: computed again, and its entry replaces the one of the same options
    before = _files(tmp_path / "one")
    with ResultStore(store) as db:
        run = db.runs(status="done").iloc[0]
        res = make_results(40, seed=7, t_noise_m=0.9)
        db.record(make_run(method=run["method"], scene=run["scene"], seed=99, suite=run["suite"],
                           dataset=run["dataset"], family=run["family"]), res, summarize(*res.errors(), res.seconds))
    entries = len(_table_entries(store))
    _cli_tables(store, tmp_path / "one")
    assert built_calls.calls == 4 and _files(tmp_path / "one") != before
    assert len(_table_entries(store)) == entries  # replaced, not added
    fresh = tmp_path / "fresh.sqlite"
    shutil.copyfile(store, fresh)
    with sqlite3.connect(fresh) as raw:
        raw.execute("DELETE FROM derived")
    _cli_tables(fresh, tmp_path / "fresh")
    assert _files(tmp_path / "fresh") == _files(tmp_path / "one")


def _replace_entry(store, value: bytes):
    with sqlite3.connect(store) as raw:
        raw.execute("UPDATE derived SET value = ? WHERE key LIKE 'tables:%'", (value,))


@pytest.mark.parametrize("entry", [
    b"junk",
    zlib.compress(b"[1, 2]"),
    zlib.compress(json.dumps({"format": export.KEPT_FORMAT, "suites": [
        {"suite": "paper", "imported_left_out": 0, "files": [["../../escaped.csv", "x"]]}]}).encode()),
    zlib.compress(json.dumps({"format": export.KEPT_FORMAT, "suites": [
        {"suite": "paper", "imported_left_out": 0, "files": [[".hidden", "x"]]}]}).encode()),
    zlib.compress(json.dumps({"format": export.KEPT_FORMAT, "suites": [
        {"suite": "paper", "imported_left_out": 0, "files": [["run.sh", "x"]]}]}).encode()),
    zlib.compress(json.dumps({"format": export.KEPT_FORMAT, "suites": "paper"}).encode()),
    zlib.compress(json.dumps({"format": export.KEPT_FORMAT + 1, "suites": []}).encode()),
], ids=["not-zlib", "not-an-entry", "path-outside", "hidden-name", "not-a-table", "suites-not-a-list",
        "other-format"])
def test_a_damaged_or_hostile_entry_is_recomputed(store, tmp_path, entry):
    out = tmp_path / "work" / "out"
    _cli_tables(store, out)
    files = _files(out)
    _replace_entry(store, entry)
    shutil.rmtree(out)
    _cli_tables(store, out)
    assert _files(out) == files
    assert sorted(p.name for p in (tmp_path / "work").iterdir()) == ["out"]  # nothing written beside it
    with sqlite3.connect(store) as raw:  # written again, whole
        (value,) = raw.execute("SELECT value FROM derived WHERE key LIKE 'tables:%'").fetchone()
    assert json.loads(zlib.decompress(value))["format"] == export.KEPT_FORMAT


def test_a_read_only_store_writes_the_tables_without_keeping_them(store, tmp_path):
    with ResultStore(store, readonly=True) as db:
        write_kept_store_tables(tmp_path / "one", db)
        write_kept_store_tables(tmp_path / "two", db)
    assert _files(tmp_path / "one") == _files(tmp_path / "two") and _files(tmp_path / "one")
    assert _table_entries(store) == []


# -- the derived table's bound ---------------------------------------------------------------------------


def test_the_derived_table_is_trimmed_to_its_bound_oldest_first(tmp_path, monkeypatch):
    monkeypatch.setattr(store_module, "DERIVED_MAX_BYTES", 1000)
    path = tmp_path / "s.sqlite"
    with ResultStore(path) as db:
        for n in range(5):  # one connection trims once, at its first write: 2,000 bytes stay for now
            assert db.store_derived(f"k{n}", bytes(400))
    assert len(_kinds(path)) == 5
    with ResultStore(path) as db:
        assert db.store_derived("k5", bytes(300))
        assert db.derived("k5") is not None and db.derived("k4") is not None and db.derived("k3") is None
    assert _kinds(path) == ["k4", "k5"]  # the newest that fit in 1,000 bytes
    with ResultStore(path) as db:
        assert db.store_derived("big", bytes(5000))  # the newest is kept even beyond the bound
    assert _kinds(path) == ["big"]


def test_an_entry_replaces_the_others_under_its_prefix(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as db:
        for key in ("tables:a:1", "tables:a:2", "tables:b:1", "other:a:1"):
            db.store_derived(key, b"v")
        assert db.store_derived("tables:a:3", b"w", replaces="tables:a:")
    assert _kinds(tmp_path / "s.sqlite") == ["other:a:1", "tables:a:3", "tables:b:1"]


def test_tree_digest_sees_every_file_and_walks_a_link_loop_once(tmp_path):
    (tmp_path / "pkg" / "sub").mkdir(parents=True)
    (tmp_path / "pkg" / "a.py").write_text("a = 1\n")
    (tmp_path / "pkg" / "sub" / "data.csv").write_text("x\n")
    (tmp_path / "pkg" / "sub" / "loop").symlink_to(tmp_path / "pkg")
    (tmp_path / "pkg" / "__pycache__").mkdir()
    (tmp_path / "pkg" / "__pycache__" / "a.pyc").write_bytes(b"compiled")
    first = tree_digest(tmp_path / "pkg")
    (tmp_path / "pkg" / "__pycache__" / "a.pyc").write_bytes(b"recompiled")
    assert tree_digest(tmp_path / "pkg") == first  # compiled files are not the code
    (tmp_path / "pkg" / "sub" / "data.csv").write_text("y\n")
    changed = tree_digest(tmp_path / "pkg")
    assert changed != first
    (tmp_path / "pkg" / "dangling").symlink_to(tmp_path / "nowhere")  # named, not read, no error
    assert tree_digest(tmp_path / "pkg") not in (first, changed)


# -- claims: the samples kept as the tables keep them ------------------------------------------------------


def test_claims_keep_their_samples_and_read_the_tables_ones(store, tmp_path, monkeypatch):
    counted = _Counting(query_difference)
    monkeypatch.setattr(claims_module, "query_difference", counted)
    claims = load_claims()
    with ResultStore(store) as db:
        suite = sorted(set(db.runs()["suite"]))[0]
    first = judge_store(store, claims, suite).rows
    drawn = counted.calls
    assert drawn > 0
    read = ResultStore.query_errors
    reads: list[int] = []

    def counted_read(db, run_id, *args, **kwargs):
        reads.append(run_id)
        return read(db, run_id, *args, **kwargs)

    monkeypatch.setattr(ResultStore, "query_errors", counted_read)
    again = judge_store(store, claims, suite).rows
    assert counted.calls == drawn and reads == []  # nothing drawn, no per-query row read
    assert again.to_csv(index=False) == first.to_csv(index=False)
    # a store whose samples were kept by `tables` only: the claims read those (the same keys)
    other = tmp_path / "other.sqlite"
    shutil.copyfile(store, other)
    with sqlite3.connect(other) as raw:
        raw.execute("DELETE FROM derived")
    with ResultStore(other) as db:
        write_store_tables(tmp_path / "tables", db, suites=[suite])
    before = counted.calls
    assert judge_store(other, claims, suite).rows.to_csv(index=False) == first.to_csv(index=False)
    assert counted.calls == before
