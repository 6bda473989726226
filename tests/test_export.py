"""scrbench export: one row per query of the selected runs, CSV and Parquet, clear errors."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from helpers.store import make_results, make_run

from scrbench.benchmark.cli import main
from scrbench.benchmark.commands.export import COLUMNS
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.metrics import summarize


@pytest.fixture
def store(tmp_path):
    path = tmp_path / "s.sqlite"
    with ResultStore(path) as db:
        for suite, method, seed in (("demo", "ace", 0), ("demo", "ace", 1), ("demo", "egfs", 0), ("other", "ace", 0)):
            res = make_results(n=12, seed=seed, n_failed=2)
            db.record(make_run(suite=suite, method=method, seed=seed), res, summarize(*res.errors(), res.seconds))
        db.record(make_run(suite="demo", method="quad", status="failed"), None, None)
        db.record(make_run(suite="bench", method="bench", mapping_s=None), None, {"score_1m_s": 0.2})
    return path


def _expected(path, suite):
    with ResultStore(path) as db:
        runs = db.latest_runs(scored=True, suite=suite)
        return {int(rid): db.queries(int(rid)) for rid in runs["run_id"]}


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_round_trip(store, tmp_path, fmt, capsys):
    out = tmp_path / "out" / f"queries.{fmt}"
    assert main(["export", "--store", str(store), "--suite", "demo", "--format", fmt, str(out)]) == 0
    assert "exported 36 queries of 3 run(s)" in capsys.readouterr().err
    table = pd.read_csv(out) if fmt == "csv" else pd.read_parquet(out)
    assert list(table.columns) == COLUMNS
    assert set(table["suite"]) == {"demo"} and set(table["method"]) == {"ace", "egfs"}
    for run_id, q in _expected(store, "demo").items():
        rows = table[table["run_id"] == run_id]
        assert list(rows["frame"]) == list(q["frame_id"])
        np.testing.assert_array_equal(rows["t_err_m"].to_numpy(float), q["t_err_m"].to_numpy(float))
        np.testing.assert_array_equal(rows["r_err_deg"].to_numpy(float), q["r_err_deg"].to_numpy(float))
        assert list(rows["inliers"]) == list(q["inliers"]) and list(rows["seconds"]) == list(q["seconds"])
        assert list(rows["localized"]) == list(np.isfinite(q["t_err_m"]))
    failed = table[~table["localized"].astype(bool)]
    assert len(failed) == 6 and all(math.isinf(x) for x in failed["t_err_m"])  # inf survives the round trip


def test_one_run_and_the_format_from_the_name(store, tmp_path):
    out = tmp_path / "one.parquet"
    assert main(["export", "--store", str(store), "--run", "4", str(out)]) == 0
    table = pd.read_parquet(out)
    assert set(table["run_id"]) == {4} and set(table["suite"]) == {"other"} and len(table) == 12
    everything = tmp_path / "all.csv"
    assert main(["export", "--store", str(store), str(everything)]) == 0
    assert len(pd.read_csv(everything)) == 48


def test_errors_are_one_line(store, tmp_path, capsys):
    out = tmp_path / "x.csv"
    assert main(["export", "--store", str(store), "--run", "99", str(out)]) == 2
    assert "no run with id 99" in capsys.readouterr().err
    assert main(["export", "--store", str(store), "--suite", "nosuch", str(out)]) == 2
    assert "no runs of suite 'nosuch'" in capsys.readouterr().err
    assert main(["export", "--store", str(store), "--suite", "bench", str(out)]) == 2
    assert "no per-query results to export in suite 'bench'" in capsys.readouterr().err
    assert main(["export", "--store", str(store), "--run", "5", str(out)]) == 2  # the failed run
    assert "run 5 failed" in capsys.readouterr().err
    assert main(["export", "--store", str(store), "--run", "4", "--suite", "demo", str(out)]) == 2
    assert "belongs to suite 'other'" in capsys.readouterr().err
    assert main(["export", "--store", str(tmp_path / "none.sqlite"), str(out)]) == 2
    assert "results database not found" in capsys.readouterr().err
    assert main(["export", "--store", str(store), str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err
    assert not out.exists()


def test_parquet_without_pyarrow_says_what_to_install(store, tmp_path, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "pyarrow" else real(name, *a))
    out = tmp_path / "q.parquet"
    assert main(["export", "--store", str(store), str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "error: parquet export needs pyarrow: pip install scrbench[parquet]"
    assert not out.exists()
    assert main(["export", "--store", str(store), "--format", "csv", str(out)]) == 0  # CSV needs no pyarrow


def test_streamed_export_equals_the_table_in_memory_and_writes_nothing_when_empty(tmp_path):
    """export_queries writes run by run (memory flat in the rows: tests/benchmarks/test_bench_store.py
    measures it); what it writes is the one table query_table builds, in CSV and Parquet."""
    from scrbench.benchmark.commands.export import export_queries, query_table
    from scrbench.benchmark.perf.fixtures import synthetic_store
    from scrbench.errors import ScrbenchError

    made = synthetic_store(tmp_path / "s.sqlite", 6, 15, n_scenes=1)
    with ResultStore(made.path) as store:
        whole = query_table(store)
        for name in ("q.csv", "q.parquet"):
            out = tmp_path / name
            assert export_queries(store, out, "csv" if name.endswith("csv") else "parquet") == (90, 6)
            back = pd.read_csv(out) if name.endswith("csv") else pd.read_parquet(out)
            pd.testing.assert_frame_equal(back, whole, check_dtype=False)
        assert (tmp_path / "q.csv").read_text() == whole.to_csv(index=False)  # the bytes of one to_csv
        with pytest.raises(ScrbenchError, match="no per-query results"):
            export_queries(store, tmp_path / "none.csv", "csv", methods=["absent"])
    assert not (tmp_path / "none.csv").exists() and not list(tmp_path.glob(".none.csv*"))
