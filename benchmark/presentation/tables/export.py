"""Writing the tables: per table ``<table>.csv`` (long, numbers as printed, with the spread and the
provenance of every measured number), ``<table>_wide.csv`` (as printed) and ``<table>.tex``
(booktabs LaTeX, label ``tab:<suite>-<table>``); with the spread printed, ``<table>_spread_wide.csv``
and ``<table>_spread.tex`` instead (label ``...-spread``), so the two forms never replace each
other. Its own module so that building (``build``) and typesetting (``latex``) never import each other.

``write_store_tables`` writes one folder per suite (``<out>/<suite>/``): a table mixes no suites, so
no suite's profile, seeds or scenes leak into another's numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from scrbench.benchmark.presentation.tables.build import (
    IMPORTED_FAMILY,
    MEASURED,
    build_table,
    long_to_csv_frame,
    measured_rows,
    table_separation,
    to_wide,
)
from scrbench.benchmark.presentation.tables.latex import table_label, to_latex
from scrbench.benchmark.presentation.tables.reference import TABLES, table_name
from scrbench.errors import ScrbenchError
from scrbench.files import atomic_write_text, ensure_folder
from scrbench.names import path_under

#: The folder of the reported-only tables (no store, or nothing measured).
REPORTED_FOLDER = "reported"


def write_tables(
    out_dir: Path | str,
    store=None,
    *,
    tables: Sequence[str] | None = None,
    suites: Sequence[str] | None = None,
    include_reference: bool = True,
    reference_dir: Path | str | None = None,
    imported: bool = False,
    spread: bool = False,
    measured_only_tables: bool = False,
    cached_times: bool = True,
    figures: Sequence[str] = (),
    separation=None,
) -> list[Path]:
    """Write ``<table>.csv`` (long, numbers as printed), ``<table>_wide.csv`` (as printed) and
    ``<table>.tex`` for each table; returns the paths written. ``measured_only_tables`` skips the
    tables without a measured row; ``spread`` prints ``± std`` (or the interval) in the wide and LaTeX
    forms (the long CSV always has the spread columns), into files of their own (``<table>_spread*``).
    Each file is written atomically: a full disk leaves the previous file (or none), never an empty or
    truncated table. LaTeX labels name the suite (``tab:<suite>-<table>``): the one shown name of
    ``suites``, ``reported`` without a store. ``separation``: the suite's ``table_separation`` (made
    here when None), one for all its tables."""
    from scrbench.benchmark.suites import shown_suite_name

    out = Path(out_dir)
    written: list[Path] = []
    shown = {shown_suite_name(s) for s in suites or ()}
    suite = REPORTED_FOLDER if store is None else (next(iter(shown)) if len(shown) == 1 else None)
    variant = "spread" if spread else ""
    stem = "_spread" if spread else ""
    if store is not None and separation is None:
        separation = table_separation(store, suites, imported)
    for name in [table_name(t) for t in (tables or list(TABLES))]:
        df = build_table(name, store, suites=suites, include_reference=include_reference,
                         reference_dir=reference_dir, imported=imported, figures=figures,
                         cached_times=cached_times, separation=separation)
        if df.empty or (measured_only_tables and measured_rows(df).empty):
            continue
        ensure_folder(out, "tables folder")
        long_path = out / f"{name}.csv"
        atomic_write_text(long_path, long_to_csv_frame(df).to_csv(index=False))
        wide = to_wide(df, name, spread=spread)
        wide_path = out / f"{name}{stem}_wide.csv"
        atomic_write_text(wide_path, wide.cells.to_csv())
        tex_path = out / f"{name}{stem}.tex"
        atomic_write_text(tex_path, to_latex(wide, label=table_label(name, suite, variant)))
        written += [long_path, wide_path, tex_path]
    return written


@dataclass
class SuiteTables:
    """What ``write_store_tables`` did for one suite."""

    suite: str
    folder: Path
    written: list[Path] = field(default_factory=list)
    imported_left_out: int = 0


def stored_suites(store, requested: Sequence[str] | None = None) -> list[str]:
    """The store's suite names with scored runs (``bench`` figures are not a suite of tables), or the
    stored names of ``requested`` (either spelling, ``error-mask`` / ``error_mask``); an unknown suite
    is an error naming the ones the store holds."""
    from scrbench.benchmark.suites import suite_key

    runs = store.runs(status="done")
    scored = runs[runs.get("n_queries", 0).fillna(0) > 0] if "n_queries" in runs else runs.iloc[0:0]
    names = sorted(set(scored["suite"]))
    if not requested:
        return names
    out = []
    for name in requested:
        hits = [s for s in names if suite_key(s) == suite_key(name)]
        if not hits:
            known = ", ".join(names) or "none"
            raise ScrbenchError(f"{store.path}: no scored runs of suite {name!r} (suites in the store: {known})")
        out += [h for h in hits if h not in out]
    return out


def write_store_tables(
    out_dir: Path | str,
    store,
    *,
    suites: Sequence[str] | None = None,
    tables: Sequence[str] | None = None,
    imported: bool = False,
    spread: bool = False,
    include_reference: bool = True,
    reference_dir: Path | str | None = None,
    cached_times: bool = True,
    figures: Sequence[str] = (),
) -> list[SuiteTables]:
    """Per suite (every suite of the store when ``suites`` is None), its tables in
    ``<out_dir>/<suite>/``: each of ``tables`` (default: all) that the suite has a measured row in.
    Suites spelled differently in the store (``error-mask``, ``error_mask``) share a folder."""
    from scrbench.benchmark.suites import shown_suite_name

    out = Path(out_dir)
    names = stored_suites(store, suites)
    by_name: dict[str, list[str]] = {}
    for name in names:
        by_name.setdefault(shown_suite_name(name), []).append(name)
    results = []
    for key, members in by_name.items():
        folder = path_under(out, key)  # a suite named ../x or /tmp/x gets a folder of its own, inside
        separation = table_separation(store, members, imported)
        written = write_tables(folder, store, tables=tables, suites=members, include_reference=include_reference,
                               reference_dir=reference_dir, imported=imported, spread=spread,
                               measured_only_tables=True, figures=figures, cached_times=cached_times,
                               separation=separation)
        left_out = 0
        if not imported:
            runs = store.latest_runs(scored=True, suite=members, family=IMPORTED_FAMILY)
            left_out = len(runs)
        if tables is None or "claims" in tables:
            written += write_claims_table(folder, store, members, label=table_label(CLAIMS_TABLE, key),
                                          separation=separation)
        results.append(SuiteTables(key, folder, written, left_out))
    return results


#: The file stem of the claims table in a suite's tables folder.
CLAIMS_TABLE = "claims"


def write_claims_table(folder: Path | str, store, suites: Sequence[str], label: str = "tab:claims",
                       separation=None) -> list[Path]:
    """``claims.csv`` (one line per claim and scope: the claim's words, methods, figure, values, A - B,
    its interval, the verdict and its basis) and ``claims.tex`` of the paper's claims judged on the
    measured runs of ``suites`` (docs/claims.md); nothing when no claim could be judged there (every
    row ``not run``: the suite ran none of the methods the claims name). ``separation``: the suite's
    ``table_separation``; where its measured runs are the claims' runs, its samples serve both."""
    from scrbench.benchmark.presentation.tables.latex import claims_to_latex
    from scrbench.benchmark.results.claims import judge_claims, load_claims
    from scrbench.benchmark.results.compare import Side, query_errors

    runs = store.latest_runs(scored=True, suite=list(suites))
    runs = runs[runs["family"] != IMPORTED_FAMILY].reset_index(drop=True)
    if runs.empty:
        return []
    samples = None
    if separation is not None:
        measured = separation.runs[separation.runs["source"] == MEASURED]
        if "run_id" in measured and set(measured["run_id"]) == set(runs["run_id"]):
            samples = separation.pair_samples(MEASURED)  # the marks' draws: each pair resampled once for both
    errors = samples.side.errors if samples is not None else query_errors(store, runs)
    side = Side(f"{store.path} suite {', '.join(suites)}", runs, {}, errors)
    table = judge_claims(load_claims(), side, samples=samples).table()
    if (table["verdict"] == "not run").all():
        return []
    folder = Path(folder)
    ensure_folder(folder, "tables folder")
    csv_path, tex_path = folder / f"{CLAIMS_TABLE}.csv", folder / f"{CLAIMS_TABLE}.tex"
    atomic_write_text(csv_path, table.to_csv(index=False))
    atomic_write_text(tex_path, claims_to_latex(table, label=label))
    return [csv_path, tex_path]
