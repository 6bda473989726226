"""``scrbench export OUT``: every query of the selected runs as one table (CSV or Parquet), for analyses
the store's summaries do not answer (error distributions, per-frame comparisons in pandas or R).

One row per query: suite, method, scene, seed, run_id, frame, t_err_m, r_err_deg (``inf`` for a
failed query), inliers, seconds, localized. The runs are the latest done run per (method, scene,
seed) of the suite (or of each suite of the store), or the one run ``--run`` names. Parquet needs pyarrow
(``pip install scrbench[parquet]``).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import click
import numpy as np

from scrbench import defaults
from scrbench.benchmark.commands.options import emit_json, json_option, multi_option, store_option
from scrbench.benchmark.suites import suite_key
from scrbench.errors import ScrbenchError
from scrbench.files import atomic_write_bytes

FORMATS = ("csv", "parquet")
#: ``dcre_mean_px`` / ``dcre_max_px``: the DCRE of runs scored with ``scrbench score --dcre`` (empty elsewhere).
COLUMNS = ["suite", "method", "scene", "seed", "run_id", "frame", "t_err_m", "r_err_deg", "inliers", "seconds",
           "localized", "dcre_mean_px", "dcre_max_px"]


def query_table(store, *, suite: str | None = None, run_id: int | None = None,
                methods: list[str] | None = None):
    """The per-query rows (``COLUMNS``) of the selected runs, as a pandas DataFrame."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    import pandas as pd

    if run_id is not None:
        run = store.run(int(run_id))  # raises for an unknown id
        if run["status"] != "done":
            raise ScrbenchError(f"{store.path}: run {run_id} failed ({run['error']}); it has no query results")
        if suite is not None and run["suite"] != suite:
            raise ScrbenchError(f"{store.path}: run {run_id} belongs to suite {run['suite']!r}, not {suite!r}")
        runs = pd.DataFrame([run])
    else:
        if suite is not None and store.runs(suite=suite).empty:
            raise ScrbenchError(f"{store.path}: no runs of suite {suite!r}")
        # latest per (method, scene, seed) within each suite: one suite's rerun never hides another's
        suites = [suite] if suite is not None else sorted(set(store.runs()["suite"]))
        runs = pd.concat([store.latest_runs(scored=True, suite=s, method=methods or None) for s in suites] or
                         [pd.DataFrame(columns=["run_id"])], ignore_index=True)
    parts = []
    for run in runs.itertuples(index=False):
        q = store.queries(int(run.run_id))
        if q.empty:
            continue
        parts.append(pd.DataFrame({
            "suite": run.suite, "method": run.method, "scene": run.scene, "seed": int(run.seed),
            "run_id": int(run.run_id), "frame": q["frame_id"].astype(str), "t_err_m": q["t_err_m"].astype(float),
            "r_err_deg": q["r_err_deg"].astype(float), "inliers": q["inliers"].astype(np.int64),
            "seconds": q["seconds"].astype(float),
            "localized": np.isfinite(q["t_err_m"].to_numpy(float)) & np.isfinite(q["r_err_deg"].to_numpy(float)),
            "dcre_mean_px": q["dcre_mean_px"].astype(float), "dcre_max_px": q["dcre_max_px"].astype(float),
        }))
    if not parts:
        where = f"run {run_id}" if run_id is not None else (f"suite {suite!r}" if suite else "the store")
        raise ScrbenchError(f"{store.path}: no per-query results to export in {where}")
    return pd.concat(parts, ignore_index=True)[COLUMNS]


def _format_of(out: Path, fmt: str | None) -> str:
    if fmt is not None:
        return fmt
    return "parquet" if out.suffix.lower() in (".parquet", ".pq") else "csv"


def write_table(table, out: Path, fmt: str) -> None:
    """Write atomically (``scrbench.files``), so an interrupted export leaves no half file."""
    if fmt == "parquet" and importlib.util.find_spec("pyarrow") is None:
        raise ScrbenchError("parquet export needs pyarrow: pip install scrbench[parquet]")
    if out.is_dir():
        raise ScrbenchError(f"{out}: is a directory; give a file name to export to")
    data = (table.to_parquet(None, index=False, engine="pyarrow") if fmt == "parquet"
            else table.to_csv(index=False).encode("utf-8"))
    atomic_write_bytes(out, data)


@click.command()
@click.argument("out", type=click.Path(path_type=Path))
@click.option("--suite", default=None, help="Only this suite's runs (default: every suite).")
@click.option("--run", "run_id", type=int, default=None, help="Only this run (by id).")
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
    fmt = _format_of(out, fmt)
    if fmt == "parquet" and importlib.util.find_spec("pyarrow") is None:
        raise ScrbenchError("parquet export needs pyarrow: pip install scrbench[parquet]")
    with ResultStore(path) as db:
        if suite is not None:  # either spelling (error-mask, error_mask) of a stored suite

            suite = next((s for s in sorted(set(db.runs()["suite"])) if suite_key(s) == suite_key(suite)), suite)
        table = query_table(db, suite=suite, run_id=run_id, methods=list(methods) or None)
    write_table(table, out, fmt)
    if as_json:
        emit_json({"out": str(out), "format": fmt, "queries": len(table), "runs": int(table["run_id"].nunique())})
    else:
        click.echo(f"exported {len(table)} queries of {table['run_id'].nunique()} run(s) to {out} ({fmt})", err=True)
