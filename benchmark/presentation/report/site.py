"""The static HTML report: ``write_html_report`` renders a site from a results store, and
``write_compare_html`` a ``scrbench compare`` result, into a folder that works from ``file://``.

Pages (flat, so every link is a plain file name):

- ``index.html``: suites and runs in the store (when, host, device, harness version, profile, backbone,
  expander, pose solver), failed jobs with their one-line reasons;
- ``table-<name>.html``: each paper table as printed, measured rows beside the reported ones, every
  measured cell linked to its run page, ``± std`` over seeds;
- ``scene-<scene>.html``: cumulative error curves of every method and a sortable table of them;
- ``run-<id>.html``: a run's error curves and trajectory (drawn by the browser, ``browser_plots``: the
  matplotlib files of 1,000 runs were most of a report's time and size), its worst / median / best
  queries with thumbnails (a fixed
  number: the page is bounded by what a person looks at, ``SHOWN_PER_GROUP``), EGFS mask rounds
  and confidence; a failed run's reason and traceback; at most ``MAX_RUN_PAGES`` run pages;
- ``bench.html``: ``scrbench bench`` figures against their limits;
- ``history.html``: median translation error of every run over time and commits, per scene, with CIs;
- ``claims.html``: the paper's claims judged on each suite (``benchmark/presentation/claims.py``), linked from the
  overview; also written alone by ``scrbench claims --html``;
- ``compare.html``: written by ``scrbench compare --html``.

A render into the folder of a previous one is incremental: figures are named by what they show,
and run and table pages whose inputs did not change are kept with their files (``_Site.reuse``).

Nothing loads from the network: CSS and JS are the package's own files (``assets/``), figures are SVG,
pictures JPEG, plot data JSON in the pages and scripts under ``data/``, all under the site's folder.
Templates: ``templates/`` (Jinja2, autoescaped).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import multiprocessing
import os
import re
import sys
import time
import zipfile
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import jinja2
import matplotlib
import numpy as np
import pandas as pd

from scrbench.benchmark.execution.cpus import usable_cpus
from scrbench.benchmark.perf import targets
from scrbench.benchmark.presentation import plots
from scrbench.benchmark.presentation.claims import PairSamples, judge_claims, load_claims, visible
from scrbench.benchmark.presentation.history import (
    COLUMNS,
    DEFAULT_FIGURE,
    history_figure,
    history_points,
    history_rows,
)
from scrbench.benchmark.presentation.report import browser_plots
from scrbench.benchmark.presentation.report.assets_out import MANIFEST, SiteFiles, content_key
from scrbench.benchmark.presentation.report.model import (
    EXPANDER_KEYS,
    POSE_SOLVER_KEYS,
    ReportData,
    config_value,
    first_line,
    load_report_data,
    summary_figures,
    when,
)
from scrbench.benchmark.presentation.report.paper_tables import html_table, recall_title, scene_rows
from scrbench.benchmark.presentation.report.privacy import alias_hosts, hide_paths, host_aliases
from scrbench.benchmark.presentation.tables.build import IMPORTED_FAMILY, REPORTED, build_table, times_note
from scrbench.benchmark.presentation.tables.export import stored_suites
from scrbench.benchmark.presentation.tables.reference import TABLES, format_value
from scrbench.benchmark.presentation.tables.rows import REFERENCE_FOOTNOTE, REFERENCE_LABELS, REFERENCE_NOTES
from scrbench.benchmark.results.compare import Side, StoredErrors, derived_key
from scrbench.benchmark.results.provenance import describe_changes, profile_changes
from scrbench.benchmark.results.regime import budget_text, figures_text, regime_text, run_budget, run_regime
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.bootstrap import (
    DEFAULT_LEVEL,
    DEFAULT_RESAMPLES,
    DEFAULT_SEED,
    LEVEL_KEY,
    RESAMPLES_KEY,
    ci_keys,
    is_interval_key,
)
from scrbench.errors import ScrbenchError
from scrbench.files import atomic_folder, atomic_write_bytes, atomic_write_text
from scrbench.names import file_name, inside, path_component
from scrbench.version import __version__

HERE = Path(__file__).resolve().parent
ASSETS = ("report.css", "report.js", "plots.js")
#: Runs from which the scene and run pages render in several processes (``render_workers``): below it
#: starting them costs more than it saves.
PARALLEL_MIN_RUNS = 200
MAX_WORKERS = 4
#: Queries a run page shows per group (worst, around the median, best), each with its thumbnail: the
#: page is bounded by what a person looks at, not by the run's size (all rows: ``scrbench export``).
SHOWN_PER_GROUP = 4
#: Run pages a report renders at most (the most recent runs); the index says how many were left out.
MAX_RUN_PAGES = 5000
#: Rows of the overview's run list shown at a time (``report.js`` pages and filters it in the browser;
#: without JavaScript every row shows).
RUNS_PAGE_SIZE = 100
#: Verdicts of ``scrbench compare`` and how the compare page styles them.
BAD_VERDICTS = ("regressed", "missing", "failed")


# -- links -----------------------------------------------------------------------------------------------


def run_href(run_id: int) -> str:
    return f"run-{int(run_id)}.html"


def scene_href(scene: str) -> str:
    return file_name(scene, prefix="scene-", suffix=".html")


def table_href(name: str) -> str:
    return f"table-{name}.html"


def method_anchor(method: str) -> str:
    return "m-" + path_component(method)


# -- rendering --------------------------------------------------------------------------------------------


def _number(value: Any, digits: int = 3) -> str:
    """A figure for a table cell: 4 significant digits, "-" for missing, "inf" for infinite."""
    if value is None or isinstance(value, str):
        return "-" if value in (None, "") else str(value)
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    if math.isnan(v):
        return "-"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if float(v).is_integer() and abs(v) < 1e9:
        return str(int(v))
    return f"{v:.{digits + 1}g}"


#: Summary figures printed with the tables' decimals (``format_value``): a recall of 15.0 reads "15.0" on
#: every page, never "15" on one and "15.0" on another.
_ACCURACY_PREFIXES = ("median_t_cm", "median_r_deg", "recall_", "localized_pct")


def _figure(value: Any, key: str) -> str:
    """A named summary figure: the tables' decimals for accuracy figures, ``_number`` for the rest."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and str(key).startswith(_ACCURACY_PREFIXES):
        return format_value(float(value), str(key)) or "-"
    return _number(value)


def _sort_value(value: Any) -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "" if value is None else str(value)
    if math.isnan(v):
        return ""
    return "Infinity" if v == math.inf else ("-Infinity" if v == -math.inf else repr(v))


@functools.cache
def _environment() -> jinja2.Environment:
    """One environment per process: templates compile once, not once per render."""
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(HERE / "templates")),
                             autoescape=jinja2.select_autoescape(["html"]), undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True)
    env.filters["num"] = _number
    env.filters["sortval"] = _sort_value
    env.filters["when"] = when
    env.filters["metric"] = lambda v, m: format_value(v, m) or "-"
    env.filters["figure"] = _figure
    # plot data on the run pages: compact JSON (``tojson`` still escapes <, >, & and ')
    env.policies["json.dumps_kwargs"] = {"sort_keys": True, "separators": (",", ":")}
    return env


class _Site:
    """One render: the pages written, and what every page's navigation lists."""

    def __init__(self, out: Path, data: ReportData | None, title: str, show_paths: bool = False):
        self.out = out
        self.show_paths = show_paths
        self.env = _environment()
        self.files = SiteFiles(out)
        self.data = data
        self.title = title
        self.pages: list[Path] = []
        self.assets: list[Path] = []
        self.nav: dict[str, Any] = {"report": data is not None, "tables": [], "scenes": [], "bench": False,
                                    "history": False, "compare": (out / "compare.html").is_file(), "claims": False}
        self.left_out = 0              # runs without a page (beyond MAX_RUN_PAGES)
        self.paged_runs: set[int] = set()
        self.reused_pages = 0
        self._mark = 0

    @property
    def store_data(self) -> ReportData:
        """The store's data, for the pages only a report of a store has (compare and claims pages render
        without one)."""
        if self.data is None:
            raise ScrbenchError("this page of the report needs a results store")
        return self.data

    def nav_signature(self) -> str:
        """What every page's navigation shows: a page made under another one is stale."""
        return content_key(self.nav, self.title, self.show_paths, str(self.data.store_path) if self.data else "")

    def reuse(self, name: str, key: str) -> bool:
        """Keep the previous render's page ``name`` when it was made from ``key`` and every file it
        points at is still there; those files then count as used (not pruned)."""
        prev = self.files.previous_pages.get(name)
        path = self.out / name
        if not prev or prev.get("key") != key or not path.is_file():
            return False
        assets = [self.out / rel for rel in prev.get("assets", [])]
        if not all(a.is_file() for a in assets):
            return False
        self.files.used.update(assets)
        self.files.pages[name] = prev
        self.pages.append(path)
        self.reused_pages += 1
        return True

    def begin_page(self) -> None:
        """Files claimed from here until ``write(..., key=...)`` belong to that page."""
        self._mark = len(self.files.claimed)

    def write(self, name: str, template: str, key: str | None = None, **context: Any) -> Path:

        html = self.env.get_template(template).render(
            nav=self.nav, site_title=self.title, page=name, version=__version__,
            generated=time.strftime("%Y-%m-%d %H:%M"), store=str(self.data.store_path) if self.data else "",
            **context)
        if not self.show_paths:  # a shared report names no folder of the machine (report/privacy.py)
            html = hide_paths(html)
        path = self.out / name
        inside(self.out, path)  # never through a link out of the site
        atomic_write_text(path, html)
        self.pages.append(path)
        if key is not None:
            self.files.pages[name] = {"key": key, "assets": sorted(set(self.files.claimed[self._mark:]))}
        return path

    def copy_assets(self) -> None:
        folder = self.out / "assets"
        for name in ASSETS:
            inside(self.out, folder / name)  # ``assets/`` a link to elsewhere: refused, never written through
            atomic_write_bytes(folder / name, (HERE / "assets" / name).read_bytes())
            self.assets.append(folder / name)


@functools.cache
def _template_fingerprint() -> str:
    """A hash of the templates: a changed template re-renders the pages kept from a previous render."""

    h = hashlib.sha256()
    for path in sorted((HERE / "templates").glob("*.html")):
        h.update(path.read_bytes())
    h.update(Path(__file__).read_bytes())
    return h.hexdigest()[:12]


@functools.cache
def _tables_fingerprint() -> str:
    """A hash of what a paper table page is made from besides the runs: the published numbers and the
    code that builds and prints the tables."""

    h = hashlib.sha256()
    reference = Path(str(resources.files("scrbench.reference")))
    tables = HERE.parent / "tables"
    for path in [*sorted(reference.glob("*")), *sorted(tables.glob("*.py")), HERE / "paper_tables.py"]:
        if path.is_file():
            h.update(path.name.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:12]


# -- the store's report ----------------------------------------------------------------------------------------


def write_html_report(store_path: Path | str, out: Path | str, suites: Sequence[str] | None = None,
                      title: str = "scrbench report", show_paths: bool = False, selection=None) -> Path:
    """Render the report of everything the store holds (or only ``suites``' runs) into ``out``;
    returns the path of ``index.html``. Without ``show_paths`` no page shows an absolute path or a
    host name (``report/privacy.py``)."""

    store_path = Path(store_path)
    if not store_path.is_file():
        raise ScrbenchError(f"{store_path}: results database not found")
    out = Path(out)
    with ResultStore(store_path, migrate=False) as store:
        data = load_report_data(store, suites, selection)
        if out.is_dir() and any(out.iterdir()) and not (out / MANIFEST).is_file():
            # a folder of other files, not a report: rendered into, as it always was (never swapped away)
            return _render_store(out, data, title, show_paths)
        # a previous report (or none): rendered beside it and swapped in whole, so an interrupted
        # render leaves the previous report as it was, never half old and half new
        with atomic_folder(out) as stage:
            index = _render_store(stage, data, title, show_paths)
        return out / index.relative_to(stage)


def _render_store(out: Path, data: ReportData, title: str, show_paths: bool) -> Path:
    """Every page of the store's report (``data.store`` open: per-query rows are read on demand)."""

    if not show_paths:
        alias_hosts(host_aliases(data.runs, data.latest, data.bench), data.runs, data.latest, data.bench)
    site = _Site(out, data, title, show_paths)
    site.nav["tables"] = [(name, table_href(name)) for name in TABLES]
    site.nav["scenes"] = [(scene, scene_href(scene)) for scene in data.scenes]
    site.nav["bench"] = True
    site.nav["history"] = True
    claims = _judged_suites(data.store, data.suites)
    site.nav["claims"] = bool(claims)  # before any page: every page's navigation links it
    styles = plots.method_styles(data.methods)

    shown = data.latest.sort_values(["finished_at", "run_id"]).tail(MAX_RUN_PAGES)
    site.left_out = len(data.latest) - len(shown)
    site.paged_runs = {int(r) for r in shown["run_id"]}
    scenes = [(scene, [int(r) for r in shown.loc[shown["scene"] == scene, "run_id"]]) for scene in data.scenes]
    _render_scenes(site, scenes, styles, render_workers(len(shown)))
    for run_id in data.failed["run_id"]:
        _failed_page(site, int(run_id))
    listing = data.runs[["run_id", "finished_at", "status"]].to_numpy().tolist()
    for name in TABLES:
        key = content_key("table-page", name, _template_fingerprint(), _tables_fingerprint(), site.nav_signature(),
                          data.suites, listing, "per-suite")
        if site.reuse(table_href(name), key):
            continue  # no run changed: the tables built from them are the same
        site.begin_page()
        # one table per suite (the reported rows alone where no suite has a row): suites never mix;
        # the optional figures too: a run scored with DCRE shows it beside its recall
        per_suite: list[tuple[str | None, pd.DataFrame]] = [
            (suite, build_table(name, data.store, suites=[suite], figures=("dcre",), selection=data.selection))
            for suite in data.suite_names]
        per_suite = [(suite, df) for suite, df in per_suite if (df["source"] != REPORTED).any()] or [
            (None, build_table(name, data.store, suites=list(data.suites) if data.suites else None, figures=("dcre",),
                               selection=data.selection))]
        sections = [{"suite": suite, "table": html_table(df, TABLES[name], data.for_suite(suite) if suite else data,
                                                         run_href),
                     "times": times_note(df) if TABLES[name].show_size_time else ""} for suite, df in per_suite]
        site.write(table_href(name), "table.html", key=key, title=f"Table: {name}", table=sections[0]["table"],
                   sections=sections)
    _bench_page(site)
    _history_page(site, styles)
    if claims:
        _claims_page(site, claims)
    _index_page(site)
    site.copy_assets()
    site.files.prune(keep=set(site.pages) | set(site.assets))
    return out / "index.html"


# -- the scenes' and runs' pages, in worker processes ----------------------------------------------------


def render_workers(n_runs: int) -> int:
    """Processes that render the scene and run pages: one per usable CPU (at most ``MAX_WORKERS``) for
    a store of at least ``PARALLEL_MIN_RUNS`` runs on Linux (the workers are forked, which shares
    the loaded data without pickling it), else 1. ``SCRBENCH_REPORT_WORKERS`` overrides it."""
    override = os.environ.get("SCRBENCH_REPORT_WORKERS", "").strip()
    if override:
        cpus = usable_cpus()
        try:
            workers = int(override)
        except ValueError:
            raise ScrbenchError(f"SCRBENCH_REPORT_WORKERS={override!r}: not a number of processes") from None
        if not 1 <= workers <= cpus:  # more would only share the same CPUs, and fork that many copies
            raise ScrbenchError(f"SCRBENCH_REPORT_WORKERS={override!r}: must be 1..{cpus} (this machine's usable "
                                "CPUs)")
        return workers
    if not sys.platform.startswith("linux") or n_runs < PARALLEL_MIN_RUNS:
        return 1
    return max(1, min(MAX_WORKERS, len(os.sched_getaffinity(0))))


def _render_scenes(site: _Site, scenes: list[tuple[str, list[int]]], styles: dict[str, plots.Style],
                   workers: int) -> None:
    """Each scene's page, then its runs' pages (the errors its curves read are still kept for them).
    With several ``workers`` the scenes are split between forked processes by their numbers of runs,
    and what each wrote is merged into ``site`` as if rendered here: the pages are the same files."""
    scales = _ErrorScales(site.store_data)
    if workers <= 1 or len(scenes) < 2:
        _render_scene_group(site, scenes, styles, scales)
        return
    for scene, _ in scenes:  # found (and kept in the store) here, where the store is writable
        scales[scene]
    groups: list[list[tuple[str, list[int]]]] = [[] for _ in range(min(workers, len(scenes)))]
    loads = [0] * len(groups)
    for scene, run_ids in sorted(scenes, key=lambda s: -len(s[1])):  # largest first, to the least loaded
        k = loads.index(min(loads))
        groups[k].append((scene, run_ids))
        loads[k] += len(run_ids) + 1
    global _FORKED
    _FORKED = (site, styles, scales)
    try:
        with multiprocessing.get_context("fork").Pool(len(groups)) as pool:
            done = pool.map(_forked_scene_group, groups, chunksize=1)
    finally:
        _FORKED = None
    for pages, used, entries, reused_pages, drawn, reused in done:
        site.pages.extend(pages)
        site.files.used.update(used)
        site.files.pages.update(entries)
        site.reused_pages += reused_pages
        site.files.drawn += drawn
        site.files.reused += reused


#: What a forked worker renders with (set by ``_render_scenes`` in the parent just before the fork).
_FORKED: tuple[_Site, dict[str, plots.Style], _ErrorScales] | None = None


def _forked_scene_group(group: list[tuple[str, list[int]]]) -> tuple:
    """A worker's scenes and runs, on its own read-only connection to the store; returns what
    it wrote (pages, files used, manifest entries, counters) for the parent to merge."""
    assert _FORKED is not None
    site, styles, scales = _FORKED
    site.pages, site.reused_pages = [], 0
    site.files.used, site.files.claimed, site.files.pages = set(), [], {}
    site.files.drawn = site.files.reused = 0
    with ResultStore(site.store_data.store_path, readonly=True) as store:
        site.store_data.attach(store)
        _render_scene_group(site, group, styles, scales)
    return (site.pages, site.files.used, site.files.pages, site.reused_pages, site.files.drawn,
            site.files.reused)


def _render_scene_group(site: _Site, scenes: list[tuple[str, list[int]]], styles: dict[str, plots.Style],
                        scales: _ErrorScales) -> None:
    for scene, run_ids in scenes:
        _scene_page(site, scene, styles)
        for run_id in run_ids:
            _run_page(site, run_id, scales)


class _ErrorScales:
    """Per scene, the span (cm) of the trajectories' colour scale: the finite errors of the scene's
    runs, which SQLite finds (``error_range``, 80 ms for 100 runs of 2,000 queries). One scale per
    scene: a colour means the same error on each of its runs' trajectories. Every run page's key
    holds it, so an unchanged report needs it too: the store keeps it as a derived result under
    the scene's run ids (runs are immutable and ids never reused, so the ids fix the errors)."""

    def __init__(self, data: ReportData):
        self.data = data
        self._scales: dict[str, tuple[float, float] | None] = {}

    def __getitem__(self, scene: str) -> tuple[float, float] | None:
        if scene not in self._scales:
            ids = sorted(self.data.scene_runs(scene)["run_id"].astype(int).tolist())
            store = self.data.store
            span: list[float] = []  # no finite error (or no store): no scale
            if store is not None:
                key = derived_key("report-error-range", ids)
                kept = _kept_range(store.derived(key))
                if kept is None:
                    found = store.error_range(ids)
                    kept = [] if found is None else [float(found[0]), float(found[1])]
                    store.store_derived(key, json.dumps(kept).encode())
                span = kept
            self._scales[scene] = plots.error_span(100.0 * np.array(span)) if span else None
        return self._scales[scene]


def _kept_range(kept: bytes | None) -> list[float] | None:
    """A kept error range: [low, high] metres, [] for a scene without a finite error; None when
    nothing usable is kept (never kept, or not what ``_ErrorScales`` writes: recomputed)."""
    try:
        value = json.loads(kept) if kept is not None else None
    except (ValueError, RecursionError):  # RecursionError: JSON nested too deep
        return None
    if value == [] or (isinstance(value, list) and len(value) == 2 and all(
            isinstance(v, float) and math.isfinite(v) for v in value) and value[0] <= value[1]):
        return value
    return None


def _scene_signature(data: ReportData, scene: str) -> list:
    """What a scene's shared pictures depend on: its runs and when each finished."""
    runs = data.scene_runs(scene)
    return sorted(zip(runs["run_id"].astype(int).tolist(), runs["finished_at"].tolist(), strict=True))


def _summary_errors(runs: pd.DataFrame, order: list[str]) -> list[plots.MethodErrors]:
    """Per method, the stored per-seed summaries without the per-query arrays: what a scene's
    legend and caption print, known without reading a query."""
    out = []
    for method in order:
        errs = plots.MethodErrors(method)
        for row in runs[runs["method"] == method].sort_values("seed").itertuples(index=False):
            errs.seeds.append(int(row.seed))
            for attr in ("median_t_cm", "median_r_deg", "localized_pct"):
                getattr(errs, attr).append(float(getattr(row, attr, float("nan"))))
        if errs.seeds:
            out.append(errs)
    return out


def _scene_page(site: _Site, scene: str, styles: dict[str, plots.Style]) -> None:
    """One section per suite that ran on the scene (its method table and its curves): a suite's rows
    never stand beside another's as if one experiment."""
    sections = []
    for suite in site.store_data.suite_names:
        data = site.store_data.for_suite(suite)
        runs = data.scene_runs(scene)
        if runs.empty:
            continue
        order = [m for m in data.methods if m in set(runs["method"])]
        errors = _summary_errors(runs, order)
        figure = None
        if errors:
            key = content_key("cumulative", suite, scene, _scene_signature(data, scene),
                              [(m, dataclasses.astuple(styles[m])) for m in order])

            def draw(runs: pd.DataFrame = runs, order: list[str] = order, data: ReportData = data) -> Any:
                # the defaults bind this iteration's values: the figure is drawn (if at all) right away
                return plots.cumulative_figure(scene, plots.scene_errors(runs, data.query_errors, order), styles)

            figure = site.files.figure(f"cumulative-{suite}-{scene}", key, draw)
        recalls, rows = scene_rows(data, scene, run_href)
        sections.append({
            "suite": suite, "anchor": "suite-" + path_component(suite), "figure": figure,
            "figure_alt": _cumulative_alt(scene, errors), "rows": rows,
            "recalls": [(c, recall_title(c)) for c in recalls],
            "legend": [{"method": e.method, "label": e.label(), "style": styles[e.method]} for e in errors]})
    runs = site.store_data.scene_runs(scene)
    site.write(scene_href(scene), "scene.html", title=f"Scene {scene}", scene=scene, sections=sections,
               method_anchor=method_anchor, dataset=", ".join(sorted(set(runs["dataset"]))))


def _cumulative_alt(scene: str, errors: list[plots.MethodErrors]) -> str:
    if not errors:
        return ""
    best = min(errors, key=lambda e: plots.mean_std(e.median_t_cm)[0])
    return (f"Cumulative translation and rotation error curves of {len(errors)} methods on {scene}; "
            f"lowest median translation error: {best.label()}.")


def _run_common(run: pd.Series) -> dict[str, Any]:
    config = run["config"] if isinstance(run["config"], dict) else {}
    return {
        "run": run.to_dict(),
        "expander": config_value(config, EXPANDER_KEYS),
        "pose_solver": config_value(config, POSE_SOLVER_KEYS),
        "config_json": json.dumps(config, indent=1, sort_keys=True, default=str),
    }


def shown_queries(t_err_m: np.ndarray, per_group: int = SHOWN_PER_GROUP) -> dict[str, np.ndarray]:
    """Indices of the queries a run page shows: the ``per_group`` worst (failures first), those
    around the median and the best, by translation error; each query once (a short run shows all)."""
    order = np.argsort(np.where(np.isnan(t_err_m), np.inf, t_err_m), kind="stable")
    n = len(order)
    if n <= 3 * per_group:
        return {"all": order}
    mid = n // 2 - per_group // 2
    return {"worst": order[::-1][:per_group], "median": order[mid:mid + per_group], "best": order[:per_group]}


def _file_states(run: pd.Series, store_path: Path) -> list:
    """What a run page shows from files outside the store: its EGFS mask record and its scene's
    query images folder (size and modification time, or None when absent), so a changed, added or
    removed file makes the page render again."""
    paths = [_picture_record_path(run, store_path)]
    if isinstance(run["scene_path"], str) and run["scene_path"]:
        paths.append(_stored_path(run["scene_path"], store_path) / "test" / "rgb")
    states = []
    for path in paths:
        try:
            stat = path.stat() if path is not None else None
        except OSError:
            stat = None
        states.append(None if stat is None else (str(path), stat.st_size, stat.st_mtime_ns))
    return states


def _run_page(site: _Site, run_id: int, scales: _ErrorScales) -> None:
    """A run's page: summary, trajectory and a fixed number of its queries (worst, median, best) with
    thumbnails. Skipped (the previous render's page kept) when nothing it shows changed."""
    data = site.store_data
    run = data.run(run_id)
    siblings = [{"seed": int(s), "href": run_href(int(r)), "current": int(r) == run_id}
                for s, r in zip(*(data.for_suite(run["suite"]).seed_runs(run["method"], run["scene"])[c]
                                  for c in ("seed", "run_id")),
                                strict=True)]
    references = reference_comparison(data, run)
    # the scene's colour scale too: a run that widens it redraws every trajectory of the scene
    page_key = content_key("run-page", _template_fingerprint(), run_id, run["finished_at"], run["scene_path"],
                           siblings, site.nav_signature(), _file_states(run, data.store_path), scales[run["scene"]],
                           [r["href"] for r in references])
    if site.reuse(run_href(run_id), page_key):
        return
    site.begin_page()
    q = data.query_errors(run_id)
    t_cm = q["t_err_m"].to_numpy(float) * 100.0
    figures = summary_figures(run)
    trajectory = _run_trajectory(site, run, t_cm, scales) if len(q) else None
    cdf = _run_cdf(t_cm, q, figures) if len(q) else None
    groups = []
    missing_images = 0
    scene_path = str(_stored_path(run["scene_path"], data.store_path)) if run["scene_path"] else None
    for group, idx in shown_queries(q["t_err_m"].to_numpy(float)).items():
        rows = []
        for rec in q.iloc[idx].itertuples(index=False):
            thumb = site.files.thumbnail(scene_path, rec.frame_id)
            missing_images += thumb is None
            rows.append({"frame": rec.frame_id, "thumb": thumb, "t_cm": rec.t_err_m * 100.0, "r_deg": rec.r_err_deg,
                         "inliers": rec.inliers, "seconds": rec.seconds, "failed": not np.isfinite(rec.t_err_m),
                         "group": group})
        groups.extend(rows)
    summary, ci_label = _summary_rows(figures)
    ok = np.isfinite(t_cm)
    site.write(run_href(run_id), "run.html", title=f"Run {run_id}: {run['method']} on {run['scene']}",
               key=page_key, **_run_common(run), summary=summary, ci_label=ci_label, queries=groups,
               n_queries=len(q), trajectory=trajectory,
               trajectory_alt=(f"Top view of the {len(q)} query positions of run {run_id}, coloured by translation "
                               f"error; {int((~ok).sum())} failed queries marked with crosses."),
               cdf=cdf, cdf_alt=(f"Cumulative distributions of the translation and rotation errors of the {len(q)} "
                                 f"queries of run {run_id}; {int((~ok).sum())} failed queries never reach the curve."),
               missing_images=missing_images, siblings=siblings, scene_href=scene_href(run["scene"]),
               egfs=_egfs_pictures(site, run), coverage=mask_coverage_rows(run), regime=_regime_view(run),
               references=references, reference_footnote=REFERENCE_FOOTNOTE)


def _regime_view(run: pd.Series) -> dict[str, Any]:
    """The run page's regime section: the verdict, each check with its figure, the query figures
    shown beside it (not part of it), the note and the budget (``benchmark.results.regime``)."""
    regime = run_regime(run.get("extra"))
    checks = []
    for name, rule in (regime.get("checks") or {}).items():
        figure = str(rule).split(" ")[0]
        checks.append({"name": name, "rule": rule, "value": regime.get(figure),
                       "failed": name in regime["failed"]})
    return {"verdict": regime_text(regime), "ok": regime["ok"], "note": regime.get("note") or "",
            "figures": figures_text(regime), "checks": checks, "budget": budget_text(run_budget(run.get("extra")))}


#: The figures a run page sets beside its scene's reference rows.
REFERENCE_FIGURES = ("median_t_cm", "median_r_deg", "recall_5cm_5deg_pct")


def reference_comparison(data: ReportData, run: pd.Series) -> list[dict[str, Any]]:
    """The run's median errors beside the reference rows of its scene (``rows.REFERENCE_LABELS``: the
    latest runs of ``retrieval`` and ``nearest-camera`` on the same scene in the same suite, the run's
    seed where it ran, else the lowest), each with its run page; [] where no reference ran there. The
    run itself comes first; a reference run lists the other reference."""
    suite = data.for_suite(run["suite"])
    rows = [{"label": f"this run ({run['method']})", "href": None, "note": "",
             **{k: summary_figures(run).get(k) for k in REFERENCE_FIGURES}}]
    for method, label in REFERENCE_LABELS.items():
        if method == run["method"]:
            continue
        refs = suite.seed_runs(method, run["scene"])
        if refs.empty:
            continue
        same = refs[refs["seed"] == run["seed"]]
        ref = (same if len(same) else refs).iloc[0]
        rows.append({"label": label, "href": run_href(int(ref["run_id"])), "note": REFERENCE_NOTES[method],
                     **{k: summary_figures(ref).get(k) for k in REFERENCE_FIGURES}})
    return rows if len(rows) > 1 else []


def _run_trajectory(site: _Site, run: pd.Series, t_cm: np.ndarray, scales: _ErrorScales) -> dict[str, Any]:
    """The data of a run's trajectory (``browser_plots``): its errors on the page, its queries'
    positions in a file of the site shared by every run of the scene with the same queries."""
    frames, centres = site.store_data.query_centres(int(run["run_id"]))
    key = browser_plots.positions_key(frames, centres)
    script = site.files.text(f"data/positions-{key}-{content_key('positions', key)}.js",
                             lambda: browser_plots.positions_script(key, frames, centres))
    return {"script": script, "data": browser_plots.trajectory_data(key, t_cm, scales[str(run["scene"])])}


def _run_cdf(t_cm: np.ndarray, q: pd.DataFrame, figures: dict[str, float]) -> dict[str, Any]:
    """The data of a run's error CDF (translation and rotation, ``browser_plots.cdf_data``), with the
    medians its summary ``figures`` report."""
    return browser_plots.cdf_data(t_cm, q["r_err_deg"].to_numpy(float),
                                  float(figures.get("median_t_cm", math.nan)),
                                  float(figures.get("median_r_deg", math.nan)))


def mask_coverage_rows(run: pd.Series) -> list[dict[str, Any]]:
    """The EGFS mask coverage a run recorded (``model_meta.mask_coverage``; per head for an ensemble):
    one row per head and mask round, the kept share of cells per mapping image as mean and spread."""
    extra = run["extra"] if isinstance(run["extra"], dict) else {}
    stored = extra.get("model_meta")
    meta: dict[str, Any] = stored if isinstance(stored, dict) else {}
    heads = [("", meta)] + [(f"head {k + 1}", h.get("meta") or {}) for k, h in enumerate(meta.get("heads") or [])
                            if isinstance(h, dict)]
    return [{"head": head, **entry} for head, m in heads if isinstance(m, dict)
            for entry in m.get("mask_coverage") or [] if isinstance(entry, dict)]


def _summary_rows(figures: dict[str, float]) -> tuple[list[dict[str, Any]], str]:
    """A run's figures as rows of (figure, value, interval low, high), each bootstrap interval beside
    its figure instead of as rows of its own, and the interval's heading ("95 % CI, 2000 resamples")."""

    rows = []
    for key, value in figures.items():
        if is_interval_key(key):
            continue
        low, high = (figures.get(k) for k in ci_keys(key))
        rows.append({"figure": key, "value": value, "low": low, "high": high})
    level, resamples = figures.get(LEVEL_KEY), figures.get(RESAMPLES_KEY)
    label = (f"{level * 100:g} % CI" + (f", {int(resamples)} resamples" if resamples else "")) if level else "CI"
    return rows, label


def _failed_page(site: _Site, run_id: int) -> None:
    run = site.store_data.run(run_id)
    extra = run["extra"] if isinstance(run["extra"], dict) else {}
    site.write(run_href(run_id), "failed.html", title=f"Run {run_id} (failed): {run['method']} on {run['scene']}",
               **_run_common(run), reason=first_line(run["error"]), error=run["error"] or "",
               traceback=extra.get("traceback", ""))


def _stored_path(recorded: str, store_path: Path) -> Path:
    """A path a run recorded (a model's or scene's): as given, else relative to the store's folder or the
    one above it (a relative ``--out`` resolved from where ``scrbench run`` ran); as given if none exists."""
    path = Path(recorded)
    for candidate in (path, store_path.parent / path, store_path.parent.parent / path):
        if candidate.exists():
            return candidate
    return path


def _picture_record_path(run: pd.Series, store_path: Path) -> Path | None:
    extra = run["extra"] if isinstance(run["extra"], dict) else {}
    stored = extra.get("model_meta")
    meta: dict[str, Any] = stored if isinstance(stored, dict) else {}
    record = meta.get("picture_record")
    return _stored_path(str(record), store_path) if record else None


def _egfs_pictures(site: _Site, run: pd.Series) -> dict[str, Any] | None:
    """The mask rounds and confidence maps of an EGFS-family run whose model kept its round record."""
    path = _picture_record_path(run, site.store_data.store_path)
    if path is None:
        return None
    if not path.is_file():
        return {"error": f"mask record {path} not found (models are kept under the run's --out folder)"}
    # lazy: loads torch ~6 s, cv2 ~0.4 s (cold); not every user of this module needs it
    from scrbench.methods.egfs.method import load_round_record
    from scrbench.methods.egfs.pictures import (
        CONFIDENCE_CMAP,
        ERROR_CMAP,
        ERROR_RANGE,
        confidence_panels,
        mask_round_panels,
    )

    stat = path.stat()
    try:
        record = load_round_record(path)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        return {"error": f"mask record {path} cannot be read: {exc}"}
    config = run["config"].get("config", {}) if isinstance(run["config"], dict) else {}
    quantile = float(config.get("inference_quantile", 0.5)) if isinstance(config, dict) else 0.5
    base = content_key("egfs", str(path), stat.st_size, stat.st_mtime_ns, quantile)
    name = f"run{int(run['run_id'])}"
    rounds = []
    panels = mask_round_panels(record)
    for r, row in enumerate(panels):
        rounds.append([{"src": site.files.jpeg("pictures", f"{name}-r{r + 1}-{k}", base, lambda im=image: im),  # type: ignore[misc]  # defaults bind the loop's values
                        "caption": caption, "alt": f"Mapping frame {record['frame_id']}, {caption}"}
                       for k, (image, caption) in enumerate(row)])
    confidence = []
    for r, step in enumerate(record["rounds"]):
        if "confidence" not in step:
            continue
        for k, (image, caption) in enumerate(confidence_panels(record["image"], step["confidence"],
                                                               record["stride"], quantile)):
            confidence.append({"src": site.files.jpeg("pictures", f"{name}-conf{r + 1}-{k}", base, lambda im=image: im),  # type: ignore[misc]  # defaults bind the loop's values
                               "caption": f"after round {r + 1}: {caption}",
                               "alt": f"Mapping frame {record['frame_id']} after round {r + 1}: {caption}"})
    scales = {"error": _colour_scale(site, ERROR_CMAP, log=True), "confidence": _colour_scale(site, CONFIDENCE_CMAP)}
    return {"frame": record["frame_id"], "rounds": rounds, "confidence": confidence, "scales": scales,
            "error_range": ERROR_RANGE, "path": str(path)}


def _colour_scale(site: _Site, cmap: str, log: bool = False) -> str:

    def strip() -> np.ndarray:
        ramp = matplotlib.colormaps[cmap](np.linspace(0, 1, 256))[:, :3]
        return np.repeat((255 * ramp[None]).astype(np.uint8), 12, axis=0)

    return site.files.jpeg("pictures", f"scale-{cmap}", content_key("scale", cmap, log), strip)


def _bench_page(site: _Site) -> None:

    entries = []
    for row in site.store_data.bench.sort_values("finished_at", ascending=False).itertuples(index=False):
        run = site.store_data.run(int(row.run_id))
        figures = summary_figures(run)
        rows = targets(figures)
        key = content_key("bench", int(run["run_id"]), run["finished_at"], rows)
        title = f"scrbench bench on {run['scene']} ({run['profile']}, {when(run['finished_at'])})"
        figure = site.files.figure(f"bench-{run['scene']}-run{int(run['run_id'])}", key,
                                   lambda rows=rows, title=title: plots.bench_figure(rows, title))  # type: ignore[misc]  # defaults bind the loop's values
        met = sum(1 for r in rows if r[4])
        missed = sum(1 for r in rows if r[4] is False)
        entries.append({"run": run, "figure": figure, "targets": rows, "figures": figures,
                        "alt": f"Bar charts of {len(rows)} benchmark figures against their limits: {met} met, "
                               f"{missed} missed, {len(rows) - met - missed} not measured.",
                        "info": (run["extra"] or {}).get("info", {}) if isinstance(run["extra"], dict) else {}})
    site.write("bench.html", "bench.html", title="Benchmarks", entries=entries)


def _history_page(site: _Site, styles: dict[str, plots.Style]) -> None:
    """Median translation error of every done run over time, per scene: one line per method through
    the mean of each commit's runs, each run with its bootstrap CI (``benchmark/presentation/history.py``)."""

    runs = site.store_data.runs
    table = history_rows(runs, DEFAULT_FIGURE) if DEFAULT_FIGURE in runs.columns else pd.DataFrame(columns=COLUMNS)
    sections = []
    for scene in sorted(set(table["scene"])):
        rows = table[table["scene"] == scene]
        key = content_key("history", scene, DEFAULT_FIGURE, sorted(zip(rows["run_id"].tolist(),
                                                                       rows["finished_at"].tolist(), strict=True)))
        figure = site.files.figure(f"history-{scene}", key, lambda rows=rows: history_figure(rows, DEFAULT_FIGURE))  # type: ignore[misc]  # defaults bind the loop's values
        points = history_points(rows)
        sections.append({"scene": scene, "figure": figure, "points": points.to_dict(orient="records"),
                         "n_runs": len(rows), "n_codes": points["code"].nunique(),
                         "alt": f"Median translation error over time on {scene}: {len(rows)} runs of "
                                f"{rows['method'].nunique()} methods from {points['code'].nunique()} code states, "
                                "each with its bootstrap interval."})
    site.write("history.html", "history.html", title="History", sections=sections, figure=DEFAULT_FIGURE)


def _index_page(site: _Site) -> None:
    data = site.store_data
    runs = data.runs
    latest_ids = set(data.latest["run_id"]) | set(data.bench["run_id"])
    suites = []
    for suite, grp in runs.groupby("suite", sort=True):
        done = grp[grp["status"] == "done"]
        suites.append({
            "name": suite, "methods": grp["method"].nunique(), "scenes": grp["scene"].nunique(),
            "seeds": ", ".join(str(int(s)) for s in sorted(grp["seed"].unique())), "done": len(done),
            "failed": int((grp["status"] == "failed").sum()), "last": grp["finished_at"].max(),
            **{col: ", ".join(sorted({str(v) for v in grp[col].dropna()})) or "-"
               for col in ("profile", "host", "device", "code_version", "backbone")},
        })
    rows = []
    for r in runs.sort_values(["suite", "scene", "method", "seed", "run_id"]).itertuples(index=False):
        run_id = int(r.run_id)
        if r.status == "failed" or run_id in site.paged_runs:
            href = run_href(run_id)
        elif r.suite == "bench":
            href = f"bench.html#run-{run_id}"
        else:
            href = None
        config = r.config if isinstance(r.config, dict) else {}
        rows.append({"run": r, "href": href, "current": run_id in latest_ids or r.status == "failed",
                     "expander": config_value(config, EXPANDER_KEYS),
                     "pose_solver": config_value(config, POSE_SOLVER_KEYS),
                     "changes": describe_changes(profile_changes({"config": config, "profile": r.profile})),
                     "median_t_cm": getattr(r, "median_t_cm", float("nan")),
                     "median_r_deg": getattr(r, "median_r_deg", float("nan")),
                     "recall": getattr(r, "recall_5cm_5deg_pct", float("nan")),
                     "scene_href": scene_href(r.scene) if r.scene in data.scenes else None})
    failed = [{"run": r, "href": run_href(int(r.run_id)), "reason": first_line(r.error)}
              for r in data.failed.itertuples(index=False)]
    site.write("index.html", "index.html", title="Overview", suites=suites, rows=rows, failed=failed,
               n_runs=len(runs), n_done=int((runs["status"] == "done").sum()), n_failed=len(failed),
               left_out=site.left_out, max_run_pages=MAX_RUN_PAGES, runs_page_size=RUNS_PAGE_SIZE,
               suite_filter=", ".join(data.suites) if data.suites else "")


# -- compare ---------------------------------------------------------------------------------------------------


def _verdict_column(rows: pd.DataFrame) -> str | None:
    for name in ("verdict", "status"):
        if name in rows.columns:
            return name
    return None


def _judged_suites(store, suites: Sequence[str] | None) -> list[tuple[str, Any]]:
    """(suite, ``ClaimResults``) of the paper's claims on each suite's measured runs, for the suites
    where at least one claim could be judged."""

    claims = load_claims()
    judged = []
    for suite in stored_suites(store, list(suites) if suites else None):
        runs = store.latest_runs(scored=True, suite=suite)
        runs = runs[runs["family"] != IMPORTED_FAMILY].reset_index(drop=True)
        # the store keeps the samples (as it does for ``scrbench tables``, under the same keys), so an
        # unchanged store's claims are read back, and only the pairs not kept read per-query errors
        side = Side(f"suite {suite}", runs, {}, StoredErrors(store, runs))
        samples = PairSamples(side, level=DEFAULT_LEVEL, n_resamples=DEFAULT_RESAMPLES, seed=DEFAULT_SEED,
                              store=store)
        result = judge_claims(claims, side, samples=samples)
        if (result.rows["verdict"] != "not run").any():
            judged.append((suite, result))
    return judged


def _claims_sections(judged: Sequence[tuple[str, Any]]) -> list[dict[str, Any]]:
    """Per judged suite: its verdict counts, the rules it was judged by, and one entry per claim (its
    own row, the claim's words, and its scopes' rows for the collapsible details)."""
    sections = []
    for title, result in judged:
        counts = {k: v for k, v in result.summary_counts().items() if v}
        claims = []
        for _, rows in result.table().groupby("id", sort=False):
            records = [{k: visible(v) if isinstance(v, str) else v for k, v in r.items()}
                       for r in rows.to_dict(orient="records")]
            own = next(r for r in records if r["scope"] == "claim")
            claims.append({**own, "scopes": [r for r in records if r["scope"] != "claim"]})
        sections.append({"title": title, "counts": counts, "claims": claims, "rules": result.rules()})
    return sections


def _claims_page(site: _Site, judged: Sequence[tuple[str, Any]]) -> Path:
    level = 100 * judged[0][1].level if judged else 95
    return site.write("claims.html", "claims.html", title="Claims", sections=_claims_sections(judged),
                      level=f"{level:g}", files="")


def write_claims_html(result, out: Path | str, title: str = "scrbench claims") -> Path:
    """``out/claims.html`` (and the site's assets) for one ``claims.ClaimResults``; returns its path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    site = _Site(out, None, title)
    site.nav["claims"] = True
    site.nav["report"] = (out / "index.html").is_file()
    files = ", ".join(sorted({c.file for c in result.claims if Path(c.file).name != "claims.toml"}))
    sections = _claims_sections([(result.source, result)])
    path = site.write("claims.html", "claims.html", title="Claims", sections=sections, level=f"{100 * result.level:g}",
                      files=files)
    site.copy_assets()
    return path


#: Columns of a comparison that the compare page folds into each row's collapsible "details" cell, so
#: the page fits a 1,280 px window: the rule's settings, the basis of the verdict (a sentence), the seed
#: counts and notes. Every other column (those a later comparison adds included) stays a column.
COMPARE_DETAIL_COLUMNS = ("kind", "tolerance", "allowed", "basis", "seeds_needed", "n_seeds_base", "n_seeds_new",
                          "note")
#: A host name inside a comparison's text ("same host (vm)", "different hosts (a vs b)").
_HOSTS_IN_TEXT = re.compile(r"\b(same host|different hosts) \([^)]*\)")


def shown_hosts(text: str, host_label: str | None) -> str:
    """``text`` with the host names a comparison's basis names replaced: by ``host_label`` (the label
    the user chose for the machine, ``compare --host-label``) where it names one host, by nothing
    otherwise (default), so a page meant to be shared names no machine."""
    def label(match: re.Match) -> str:
        return f"same host ({host_label})" if host_label and match.group(1) == "same host" else match.group(1)

    return _HOSTS_IN_TEXT.sub(label, text)


def write_compare_html(comparison, out: Path | str, title: str = "scrbench compare", host_label: str | None = None,
                       show_paths: bool = False) -> Path:
    """``out/compare.html`` (and the site's assets) for a ``compare.Comparison``: every column of its
    ``rows``, each row classed by its verdict (regressions highlighted), the long ones
    (``COMPARE_DETAIL_COLUMNS``) in a collapsible cell; returns the page's path. No host name is shown
    (``host_label`` stands for the machine where given), nor an absolute path unless ``show_paths``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows: pd.DataFrame = comparison.rows
    verdict = _verdict_column(rows)
    details = [c for c in rows.columns if c in COMPARE_DETAIL_COLUMNS]
    columns = [c for c in rows.columns if c not in details] + (["details"] if details else [])

    def text(value) -> str:
        shown = shown_hosts(_number(value), host_label)
        return shown if show_paths else hide_paths(shown)

    body = []
    for rec in rows.to_dict(orient="records"):
        value = str(rec.get(verdict, "")) if verdict else ""
        facts = [(c, text(rec[c])) for c in details if text(rec[c]) not in ("", "-")]
        body.append({"verdict": value, "bad": value in BAD_VERDICTS,
                     "cells": [{"text": text(rec[c]), "sort": _sort_value(rec[c]),
                                "numeric": isinstance(rec[c], (int, float, np.integer, np.floating))
                                and not isinstance(rec[c], bool)} for c in columns if c != "details"],
                     "details": facts, "summary": dict(facts).get("basis", "")})
    counts = rows[verdict].value_counts().to_dict() if verdict and len(rows) else {}
    rules = [dataclasses.asdict(r) if dataclasses.is_dataclass(r) and not isinstance(r, type) else {"rule": str(r)}
             for r in getattr(comparison, "rules", [])]
    site = _Site(out, None, title, show_paths)
    site.nav["compare"] = True
    site.nav["report"] = (out / "index.html").is_file()
    side = (lambda label: label) if show_paths else hide_paths
    path = site.write("compare.html", "compare.html", title="Compare", base=side(str(getattr(comparison, "base", ""))),
                      new=side(str(getattr(comparison, "new", ""))), columns=columns, body=body, verdict=verdict,
                      counts=counts, regressed=bool(getattr(comparison, "regressed", False)), rules=rules,
                      bad_verdicts=BAD_VERDICTS, host_label=host_label or "")
    site.copy_assets()
    return path
