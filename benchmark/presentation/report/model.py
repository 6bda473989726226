"""What the HTML report shows, read from the store: every run, the latest done run per (method,
scene, seed) (``ResultStore.latest_runs``, the one definition of "current" that the tables use too),
failed jobs and ``scrbench bench`` figures up front; per-query rows only when a page or a figure
that is not already drawn needs them (``query_errors``, ``query_centres``), one run at a time.

Why on demand: a store of 1,000 runs x 2,000 queries holds two million rows, and a report of an
unchanged store draws nothing new (its figures and pages are keyed by the runs they show), so it
need not read them at all; a changed run reads its own rows once.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from scrbench.benchmark.presentation.tables.rows import TABLE_ROWS
from scrbench.benchmark.results.provenance import EXPANDER_KEYS, POSE_SOLVER_KEYS, config_value

__all__ = ["EXPANDER_KEYS", "POSE_SOLVER_KEYS", "RUN_COLUMNS", "ReportData", "config_value", "first_line",
           "load_report_data", "summary_figures", "when"]

#: Columns of ``ResultStore.runs()`` that are the run's record, not summary figures.
RUN_COLUMNS = ("run_id", "suite", "method", "family", "config", "config_hash", "scene", "dataset", "seed",
               "profile", "code_version", "device", "host", "backbone", "started_at", "finished_at", "status",
               "error", "mapping_s", "model_bytes", "scene_path", "extra", "size_mib", "mapping_min")


def first_line(text: Any) -> str:
    """A failure's one-line reason (the error text's first non-empty line)."""
    if not isinstance(text, str) or not text.strip():
        return "-"
    return next(line.strip() for line in text.splitlines() if line.strip())


def when(ts: Any) -> str:
    if ts is None or (isinstance(ts, float) and not np.isfinite(ts)):
        return "-"
    return time.strftime("%Y-%m-%d %H:%M", time.localtime(float(ts)))


def summary_figures(run: pd.Series) -> dict[str, float]:
    """A run's summary keys (what ``ResultStore.record`` stored), without the record's own columns."""
    out = {}
    for key, value in run.items():
        if key in RUN_COLUMNS or not isinstance(value, (int, float, np.integer, np.floating)):
            continue
        if isinstance(value, bool) or pd.isna(value):
            continue
        out[key.removeprefix("summary_")] = float(value)
    return out


@dataclass
class ReportData:
    """The store's contents as the report needs them."""

    store_path: Path
    runs: pd.DataFrame          # every run (done and failed), with summary columns
    latest: pd.DataFrame        # latest done scored run per (suite, method, scene, seed)
    bench: pd.DataFrame         # latest stored `scrbench bench` figures per host
    suites: list[str] | None
    store: Any = None           # the open ResultStore the rows are read from (None: no per-query rows)
    selection: Any = None       # tables.build.RunSelection: only these methods and scenes (None: all)
    _queries: dict[int, pd.DataFrame] = field(default_factory=dict)
    _by_key: dict[tuple[str, str], pd.DataFrame] | None = None
    _by_id: dict[int, pd.Series] | None = None
    _per_suite: dict[str, ReportData] = field(default_factory=dict)

    def attach(self, store: Any) -> None:
        """Read per-query rows from ``store`` from now on, with nothing kept from the previous one: a
        forked render process opens its own connection (SQLite's must not cross a fork)."""
        self.store = store
        self._queries = {}
        self._per_suite = {}

    @property
    def failed(self) -> pd.DataFrame:
        return self.runs[self.runs["status"] == "failed"]

    @property
    def scenes(self) -> list[str]:
        return sorted(self.latest["scene"].unique())

    @property
    def methods(self) -> list[str]:
        """Methods of the scored runs, in the paper tables' order, then by name."""

        known = list(dict.fromkeys(m for rows in TABLE_ROWS.values() for m in rows))
        names = set(self.latest["method"])
        return [m for m in known if m in names] + sorted(names - set(known))

    @property
    def suite_names(self) -> list[str]:
        """The suites with scored runs: a table or scene page shows one section per suite, never one
        suite's rows beside another's (another suite is another experiment: profile, epochs, seeds)."""
        return sorted(self.latest["suite"].unique())

    def for_suite(self, suite: str) -> ReportData:
        """This data narrowed to one suite's latest runs (per-query rows shared, not read again); made
        once per suite (every run page asks for its suite's, and each narrowing groups its runs anew)."""
        if suite not in self._per_suite:
            self._per_suite[suite] = dataclasses.replace(
                self, latest=self.latest[self.latest["suite"] == suite].reset_index(drop=True), suites=[suite],
                _by_key=None, _by_id=None, _per_suite={})
        return self._per_suite[suite]

    def query_errors(self, run_id: int) -> pd.DataFrame:
        """A run's per-query errors without poses (``ResultStore.query_errors``: what a run page ranks
        its queries by and a scene's curves draw); the last few are kept, since a scene's figure and
        its runs' pages may ask for the same runs one after another."""
        run_id = int(run_id)
        if run_id not in self._queries:
            if self.store is None:
                return _EMPTY_QUERIES
            if len(self._queries) >= _KEPT_RUNS:
                self._queries.pop(next(iter(self._queries)))
            self._queries[run_id] = self.store.query_errors(run_id)
        return self._queries[run_id]

    def query_centres(self, run_id: int) -> tuple[list[str], np.ndarray]:
        """A run's query frame ids and ground-truth camera centres (``ResultStore.query_centres``)."""
        if self.store is None:
            return [], np.zeros((0, 3))
        return self.store.query_centres(int(run_id))

    def run(self, run_id: int) -> pd.Series:
        if self._by_id is None:
            self._by_id = {int(r["run_id"]): r for _, r in self.runs.iterrows()}
        return self._by_id[int(run_id)]

    def scene_runs(self, scene: str) -> pd.DataFrame:
        return self.latest[self.latest["scene"] == scene]

    def seed_runs(self, method: str, scene: str) -> pd.DataFrame:
        """The latest run of every seed of (method, scene), by seed."""
        if self._by_key is None:  # grouped once: every table cell and scene row asks
            self._by_key = {key: grp.sort_values("seed") for key, grp in self.latest.groupby(["method", "scene"])}
        return self._by_key.get((method, scene), self.latest.iloc[0:0])


#: Runs whose per-query errors ``ReportData`` keeps at once: a scene's runs, read by its curves, are still
#: kept when its run pages render right after (100 runs a scene in a 1,000-run store; 2,000 rows a run
#: are about 0.3 MB).
_KEPT_RUNS = 128
_EMPTY_QUERIES = pd.DataFrame(columns=["frame_id", "t_err_m", "r_err_deg", "inliers", "seconds"])


def load_report_data(store, suites: Sequence[str] | None = None, selection=None) -> ReportData:
    """The runs the report shows from an open ``ResultStore`` (optionally only some suites' runs, and
    only the methods and scenes of ``selection``, a ``tables.build.RunSelection``; the ``bench``
    suite's figures are always included); per-query rows are read from ``store`` on demand, so it
    must stay open while the report renders."""
    wanted = list(suites) if suites else None
    runs = store.runs(suite=wanted)
    # the latest run per key *within each suite*: a suite's run is not superseded by another suite's
    done_suites = sorted(set(runs.loc[runs["status"] == "done", "suite"]) - {"bench"})
    latest = pd.concat([store.latest_runs(scored=True, suite=[s]) for s in done_suites] or [store.latest_runs(
        scored=True, suite=wanted)], ignore_index=True)
    bench = store.latest_runs(suite="bench", method="bench")
    if selection:
        runs = selection.apply(runs).reset_index(drop=True)
        latest = selection.apply(latest).reset_index(drop=True)
    if wanted and "bench" not in wanted:
        runs = pd.concat([runs, store.runs(suite="bench")], ignore_index=True)
    return ReportData(Path(store.path), runs, latest, bench, wanted, store=store, selection=selection or None)
