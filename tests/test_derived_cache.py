"""The paired bootstrap samples of ``tables`` (the measured marks and the claims table) are kept in
the store's ``derived`` table: a second call on an unchanged store reads them and writes the same
files, a new or replaced run misses, a read-only or locked store still answers, and a damaged entry
is recomputed, never believed."""

from __future__ import annotations

import os
import shutil
import sqlite3

import numpy as np
import pytest
from helpers.store import make_results, make_run

from scrbench.benchmark.perf.fixtures import synthetic_store
from scrbench.benchmark.presentation import claims as claims_module
from scrbench.benchmark.presentation.tables.export import write_store_tables
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.bootstrap import RunDifference, query_difference
from scrbench.benchmark.scoring.metrics import summarize


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("derived")
    # 2 scenes x 4 methods x 2 seeds: marks and claims both resample pairs of methods
    return synthetic_store(root / "store.sqlite", 16, 40, n_scenes=2).path


def _files(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _tables(store_path, out, readonly=None):
    with ResultStore(store_path, readonly=readonly) as db:
        write_store_tables(out, db)
    return _files(out)


class _Counting:
    """``query_difference`` as the claims module calls it, counted."""

    def __init__(self):
        self.calls = 0

    def __call__(self, *args, **kwargs):
        self.calls += 1
        return query_difference(*args, **kwargs)


def _derived_rows(path):
    raw = sqlite3.connect(path)
    try:
        return raw.execute("SELECT key, value FROM derived ORDER BY key").fetchall()
    finally:
        raw.close()


def test_a_second_call_reads_the_kept_samples_and_writes_the_same_tables(built, tmp_path, monkeypatch):
    store = tmp_path / "s.sqlite"
    shutil.copyfile(built, store)
    counted = _Counting()
    monkeypatch.setattr(claims_module, "query_difference", counted)
    first = _tables(store, tmp_path / "one")
    computed = counted.calls
    kept = _derived_rows(store)
    assert computed > 0 and len(kept) == computed  # every pair resampled once, and kept
    assert any("claims.csv" in name for name in first)
    second = _tables(store, tmp_path / "two")
    assert counted.calls == computed  # nothing resampled again
    assert second == first  # byte for byte
    assert _derived_rows(store) == kept
    # the same as a store without any kept samples, read-only (nothing kept there)
    fresh = tmp_path / "fresh.sqlite"
    shutil.copyfile(built, fresh)
    assert _tables(fresh, tmp_path / "three", readonly=True) == first
    assert _derived_rows(fresh) == []


def test_kept_samples_are_bit_for_bit_the_computed_ones(built, tmp_path):
    store = tmp_path / "s.sqlite"
    shutil.copyfile(built, store)
    _tables(store, tmp_path / "one")
    key, value = _derived_rows(store)[0]
    diff = RunDifference.from_bytes(value)
    assert diff is not None and key.startswith("query_difference:")
    samples = np.random.default_rng(0).normal(size=(7, 2))
    samples[0, 0], samples[1, 1] = np.inf, np.nan
    back = RunDifference.from_bytes(RunDifference(["a", "b"], samples, True, "basis ü").to_bytes())
    assert back is not None and back.names == ["a", "b"] and back.paired and back.basis == "basis ü"
    assert back.samples.tobytes() == samples.tobytes()
    for junk in (b"", b"junk", b'{"names": ["a"], "paired": true, "basis": "", "shape": [3, 1]}\n\x00'):
        assert RunDifference.from_bytes(junk) is None


def test_a_replaced_run_misses_the_kept_samples(built, tmp_path, monkeypatch):
    store = tmp_path / "s.sqlite"
    shutil.copyfile(built, store)
    _tables(store, tmp_path / "one")
    with ResultStore(store) as db:
        run = db.runs(status="done").iloc[0]
        res = db.query_results(int(run["run_id"]))
        worse = type(res)(res.frame_ids, res.est_c2w.copy(), res.gt_c2w, res.inliers, res.seconds)
        worse.est_c2w[:, :3, 3] += 0.5  # every query 0.5 m further off
        rec = make_run(method=run["method"], scene=run["scene"], seed=int(run["seed"]), suite=run["suite"],
                       config_hash=run["config_hash"], dataset=run["dataset"],
                       scene_fingerprint=run["scene_fingerprint"], family=run["family"])
        db.record(rec, worse, summarize(*worse.errors(), worse.seconds), replace=True)
    counted = _Counting()
    monkeypatch.setattr(claims_module, "query_difference", counted)
    changed = _tables(store, tmp_path / "two")
    assert counted.calls > 0  # the pairs with the replaced run are resampled
    fresh = tmp_path / "fresh.sqlite"
    shutil.copyfile(store, fresh)
    with sqlite3.connect(fresh) as raw:
        raw.execute("DELETE FROM derived")
    assert _tables(fresh, tmp_path / "three") == changed  # what a store without kept samples gives


def test_a_damaged_entry_is_recomputed(built, tmp_path):
    store = tmp_path / "s.sqlite"
    shutil.copyfile(built, store)
    first = _tables(store, tmp_path / "one")
    with sqlite3.connect(store) as raw:
        raw.execute("UPDATE derived SET value = x'00'")
    assert _tables(store, tmp_path / "two") == first
    assert all(RunDifference.from_bytes(v) is not None for _, v in _derived_rows(store))  # written again


def test_a_locked_or_read_only_store_answers_without_keeping(tmp_path):
    path = tmp_path / "s.sqlite"
    res = make_results()
    with ResultStore(path) as db:
        db.record(make_run(), res, summarize(*res.errors(), res.seconds))
    other = sqlite3.connect(path, isolation_level=None)
    other.execute("BEGIN IMMEDIATE")  # another writer holds the lock
    try:
        with ResultStore(path) as db:
            assert db.store_derived("k", b"v") is False  # at once, not after the 60 s busy timeout
            assert db.derived("k") is None
    finally:
        other.execute("ROLLBACK")
        other.close()
    with ResultStore(path) as db:
        assert db.store_derived("k", b"v") is True and db.derived("k") == b"v"
    with ResultStore(path, readonly=True) as db:
        assert db.derived("k") == b"v" and db.store_derived("k2", b"w") is False


# -- compare: two stores, results keyed by the runs' content ------------------------------------------------


def _compare(base, new, monkeypatch=None, readonly=False):
    from scrbench.benchmark.results import compare as compare_module

    counted = _Counting()
    if monkeypatch is not None:
        monkeypatch.setattr(compare_module, "query_difference", counted)
    if readonly:
        for p in (base, new):
            p.chmod(0o444)
    try:
        rows = compare_module.compare_stores(base, new, n_resamples=1000).rows
    finally:
        for p in (base, new):
            p.chmod(0o644)
    return rows.to_csv(index=False), counted.calls


def test_compare_keeps_its_samples_by_content_and_a_changed_run_misses(built, tmp_path, monkeypatch):
    base, new = tmp_path / "base.sqlite", tmp_path / "new.sqlite"
    shutil.copyfile(built, base)
    shutil.copyfile(built, new)
    first, computed = _compare(base, new, monkeypatch)
    assert computed > 0
    kinds = {k.split(":")[0] for k, _ in _derived_rows(new)}
    assert kinds == {"compare", "errors"}
    again, calls = _compare(base, new, monkeypatch)
    assert calls == 0 and again == first  # read back, the same rows
    # a copy of NEW under another name shares its kept results: keys name content, not files
    other = tmp_path / "other.sqlite"
    shutil.copyfile(new, other)
    assert _compare(base, other, monkeypatch) == (first, 0)
    # the same as two stores without kept results, read-only (nothing kept)
    plain_base, plain_new = tmp_path / "pb.sqlite", tmp_path / "pn.sqlite"
    shutil.copyfile(built, plain_base)
    shutil.copyfile(built, plain_new)
    if os.geteuid() != 0:  # root writes read-only files anyway
        assert _compare(plain_base, plain_new, readonly=True)[0] == first
        assert _derived_rows(plain_new) == []
    # a run of NEW replaced by a worse one: its (method, scene) is resampled, the others read back
    with ResultStore(new) as db:
        run = db.runs(status="done").iloc[0]
        res = db.query_results(int(run["run_id"]))
        worse = type(res)(res.frame_ids, res.est_c2w.copy(), res.gt_c2w, res.inliers, res.seconds)
        worse.est_c2w[:, :3, 3] += 0.5
        rec = make_run(method=run["method"], scene=run["scene"], seed=int(run["seed"]), suite=run["suite"],
                       config_hash=run["config_hash"], dataset=run["dataset"],
                       scene_fingerprint=run["scene_fingerprint"], family=run["family"])
        db.record(rec, worse, summarize(*worse.errors(), worse.seconds), replace=True)
    changed, calls = _compare(base, new, monkeypatch)
    assert calls == 1 and changed != first
    fresh = tmp_path / "fresh.sqlite"
    shutil.copyfile(new, fresh)
    with sqlite3.connect(fresh) as raw:
        raw.execute("DELETE FROM derived")
    assert _compare(base, fresh)[0] == changed


def test_an_unchanged_report_draws_no_sample_and_narrows_once_per_suite(built, tmp_path, monkeypatch):
    """The report's paper tables and claims page read the samples kept by its previous render (or by
    ``tables``: the same keys); its run pages share one narrowing of the runs per suite."""
    from scrbench.benchmark.presentation.report.model import load_report_data
    from scrbench.benchmark.presentation.report.site import write_html_report

    store = tmp_path / "s.sqlite"
    shutil.copyfile(built, store)
    counted = _Counting()
    monkeypatch.setattr(claims_module, "query_difference", counted)
    write_html_report(store, tmp_path / "site")
    first = counted.calls
    assert first > 0
    def claims_page():  # without its "Generated <minute>" line
        text = (tmp_path / "site" / "claims.html").read_text()
        return [line for line in text.splitlines() if "Generated" not in line]

    before = claims_page()
    write_html_report(store, tmp_path / "site")
    assert counted.calls == first  # nothing drawn again
    assert claims_page() == before
    with ResultStore(store) as db:
        data = load_report_data(db)
        suite = data.suite_names[0]
        assert data.for_suite(suite) is data.for_suite(suite)
        assert set(data.for_suite(suite).latest["suite"]) == {suite}
