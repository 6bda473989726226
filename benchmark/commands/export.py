"""``scrbench export OUT``: every query of the selected runs as one table (CSV or Parquet), for analyses
the store's summaries do not answer (error distributions, per-frame comparisons in pandas or R).

One row per query: suite, method, scene, seed, run_id, frame, t_err_m, r_err_deg (``inf`` for a
failed query), inliers, seconds, localized. The runs are the latest done run per (method, scene,
seed) of the suite (or of each suite of the store), or the one run ``--run`` names. Parquet needs pyarrow
(``pip install scrbench[parquet]``). Written run by run (``export_queries``): memory stays flat in the
number of rows (measured: docs/performance.md).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Iterator
from pathlib import Path

import click
import numpy as np

from scrbench import defaults
from scrbench.benchmark.commands.options import RUN_ID, emit_json, json_option, multi_option, store_option
from scrbench.benchmark.suites import suite_key
from scrbench.errors import ScrbenchError
from scrbench.files import atomic_stream, check_output

FORMATS = ("csv", "parquet")
#: ``dcre_mean_px`` / ``dcre_max_px``: the DCRE of runs scored with ``scrbench score --dcre`` (empty elsewhere).
COLUMNS = ["suite", "method", "scene", "seed", "run_id", "frame", "t_err_m", "r_err_deg", "inliers", "seconds",
           "localized", "dcre_mean_px", "dcre_max_px"]


def selected_runs(store, *, suite: str | None = None, run_id: int | None = None, methods: list[str] | None = None):
    """The runs an export covers: the one ``run_id`` names, or the latest done scored run per
    (method, scene, seed) within each suite (one suite's rerun never hides another's)."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    import pandas as pd

    if run_id is not None:
        run = store.run(int(run_id))  # raises for an unknown id
        if run["status"] != "done":
            raise ScrbenchError(f"{store.path}: run {run_id} failed ({run['error']}); it has no query results")
        if suite is not None and run["suite"] != suite:
            raise ScrbenchError(f"{store.path}: run {run_id} belongs to suite {run['suite']!r}, not {suite!r}")
        return pd.DataFrame([run])
    if suite is not None and store.runs(suite=suite).empty:
        raise ScrbenchError(f"{store.path}: no runs of suite {suite!r}")
    suites = [suite] if suite is not None else sorted(set(store.runs()["suite"]))
    return pd.concat([store.latest_runs(scored=True, suite=s, method=methods or None) for s in suites] or
                     [pd.DataFrame(columns=["run_id"])], ignore_index=True)


def iter_query_tables(store, runs) -> Iterator:
    """The per-query rows (``COLUMNS``) of each of ``runs`` that has queries, one DataFrame per run:
    what an export writes as it reads, so its memory holds one run, not the store."""
    import pandas as pd

    for run in runs.itertuples(index=False):
        q = store.query_errors(int(run.run_id), dcre=True)
        if q.empty:
            continue
        t, r = q["t_err_m"].to_numpy(float), q["r_err_deg"].to_numpy(float)
        yield pd.DataFrame({
            "suite": run.suite, "method": run.method, "scene": run.scene, "seed": int(run.seed),
            "run_id": int(run.run_id), "frame": q["frame_id"].astype(str), "t_err_m": t, "r_err_deg": r,
            "inliers": q["inliers"].astype(np.int64), "seconds": q["seconds"].astype(float),
            "localized": np.isfinite(t) & np.isfinite(r),
            "dcre_mean_px": q["dcre_mean_px"].astype(float), "dcre_max_px": q["dcre_max_px"].astype(float),
        })[COLUMNS]


def _nothing_to_export(store, suite: str | None, run_id: int | None) -> ScrbenchError:
    where = f"run {run_id}" if run_id is not None else (f"suite {suite!r}" if suite else "the store")
    return ScrbenchError(f"{store.path}: no per-query results to export in {where}")


def query_table(store, *, suite: str | None = None, run_id: int | None = None,
                methods: list[str] | None = None):
    """The per-query rows (``COLUMNS``) of the selected runs, as one pandas DataFrame (for a caller
    that wants it in memory; the command streams, ``export_queries``)."""
    import pandas as pd

    parts = list(iter_query_tables(store, selected_runs(store, suite=suite, run_id=run_id, methods=methods)))
    if not parts:
        raise _nothing_to_export(store, suite, run_id)
    return pd.concat(parts, ignore_index=True)[COLUMNS]


def _format_of(out: Path, fmt: str | None) -> str:
    if fmt is not None:
        return fmt
    return "parquet" if out.suffix.lower() in (".parquet", ".pq") else "csv"


def export_queries(store, out: Path, fmt: str, *, suite: str | None = None, run_id: int | None = None,
                   methods: list[str] | None = None) -> tuple[int, int]:
    """Write the per-query rows of the selected runs to ``out`` run by run (a CSV's lines, a Parquet
    row group per run), into a temporary file renamed into place at the end (``scrbench.files``): the
    memory holds one run whatever the store's size, and an interrupted export leaves no half file.
    Returns (queries, runs) written."""
    if fmt == "parquet" and importlib.util.find_spec("pyarrow") is None:
        raise ScrbenchError("parquet export needs pyarrow: pip install scrbench[parquet]")
    if out.is_dir():
        raise ScrbenchError(f"{out}: is a directory; give a file name to export to")
    runs = selected_runs(store, suite=suite, run_id=run_id, methods=methods)
    n_rows = n_runs = 0
    with atomic_stream(out) as fh:
        writer = None
        try:
            for part in iter_query_tables(store, runs):
                if fmt == "parquet":
                    import pyarrow as pa
                    import pyarrow.parquet as pq

                    table = pa.Table.from_pandas(part, preserve_index=False)
                    writer = writer or pq.ParquetWriter(fh, table.schema)
                    writer.write_table(table.cast(writer.schema))
                else:
                    fh.write(part.to_csv(index=False, header=n_runs == 0).encode("utf-8"))
                n_rows += len(part)
                n_runs += 1
        finally:
            if writer is not None:
                writer.close()  # the Parquet footer, before the file is renamed into place
        if not n_runs:
            raise _nothing_to_export(store, suite, run_id)  # the temporary file goes, nothing is written
    return n_rows, n_runs


@click.command()
@click.argument("out", type=click.Path(path_type=Path))
@click.option("--suite", default=None, help="Only this suite's runs (default: every suite).")
@click.option("--run", "run_id", type=RUN_ID, default=None, help="Only this run (by id).")
@multi_option("--method", "methods", metavar="METHOD", help="Only these methods")
@store_option()
@click.option("--format", "fmt", type=click.Choice(FORMATS), default=None,
              help="Output format (default: parquet for a .parquet/.pq name, else csv).")
@json_option()
def export(out: Path, suite: str | None, run_id: int | None, methods: tuple[str, ...], store: Path | None,
           fmt: str | None, as_json: bool) -> None:
    """Export the per-query results of runs (CSV or Parquet)."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.results.store import ResultStore

    path = store or defaults.store_path()
    if not path.is_file():
        raise ScrbenchError(f"{path}: results database not found")
    check_output(out, [path])  # before reading: never over the store, a FIFO or a device
    fmt = _format_of(out, fmt)
    if fmt == "parquet" and importlib.util.find_spec("pyarrow") is None:
        raise ScrbenchError("parquet export needs pyarrow: pip install scrbench[parquet]")
    with ResultStore(path, migrate=False) as db:
        if suite is not None:  # either spelling (error-mask, error_mask) of a stored suite
            suite = next((s for s in sorted(set(db.runs()["suite"])) if suite_key(s) == suite_key(suite)), suite)
        n_rows, n_runs = export_queries(db, out, fmt, suite=suite, run_id=run_id, methods=list(methods) or None)
    if as_json:
        emit_json({"out": str(out), "format": fmt, "queries": n_rows, "runs": n_runs})
    else:
        click.echo(f"exported {n_rows} queries of {n_runs} run(s) to {out} ({fmt})", err=True)
