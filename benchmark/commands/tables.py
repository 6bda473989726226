"""``scrbench tables``: the paper's tables as CSV and LaTeX, reported numbers beside measured ones, one
folder per suite (``<out>/tables/<suite>/``; rules: docs/tables.md).

Writes, per table, ``<table>.csv`` (long: the columns of results/reference plus ``source``, the
spread over seeds and the provenance of every measured number), ``<table>_wide.csv`` (as printed)
and ``<table>.tex``. Without ``--store`` the default store is used when it exists; with none, the
tables hold the reported rows only (``<out>/tables/reported/``).
"""

from __future__ import annotations

from pathlib import Path

import click
import pandas as pd

from scrbench import defaults
from scrbench.benchmark.commands.options import (
    emit_json,
    json_option,
    multi_option,
    out_option,
    run_selection,
    selection_options,
    store_option,
    wrote,
)
from scrbench.benchmark.presentation.tables.export import REPORTED_FOLDER, write_kept_store_tables, write_tables
from scrbench.benchmark.presentation.tables.reference import TABLES
from scrbench.benchmark.results.regime import OUT_MARK
from scrbench.benchmark.results.store import ResultStore
from scrbench.errors import DataError


def _table_name(value: str) -> str:
    return value.strip().replace("-", "_")


@click.command()
@store_option(default_note=", when it exists")
@out_option("Folder whose tables/<suite>/ receives the tables")
@multi_option("--table", "tables", choices=list(TABLES), normalize=_table_name, metavar="TABLE",
              help=f"Only these tables ({', '.join(TABLES)}; default: each table the suite has a row in)")
@multi_option("--suite", "suites", metavar="SUITE", help="Only these suites (default: every suite of the store)")
@click.option("--imported", is_flag=True,
              help="Also show runs imported with `scrbench score`, as rows of their own (default: left out).")
@click.option("--spread", is_flag=True,
              help="Print each measured number with its spread in the wide CSV and LaTeX: ± std over seeds, or "
                   "[low, high], the bootstrap interval, where one seed ran (the long CSV always has them).")
@click.option("--no-reference", is_flag=True, help="Measured rows only (no published numbers).")
@multi_option("--figure", "figures", choices=["dcre"], metavar="FIGURE",
              help="Optional figures in the recall cells of the runs that have them: dcre (the DCRE recall after "
                   "the pose recall, 'pose/DCRE')")
@selection_options()
@click.option("--no-cached-times", is_flag=True,
              help="Leave out (print -) the mapping times that the suite's cache of per-image results shortened "
                   "(marked * otherwise); `scrbench run --cold-times` measures them cold.")
@json_option()
def tables(store: Path | None, out: Path | None, tables: tuple[str, ...], suites: tuple[str, ...], imported: bool,
           spread: bool, no_reference: bool, figures: tuple[str, ...], methods: tuple[str, ...],
           scenes: tuple[str, ...], no_cached_times: bool, as_json: bool) -> None:
    """Write the paper's tables (CSV + LaTeX) per suite of the store, joined with results/reference."""

    if store is not None and not store.is_file():
        raise DataError(store, "results database not found")
    path = store or defaults.store_path()
    root = defaults.out_dir(out, path) / "tables"
    payload: dict = {"store": str(path), "suites": []}
    if not path.is_file():
        if no_reference:
            raise DataError(path, "results database not found (and --no-reference leaves nothing to write)")
        if suites:
            raise DataError(path, f"results database not found (it would hold suite {suites[0]!r})")
        click.echo(f"no results database at {path}: writing the reported numbers only", err=True)
        written = write_tables(root / REPORTED_FOLDER, None, tables=list(tables) or None)
        payload["suites"].append({"suite": None, "folder": str(root / REPORTED_FOLDER),
                                  "written": [str(p) for p in written]})
    else:
        with ResultStore(path, migrate=False) as db:
            selection = run_selection(db, methods, scenes)
            results = write_kept_store_tables(root, db, suites=list(suites) or None, tables=list(tables) or None,
                                              imported=imported, spread=spread, include_reference=not no_reference,
                                              figures=figures, cached_times=not no_cached_times, selection=selection)
        if not results:
            click.echo(f"{path}: no scored runs (run `scrbench run` first); nothing to write", err=True)
        for r in results:
            if not r.written:
                click.echo(f"suite {r.suite}: no measured row in "
                           f"{', '.join(tables) if tables else 'any table'}; nothing written", err=True)
            if r.imported_left_out:
                click.echo(f"suite {r.suite}: {r.imported_left_out} imported run(s) left out (--imported shows "
                           "them as rows of their own)", err=True)
            payload["suites"].append({"suite": r.suite, "folder": str(r.folder), "written": [str(p) for p in r.written],
                                      "imported_left_out": r.imported_left_out})
    if as_json:
        emit_json(payload)
    else:
        wrote([p for s in payload["suites"] for p in s["written"]])
        _print_tables(payload["suites"])


def _table_notes(long_csv: Path) -> list[str]:
    """The regime and budget notes under a printed table, from its long CSV: a line per row out of
    regime (the Seeds column's mark), then the table's budget notes."""
    if not long_csv.is_file():
        return []
    long = pd.read_csv(long_csv, keep_default_na=False, dtype=str)
    if "regime" not in long:
        return []
    notes = []
    for (method, regime), _ in long[long["regime"].str.contains("out of regime")].groupby(["method", "regime"]):
        notes.append(f"{OUT_MARK} {method}: {regime} (the regime check: docs/profiles.md)")
    budget = sorted({n for n in long.get("budget_note", pd.Series(dtype=str)) if n})
    notes += [f"budgets: {n}" for n in budget]
    return notes


def _print_tables(suites: list[dict]) -> None:
    """The tables themselves on stdout (the command's result; the files written went to stderr): each
    wide CSV as printed text, under a ``== suite / table ==`` line, its two header rows (block, scene)
    and its row labels (group, method) as columns of their own, no index of pandas'; below it the
    machine state its measured mapping times were taken at (``build.times_note``)."""
    # lazy: the tables package loads pandas' machinery; only printing needs this function
    from scrbench.benchmark.presentation.tables.build import times_note

    blocks = []
    for entry in suites:
        for path in map(Path, entry["written"]):
            if path.name.endswith("_wide.csv"):
                table = pd.read_csv(path, header=[0, 1], index_col=[0, 1], keep_default_na=False, dtype=str)
                title = f"== {entry['suite'] or 'reported'} / {path.name.removesuffix('_wide.csv')} =="
                text = f"{title}\n{printed_wide(table)}"
                long = path.with_name(path.name.replace("_spread_wide.csv", ".csv").replace("_wide.csv", ".csv"))
                timed = any(str(b) == "Mapping Time" for _, b in table.columns)
                note = times_note(pd.read_csv(long)) if timed and long.is_file() else ""
                text += "".join(f"\n{n}" for n in _table_notes(long))
                blocks.append(text + (f"\n{note[:1].upper()}{note[1:]}." if note else ""))
    if blocks:
        click.echo("\n\n".join(blocks))


def printed_wide(table: pd.DataFrame) -> str:
    """A wide table read back from its CSV (two header rows, two index columns) as plain text: the
    block titles over the scene names, the group and method as the first two columns; empty header
    cells stay empty (pandas names them ``Unnamed: ...`` when it reads them)."""

    def clean(name: object) -> str:
        return "" if str(name).startswith("Unnamed:") else str(name)

    flat = table.reset_index()
    flat.columns = pd.MultiIndex.from_tuples(
        [("", clean(b)) if i < 2 else (clean(a), clean(b)) for i, (a, b) in enumerate(flat.columns)])
    header = [flat.columns.get_level_values(0), flat.columns.get_level_values(1)]
    rows = [list(map(str, r)) for r in flat.itertuples(index=False)]
    widths = [max(len(line[i]) for line in (header[1], *rows)) for i in range(len(flat.columns))]
    blocks: dict[str, list[int]] = {}
    for i, title in enumerate(header[0]):
        if title:
            blocks.setdefault(title, []).append(i)
    for title, columns in blocks.items():  # a block at least as wide as its title (its last column widened)
        span = sum(widths[i] for i in columns) + 2 * (len(columns) - 1)
        widths[columns[-1]] += max(0, len(title) - span)
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(line, widths, strict=True)).rstrip()
             for line in (list(header[1]), *rows)]
    # a block's title starts over its first column and runs on over its scenes
    top, at = "", 0
    for i, title in enumerate(header[0]):
        if title and (i == 0 or title != header[0][i - 1]):
            top = top.ljust(at) + title
        at += widths[i] + 2
    return "\n".join([top.rstrip(), *lines]) if top.strip() else "\n".join(lines)
