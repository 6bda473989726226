"""``presentation.text_table`` prints plain rows as pandas' ``to_string(index=False)`` prints the frame
they make, and ``scrbench runs`` prints the listing it printed when it went through pandas."""

from __future__ import annotations

import math
import sqlite3

import numpy as np
import pandas as pd
import pytest

from scrbench.benchmark.cli import main
from scrbench.benchmark.presentation.text_table import text_table
from scrbench.benchmark.results.store import ResultStore

FMT = lambda v: f"{v:.3g}"  # noqa: E731  (the listing's format)


def _pandas(columns, rows):
    """The frame pandas reads from these SQL values (what ``ResultStore.runs`` did), printed."""
    db = sqlite3.connect(":memory:")
    db.execute(f"CREATE TABLE t ({', '.join(f'c{i}' for i in range(len(columns)))})")
    db.executemany(f"INSERT INTO t VALUES ({', '.join('?' * len(columns))})", rows)
    frame = pd.read_sql_query("SELECT * FROM t", db)
    frame.columns = columns
    return frame.to_string(index=False, float_format=FMT)


CASES = {
    "ints": [(1,), (22,), (333,)],
    "floats with a missing one": [(1.5,), (None,), (2e-9,), (float("inf"),), (-3.25e7,)],
    "ints with a missing one": [(4194304,), (None,)],
    "text with a missing one": [("x",), (None,), ("a\tb\nc\rd",), ("Köln St Mary's",)],
    "all missing": [(None,), (None,)],
    "empty text": [("",), ("",)],
    "ints and floats": [(1,), (2.5,)],
    "text and numbers": [("x",), (3,), (2.5,), (None,)],
    "long header": [(1,), (2,)],
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_one_column_of_each_kind_as_pandas_prints_it(case):
    rows = CASES[case]
    name = "a_rather_long_header" if case == "long header" else "col"
    mine = text_table([{name: r[0]} for r in rows], [name], float_format=FMT)
    assert mine == _pandas([name], rows)


def test_many_columns_and_random_values_as_pandas_prints_them():
    rng = np.random.default_rng(3)
    columns = ["run_id", "scene", "median_t_cm", "model_bytes", "backbone", "error"]
    rows = []
    for i in range(60):
        rows.append((i + 1, str(rng.choice(["King's College", "scene1", "a b"])),
                     None if rng.random() < 0.2 else float(rng.lognormal(0, 3)),
                     None if rng.random() < 0.5 else int(rng.integers(0, 10**9)),
                     None if rng.random() < 0.5 else "xfeat", "" if rng.random() < 0.7 else "RuntimeError: x\ny"))
    mine = text_table([dict(zip(columns, r, strict=True)) for r in rows], columns, float_format=FMT)
    assert mine == _pandas(columns, rows)


def _pandas_listing(store) -> str:
    """What ``scrbench runs`` printed before it read plain rows (its pandas code, kept as the reference)."""
    from scrbench.benchmark.commands.listing import _budget_cell
    from scrbench.benchmark.results.regime import regime_text, run_regime

    with ResultStore(store) as db:
        table = db.runs()
    # the regime and budget columns as the listing reads them (benchmark/results/regime.py)
    table = table.assign(
        regime=[regime_text(run_regime({"extra": e, "status": s}))
                for e, s in zip(table["extra"], table["status"], strict=True)],
        budget=[_budget_cell(e) for e in table["extra"]])
    cols = [c for c in ("run_id", "suite", "method", "scene", "seed", "status", "regime", "median_t_cm",
                        "median_r_deg", "recall_5cm_5deg_pct", "budget", "mapping_s", "model_bytes", "profile",
                        "backbone", "device", "code_version", "error") if c in table]
    table = table[cols]
    table = table.assign(error=table["error"].fillna("").astype(str))
    return table.to_string(index=False, float_format=FMT) + "\n"


def test_runs_listing_is_what_the_pandas_listing_was(tmp_path, capsys):
    """Done runs with summaries, a failed one (no summary, no model size, an error over two lines),
    a run without a backbone: every kind of column the listing has."""
    from helpers.store import make_results, make_run

    from scrbench.benchmark.scoring.metrics import summarize

    store = tmp_path / "s.sqlite"
    res = make_results()
    with ResultStore(store) as db:
        db.record(make_run(), res, summarize(*res.errors(), res.seconds))
        db.record(make_run(method="egfs", seed=1, backbone=None, model_bytes=None, mapping_s=math.pi),
                  res, summarize(*res.errors(), res.seconds))
        db.record(make_run(method="ace", seed=2, status="failed", error="RuntimeError: boom\n  at line 3"), None, None)
    assert main(["runs", "--store", str(store)]) == 0
    assert capsys.readouterr().out == _pandas_listing(store)


def test_run_rows_hold_what_runs_holds(tmp_path):
    from helpers.store import make_results, make_run

    from scrbench.benchmark.scoring.metrics import summarize

    store = tmp_path / "s.sqlite"
    res = make_results()
    with ResultStore(store) as db:
        db.record(make_run(), res, summarize(*res.errors(), res.seconds))
        db.record(make_run(method="egfs", status="failed", error="x"), None, None)
        frame, rows = db.runs(method=["egfs", "ace"]), db.run_rows(method=np.array(["egfs", "ace"]).tolist())
        assert db.run_rows(method="nope") == [] and len(db.run_rows(run_id=np.int64(1))) == 1
    assert [r["run_id"] for r in rows] == frame["run_id"].tolist()
    for col in set(frame.columns) - {"config", "extra", "size_mib", "mapping_min"}:
        for row, value in zip(rows, frame[col], strict=True):
            assert (row[col] is None and pd.isna(value)) or row[col] == value or (
                isinstance(value, float) and math.isnan(value) and math.isnan(row[col])), col
