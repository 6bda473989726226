"""Writing the tables: per table ``<table>.csv`` (long, numbers as printed, with the spread and the
provenance of every measured number), ``<table>_wide.csv`` (as printed) and ``<table>.tex``
(booktabs LaTeX, label ``tab:<suite>-<table>``); with the spread printed, ``<table>_spread_wide.csv``
and ``<table>_spread.tex`` instead (label ``...-spread``), so the two forms never replace each
other. Its own module so that building (``build``) and typesetting (``latex``) never import each other.

``write_store_tables`` writes one folder per suite (``<out>/<suite>/``): a table mixes no suites, so
no suite's profile, seeds or scenes leak into another's numbers.
"""

from __future__ import annotations

import hashlib
import json
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from scrbench.benchmark.presentation.tables.build import (
    IMPORTED_FAMILY,
    MEASURED,
    RunSelection,
    build_table,
    long_to_csv_frame,
    measured_rows,
    reference_rows,
    table_separation,
    to_wide,
)
from scrbench.benchmark.presentation.tables.latex import claims_to_latex, table_label, to_latex
from scrbench.benchmark.presentation.tables.reference import TABLES, table_name
from scrbench.benchmark.presentation.tables.rows import TABLE_ROWS
from scrbench.benchmark.results.compare import Side, query_errors
from scrbench.benchmark.suites import shown_suite_name, suite_key
from scrbench.errors import ScrbenchError
from scrbench.files import atomic_write_text, ensure_folder
from scrbench.names import is_path_component, path_under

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
    texts: dict[Path, str] | None = None,
    selection: RunSelection | None = None,
) -> list[Path]:
    """Write ``<table>.csv`` (long, numbers as printed), ``<table>_wide.csv`` (as printed) and
    ``<table>.tex`` for each table; returns the paths written. ``measured_only_tables`` skips the
    tables without a measured row of a method (the reference rows alone do not count); ``spread``
    prints ``± std`` (or the interval) in the wide and LaTeX forms (the long CSV always has the
    spread columns), into files of their own (``<table>_spread*``).
    Each file is written atomically: a full disk leaves the previous file (or none), never an empty or
    truncated table. LaTeX labels name the suite (``tab:<suite>-<table>``): the one shown name of
    ``suites``, ``reported`` without a store. ``separation``: the suite's ``table_separation`` (made
    here when None), one for all its tables. ``texts``: receives each file's text (what
    ``write_kept_store_tables`` keeps)."""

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
                         cached_times=cached_times, separation=separation, selection=selection)
        if df.empty or (measured_only_tables and not _has_method_rows(df)):
            continue
        ensure_folder(out, "tables folder")
        written.append(_write(out / f"{name}.csv", long_to_csv_frame(df).to_csv(index=False), texts))
        wide = to_wide(df, name, spread=spread)
        written += [_write(out / f"{name}{stem}_wide.csv", wide.cells.to_csv(), texts),
                    _write(out / f"{name}{stem}.tex", to_latex(wide, label=table_label(name, suite, variant)), texts)]
    return written


def _has_method_rows(df) -> bool:
    """Whether a long table has a measured (or imported) row of a method: the reference rows alone,
    which every table has, do not make a suite's table."""
    measured = measured_rows(df)
    return not measured[~reference_rows(measured)].empty


def _write(path: Path, text: str, texts: dict[Path, str] | None) -> Path:
    """``atomic_write_text``, noting the text in ``texts`` (when given); returns ``path``."""
    atomic_write_text(path, text)
    if texts is not None:
        texts[path] = text
    return path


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
    texts: dict[Path, str] | None = None,
    selection: RunSelection | None = None,
) -> list[SuiteTables]:
    """Per suite (every suite of the store when ``suites`` is None), its tables in
    ``<out_dir>/<suite>/``: each of ``tables`` (default: all) that the suite has a measured row in.
    Suites spelled differently in the store (``error-mask``, ``error_mask``) share a folder.
    ``texts``: receives each file's text."""

    out = Path(out_dir)
    names = stored_suites(store, suites)
    by_name: dict[str, list[str]] = {}
    for name in names:
        by_name.setdefault(shown_suite_name(name), []).append(name)
    results = []
    for key, members in by_name.items():
        folder = path_under(out, key)  # a suite named ../x or /tmp/x gets a folder of its own, inside
        separation = table_separation(store, members, imported, selection)
        written = write_tables(folder, store, tables=tables, suites=members, include_reference=include_reference,
                               reference_dir=reference_dir, imported=imported, spread=spread,
                               measured_only_tables=True, figures=figures, cached_times=cached_times,
                               separation=separation, texts=texts, selection=selection)
        left_out = 0
        if not imported:
            runs = store.latest_runs(scored=True, suite=members, family=IMPORTED_FAMILY)
            left_out = len(runs)
        if tables is None or "claims" in tables:
            written += write_claims_table(folder, store, members, label=table_label(CLAIMS_TABLE, key),
                                          separation=separation, texts=texts, selection=selection)
        results.append(SuiteTables(key, folder, written, left_out))
    return results


#: The version of what ``write_kept_store_tables`` keeps (a change makes every kept entry miss).
KEPT_FORMAT = 1
#: The most bytes a kept entry may inflate to (its tables' text: kilobytes for a suite, a few MB for
#: a store of 1,000 runs): an entry that inflates further is not one this wrote (a zlib bomb) and is
#: ignored after this many bytes, never inflated whole.
KEPT_MAX_BYTES = 64 * 2**20
#: The libraries whose versions can change a table's bytes (pandas' CSV writer and its strings,
#: NumPy's numbers and random streams): part of a kept entry's key.
_TABLE_LIBRARIES = ("numpy", "pandas", "pyarrow")


def write_kept_store_tables(
    out_dir: Path | str,
    store,
    *,
    suites: Sequence[str] | None = None,
    tables: Sequence[str] | None = None,
    imported: bool = False,
    spread: bool = False,
    include_reference: bool = True,
    cached_times: bool = True,
    figures: Sequence[str] = (),
    selection: RunSelection | None = None,
) -> list[SuiteTables]:
    """``write_store_tables`` (what ``scrbench tables`` writes), with the files kept in the store's
    ``derived`` table: a second call on an unchanged store writes the kept files, the same bytes,
    without building a table or reading a run (a 1,000-run store: 3 CPU s -> well under 1).

    The entry's key (``_kept_key``) is every run id of the store (runs are never updated and ids
    never reused, so a new, replaced or deleted run changes it), the options, the table rows
    registered in this process, and a fingerprint of the whole installed package (code, published
    numbers, claims) and of Python's and ``_TABLE_LIBRARIES``' versions. One entry per set of
    options: it replaces the previous one (best effort, as every derived result: a read-only or
    locked store writes the tables without keeping them). An entry that does not read back as what
    this function keeps (damaged, or a file name that is not a plain ``.csv`` or ``.tex`` one) is
    ignored and replaced."""

    options: dict[str, Any] = {"suites": None if suites is None else list(suites),
               "tables": None if tables is None else list(tables),
               "imported": bool(imported), "spread": bool(spread), "include_reference": bool(include_reference),
               "cached_times": bool(cached_times), "figures": list(figures)}
    if selection:  # (an entry of the whole store keeps its key of before)
        options["selection"] = selection.to_json()
    prefix, key = _kept_key(store, options)
    kept = store.derived(key)
    results = _write_kept(Path(out_dir), kept) if kept is not None else None
    if results is not None:
        return results
    texts: dict[Path, str] = {}
    written_options = {k: v for k, v in options.items() if k != "selection"}
    results = write_store_tables(out_dir, store, texts=texts, selection=selection, **written_options)
    entry = {"format": KEPT_FORMAT, "suites": [
        {"suite": r.suite, "imported_left_out": r.imported_left_out,
         "files": [[p.name, texts[p]] for p in r.written]} for r in results]}
    store.store_derived(key, zlib.compress(json.dumps(entry).encode("utf-8")), replaces=prefix)
    return results


def _kept_key(store, options: dict) -> tuple[str, str]:
    """(the prefix of the options' entries, the key of this store state's entry) in ``derived``."""
    # here, not at the top: the package's fingerprint is read only by the calls that keep tables
    from scrbench.fingerprints import package_fingerprint

    rows = {table: list(registry.items()) for table, registry in TABLE_ROWS.items()}
    prefix = "tables:" + hashlib.sha256(json.dumps(["tables", KEPT_FORMAT, options]).encode()).hexdigest()[:32] + ":"
    state = [package_fingerprint(*_TABLE_LIBRARIES), rows, store.run_ids()]
    return prefix, prefix + hashlib.sha256(json.dumps(state).encode()).hexdigest()


def _write_kept(out: Path, kept: bytes) -> list[SuiteTables] | None:
    """Write the files of a kept entry (``write_kept_store_tables``) under ``out`` as
    ``write_store_tables`` wrote them; None, with nothing written, when the entry is not one."""
    try:
        inflate = zlib.decompressobj()
        text = inflate.decompress(kept, KEPT_MAX_BYTES)
        if inflate.unconsumed_tail or not inflate.eof:  # larger than any entry this writes, or cut short
            return None
        entry = json.loads(text.decode("utf-8"))
        suites = [(str(s["suite"]), int(s["imported_left_out"]), [(str(n), str(t)) for n, t in s["files"]])
                  for s in entry["suites"]] if entry["format"] == KEPT_FORMAT else None
    except (zlib.error, UnicodeDecodeError, ValueError, KeyError, TypeError, RecursionError):
        return None
    if suites is None or not all(is_path_component(name) and name.endswith((".csv", ".tex"))
                                 for _, _, files in suites for name, _ in files):
        return None
    results = []
    for suite, left_out, files in suites:
        folder = path_under(out, suite)
        if files:
            ensure_folder(folder, "tables folder")
        results.append(SuiteTables(suite, folder, [_write(folder / name, text, None) for name, text in files],
                                   left_out))
    return results


#: The file stem of the claims table in a suite's tables folder.
CLAIMS_TABLE = "claims"


def write_claims_table(folder: Path | str, store, suites: Sequence[str], label: str = "tab:claims",
                       separation=None, texts: dict[Path, str] | None = None,
                       selection: RunSelection | None = None) -> list[Path]:
    """``claims.csv`` (one line per claim and scope: the claim's words, methods, figure, values, A - B,
    its interval, the verdict and its basis) and ``claims.tex`` of the paper's claims judged on the
    measured runs of ``suites`` (docs/claims.md); nothing when no claim could be judged there (every
    row ``not run``: the suite ran none of the methods the claims name). ``separation``: the suite's
    ``table_separation``; where its measured runs are the claims' runs, its samples serve both.
    ``texts``: receives each file's text."""
    # here, not at the top: claims imports tables.placement, and loading the tables package loads this module
    from scrbench.benchmark.presentation.claims import judge_claims, load_claims

    runs = store.latest_runs(scored=True, suite=list(suites))
    runs = runs[runs["family"] != IMPORTED_FAMILY].reset_index(drop=True)
    if selection:  # `tables --methods/--scenes`: the claims over the runs shown
        runs = selection.apply(runs).reset_index(drop=True)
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
    return [_write(folder / f"{CLAIMS_TABLE}.csv", table.to_csv(index=False), texts),
            _write(folder / f"{CLAIMS_TABLE}.tex", claims_to_latex(table, label=label), texts)]
