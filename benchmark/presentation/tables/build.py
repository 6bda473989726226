"""Build the paper's tables from the published numbers and the results store (rules: docs/tables.md).

``build_table`` returns a *long* DataFrame, one row per printed number, with the columns of
``results/reference/*.csv`` plus (``EXTRA_COLUMNS``):

- ``source``: ``reported`` (the paper's numbers, from results/reference), ``measured`` (this
  harness's runs, from the store) or ``imported`` (poses estimated elsewhere and scored with
  ``scrbench score``: kept apart, and only when asked for);
- ``block``: the column block the number sits in (``cambridge``, ``indoor6``, or
  ``measured-<paper dataset>:<dataset>`` for scenes that are not the paper's, e.g. the synthetic
  ones; see ``benchmark.presentation.tables.placement``);
- ``run_method``: the registry name of the measured method (a table row can be fed by several);
  ``scenes``: the stored scene name of a per-scene number; ``suite``: the suite(s) of its runs;
- the spread: ``n_seeds``, ``mean`` (the unrounded value), ``std`` (sample standard deviation over
  seeds; empty for one seed) and ``ci_low`` / ``ci_high`` (the run's stored bootstrap interval over
  queries when one seed ran);
- ``size_mib``, ``mapping_min`` and the provenance: ``backbone``, ``expander``, ``pose_solver``,
  ``profile``, ``device`` (``benchmark.results.provenance``).

Measured runs: the latest done run per (method, scene, seed) of the selected suites counts; a run's
``method`` maps to the paper's row label through ``benchmark.presentation.tables.rows``; seeds are averaged.
Marks (best bold, second underlined where the paper has them) are dense ranks of the numbers *as
printed*, ranked separately among the reported rows the paper ranks and among the measured rows (and
among imported ones), so the paper's marks are reproduced and CPU numbers are never ranked against
the paper's GPU ones. For measured rows a mark means "better than another row": the worst value
among comparable rows gets none (so when every row ties, nobody is best); the paper's own marks
follow the paper (it bolds a full tie, Table 5's Cambridge Average).

Model size is in MiB (bytes / 2**20, printed "MB" as the paper does); mapping time in minutes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from scrbench.benchmark.presentation.tables.placement import (
    block_style,
    block_title,
    is_measured_block,
    measured_block,
    place,
)
from scrbench.benchmark.presentation.tables.reference import (
    AVERAGE,
    CAMBRIDGE_SCENES,
    INDOOR6_SCENES,
    REFERENCE_COLUMNS,
    STYLE_HIGHER_IS_BETTER,
    Block,
    TableSpec,
    base_style,
    format_value,
    get_spec,
    load_reference,
    recall_style,
    round_printed,
    style_metrics,
)
from scrbench.benchmark.presentation.tables.rows import (
    REFERENCE_NOTES,
    is_reference_method,
    reference_footnote,
    row_label,
    table_methods,
)
from scrbench.benchmark.results.provenance import (
    NONE,
    PROVENANCE_FIELDS,
    cache_hits,
    describe,
    merge,
    paper_differences,
    run_provenance,
)
from scrbench.benchmark.results.regime import (
    OUT_MARK,
    budget_text,
    group_regime,
    group_text,
    run_budget,
    table_budget_notes,
)
from scrbench.benchmark.scoring.bootstrap import seed_spread
from scrbench.benchmark.scoring.dcre import recall_key
from scrbench.benchmark.suites import recorded_indoor_recall
from scrbench.errors import ScrbenchError

SPREAD_COLUMNS = ["n_seeds", "mean", "std", "ci_low", "ci_high"]
EXTRA_COLUMNS = ["source", "block", "run_method", "scenes", "suite", *SPREAD_COLUMNS, "size_mib", "mapping_min",
                 "cache_hits", "calibration_gflops", "load_average", *PROVENANCE_FIELDS, "regime", "budget",
                 "budget_note"]
#: Appended to a mapping time that the suite's cache of per-image results shortened (a run of the row
#: was served cached backbone features or segmentations): not comparable with a cold one.
CACHED_TIME_MARK = "*"
CACHED_TIME_NOTE = ("mapping time shortened by the suite's cache of per-image results (backbone features, "
                    "segmentations), not comparable with a cold one; `scrbench run --cold-times` measures it cold")
LONG_COLUMNS = REFERENCE_COLUMNS + EXTRA_COLUMNS
MEASURED = "measured"
REPORTED = "reported"
IMPORTED = "imported"
#: The family ``scrbench score`` stores imported poses under.
IMPORTED_FAMILY = "external"
#: Row group titles of the wide tables, per source.
GROUP_TITLES = {REPORTED: "Reported", MEASURED: "Measured", IMPORTED: "Imported"}
#: Scenes of each paper block, for the Average of blocks that print only the Average.
BLOCK_SCENES = {"cambridge": CAMBRIDGE_SCENES, "indoor6": INDOOR6_SCENES}
SEEDS_COLUMN = ("", "Seeds")


@dataclass(frozen=True)
class CellOrigin:
    """What a printed measured cell comes from: its source, method, block, column and stored scene
    ("" for an Average)."""

    source: str
    run_method: str
    block: str
    scene: str
    stored_scene: str


@dataclass
class RowInfo:
    """A printed row's seed counts (``seeds``: "3", or "1-2" where cells differ) and provenance."""

    source: str
    seeds: str = ""
    provenance: dict[str, str] = field(default_factory=dict)
    run_methods: tuple[str, ...] = ()
    #: The regime of the row's runs (``results.regime.group_text``: "in regime", "out of regime in
    #: 2/3 runs (clamp_mid)", "regime unknown in 1/3 runs") and their budgets, for footnotes.
    regime: str = ""
    budget: str = ""

    @property
    def out_of_regime(self) -> bool:
        """Whether any run of the row failed the regime check (the row is marked ``OUT_MARK``)."""
        return "out of regime" in self.regime

    @property
    def reference(self) -> bool:
        """A reference row (``rows.REFERENCE_LABELS``): marked, footnoted, never ranked."""
        return self.source == MEASURED and bool(self.run_methods) and all(map(is_reference_method, self.run_methods))

    @property
    def differences(self) -> dict[str, str]:
        """Provenance fields that are not the paper's (``benchmark.results.provenance.PAPER_PROVENANCE``)."""
        return paper_differences(self.provenance) if self.source != REPORTED else {}

    def note(self) -> str:
        """One line saying what made the row, for footnotes and the report."""
        if self.source == IMPORTED:
            return "imported poses (scrbench score)"
        if self.reference:
            what = "; ".join(REFERENCE_NOTES[m] for m in self.run_methods)
            return f"reference row, never ranked: {what}; " + describe(self.provenance)
        return describe(self.provenance)


@dataclass
class WideTable:
    """The table as printed: ``cells`` holds the strings ("17/0.3", "52.9", "-"), ``marks`` the same
    shape with "best" / "second" / "" per cell. Rows are (group, method) and columns (block title,
    scene), or, for a table printed with scenes as rows (``spec.scenes_as_rows``), rows are (group,
    scene) and columns (title, method). ``rows`` describes the measured and imported rows and
    ``origins`` the cell each measured number comes from."""

    spec: TableSpec
    cells: pd.DataFrame
    marks: pd.DataFrame
    rows: dict[tuple[str, str], RowInfo] = field(default_factory=dict)
    origins: dict[tuple[tuple[str, str], tuple[str, str]], CellOrigin] = field(default_factory=dict)
    #: The table's budget footnotes (``results.regime.table_budget_notes``): each schedule's budget,
    #: an EGFS : ACE ratio that is not the paper's, an override that set one schedule alone.
    budget_notes: tuple[str, ...] = ()
    #: The machine state of the measured mapping times (``times_note``); "" for none.
    times: str = ""


# -- measured rows ---------------------------------------------------------------------------------


def is_imported(runs: pd.DataFrame) -> pd.Series:
    """Runs of poses imported with ``scrbench score`` (stored with family ``external``)."""
    if runs.empty or "family" not in runs:
        return pd.Series(False, index=runs.index)
    return runs["family"] == IMPORTED_FAMILY


@dataclass(frozen=True)
class RunSelection:
    """The methods and scenes (stored names) a table or report shows: ``--methods`` and ``--scenes`` of
    ``scrbench tables`` and ``report``; empty: all of them. Every figure shown (an Average, a mark, a
    mapping time) is then over the runs selected, as if the store held only those."""

    methods: tuple[str, ...] = ()
    scenes: tuple[str, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.methods or self.scenes)

    def apply(self, runs: pd.DataFrame) -> pd.DataFrame:
        """The rows of ``runs`` (a frame with ``method`` and ``scene`` columns) it selects."""
        keep = pd.Series(True, index=runs.index)
        if self.methods and "method" in runs:
            keep &= runs["method"].isin(self.methods)
        if self.scenes and "scene" in runs:
            keep &= runs["scene"].isin(self.scenes)
        return runs[keep]

    def to_json(self) -> dict[str, list[str]]:
        return {"methods": list(self.methods), "scenes": list(self.scenes)}


def table_runs(store, suites: Sequence[str] | None, imported: bool = False,
               selection: RunSelection | None = None) -> pd.DataFrame:
    """The runs a table reads: the latest done scored run per (method, scene, seed) of ``suites``
    (stored names; None: every suite), measured runs and imported ones chosen apart, so an imported
    file never replaces a measured run of the same method name. ``source`` says which each is.
    ``selection``: only its methods and scenes."""
    if selection:
        return selection.apply(table_runs(store, suites, imported)).reset_index(drop=True)
    wanted = list(suites) if suites else None
    families = store.runs(suite=wanted, status="done")["family"].unique().tolist()
    parts = []
    own = [f for f in families if f != IMPORTED_FAMILY]
    if own:
        parts.append(store.latest_runs(scored=True, suite=wanted, family=own).assign(source=MEASURED))
    if imported and IMPORTED_FAMILY in families:
        parts.append(store.latest_runs(scored=True, suite=wanted, family=IMPORTED_FAMILY).assign(source=IMPORTED))
    parts = [p for p in parts if not p.empty]
    if not parts:
        return pd.DataFrame(columns=["method", "scene", "dataset", "seed", "source"])
    return pd.concat(parts, ignore_index=True)


def _spread_of(grp: pd.DataFrame, metrics: Sequence[str]) -> dict[tuple[str, str], dict]:
    """(scene, metric) -> seed_spread's row (mean, std, n_seeds, seeds, values, ci_low, ci_high)."""
    spread = seed_spread(grp, figures=list(metrics))
    return {(r["scene"], r["figure"]): r for r in spread.to_dict("records")}


def _average_spread(rows: list[dict]) -> dict:
    """The Average over a block's scenes of one metric: the mean of the per-scene means; its spread
    is the standard deviation over the seeds every scene has (per seed, the mean over scenes)."""
    mean = float(np.mean([r["mean"] for r in rows]))
    common = set.intersection(*(set(r["seeds"]) for r in rows)) if rows else set()
    std = math.nan
    if len(common) >= 2:
        per_seed = [np.mean([dict(zip(r["seeds"], r["values"], strict=True))[s] for r in rows]) for s in sorted(common)]
        if np.isfinite(per_seed).all():
            std = float(np.std(per_seed, ddof=1))
    return {"mean": mean, "std": std, "n_seeds": min(r["n_seeds"] for r in rows), "ci_low": math.nan,
            "ci_high": math.nan}


#: Optional figures a table can add to its recall cells (``build_table(figures=...)``, ``scrbench tables
#: --figure``): name -> the summary figure, printed after the pose recall where a run has it.
OPTIONAL_FIGURES = {"dcre": recall_key()}


def cell_metrics(style: str, present: Iterable[str] = ()) -> tuple[str, ...]:
    """The metrics a cell of ``style`` prints: the style's own, then each optional figure ``present``
    in its rows (a recall cell of a run scored with DCRE reads "pose recall/DCRE recall")."""
    present = set(present)
    extra = tuple(m for m in OPTIONAL_FIGURES.values() if m in present) if base_style(style) == "pct" else ()
    return style_metrics(style) + extra


def _measured_long(store, spec: TableSpec, suites: Sequence[str] | None, imported: bool,
                   figures: Sequence[str] = (), cached_times: bool = True,
                   runs: pd.DataFrame | None = None, selection: RunSelection | None = None) -> pd.DataFrame:
    """The measured rows of ``spec`` (``runs``: the ``table_runs`` of these arguments, when read already)."""
    runs = table_runs(store, suites, imported, selection) if runs is None else runs
    if runs.empty:
        return pd.DataFrame(columns=LONG_COLUMNS)
    runs = runs.assign(label=[row_label(spec.name, m) for m in runs["method"]])
    runs = runs[runs["label"].notna()]
    if runs.empty:
        return pd.DataFrame(columns=LONG_COLUMNS)
    optional = [OPTIONAL_FIGURES[f] for f in figures]
    recalls = {recall_style(r) for r in runs["extra"].map(recorded_indoor_recall)} if "extra" in runs else set()
    metrics = sorted({m for b in spec.blocks for m in style_metrics(b.style)} | set(optional)
                     | {m for style in recalls for m in style_metrics(style)})
    for m in metrics:
        if m not in runs.columns:
            runs[m] = np.nan
    runs = runs.reset_index(drop=True)
    records = runs.to_dict("records")
    provenance = [run_provenance(r) for r in records]
    budget_note = "; ".join(table_budget_notes(records))
    paper_blocks = {b.key: b for b in spec.blocks}
    rows: list[dict] = []
    for (source, label, method), grp in runs.groupby(["source", "label", "method"], sort=False):
        spread = _spread_of(grp, metrics)
        # block key -> column label -> (stored scene, run indices)
        cells: dict[str, dict[str, tuple[str, list[int]]]] = {}
        for (scene, dataset), sg in grp.groupby(["scene", "dataset"], sort=True):
            for p in place(scene, dataset, spec.blocks, gt_source=_gt_source(sg), recall=_indoor_recall(sg)):
                cells.setdefault(p.block, {})[p.column] = (scene, list(sg.index))
        # size and mapping time over the runs of the scenes this table shows, not the method's others
        shown_runs = grp.loc[sorted({i for columns in cells.values() for _, idx in columns.values() for i in idx})]
        size_mib, mapping_min = shown_runs["size_mib"].mean(), shown_runs["mapping_min"].mean()
        hits = sum(cache_hits(e) for e in shown_runs["extra"]) if "extra" in shown_runs else 0
        if hits and not cached_times:
            mapping_min = math.nan  # shortened by the cache: printed "-" (rerun cold: docs/tables.md)
        common = dict(spec=spec, label=label, method=method, source=source, size_mib=size_mib,
                      mapping_min=mapping_min, cache_hits=hits, budget_note=budget_note,
                      **_regime_and_budget(shown_runs), **times_machine(shown_runs))
        for block_key, columns in cells.items():
            style = block_style(block_key, spec.blocks)
            if block_key in paper_blocks:
                wanted: tuple[str, ...] = BLOCK_SCENES[block_key]
                shown = [c for c in columns if c in paper_blocks[block_key].scenes]
                has_average = AVERAGE in paper_blocks[block_key].scenes
            else:
                wanted = tuple(sorted(columns))
                shown = list(wanted)
                has_average = len(wanted) > 1  # one dataset's scenes: measured blocks are per dataset
            cell_figures = style_metrics(style) + (tuple(optional) if base_style(style) == "pct" else ())
            for column in shown:
                scene, idx = columns[column]
                for metric in cell_figures:
                    if metric not in style_metrics(style) and pd.isna(spread[(scene, metric)]["mean"]):
                        continue  # an optional figure the runs lack (scored without DCRE): not printed
                    rows.append(_long_row(**common, block=block_key, column=column, metric=metric,
                                          spread=spread[(scene, metric)], scene=scene, runs=grp.loc[idx],
                                          provenance=[provenance[i] for i in idx]))
            if has_average and all(c in columns for c in wanted):
                idx = [i for c in wanted for i in columns[c][1]]
                for metric in cell_figures:
                    avg = _average_spread([spread[(columns[c][0], metric)] for c in wanted])
                    if metric not in style_metrics(style) and pd.isna(avg["mean"]):
                        continue
                    rows.append(_long_row(**common, block=block_key, column=AVERAGE, metric=metric, spread=avg,
                                          scene="", runs=grp.loc[idx], provenance=[provenance[i] for i in idx]))
    return pd.DataFrame(rows, columns=LONG_COLUMNS)


def times_machine(runs: pd.DataFrame) -> dict[str, float]:
    """The machine state the runs' mapping times were measured at (``extra["machine"]``, written by
    the runner from ``perf.calibration.calibrate``): ``calibration_gflops``, the lowest single-thread
    calibration among them, and ``load_average``, the highest load average at a job's start or end
    (NaN where no run recorded it). A time is read against these (docs/tables.md, "Mapping times")."""
    gflops, loads = [], []
    for extra in runs.get("extra", ()):
        machine = extra.get("machine") if isinstance(extra, dict) else None
        if not isinstance(machine, dict):
            continue
        if isinstance(machine.get("calibration_gflops"), (int, float)):
            gflops.append(float(machine["calibration_gflops"]))
        loads += [float(machine[k]) for k in ("load_average", "load_average_end")
                  if isinstance(machine.get(k), (int, float))]
    return {"calibration_gflops": min(gflops) if gflops else math.nan,
            "load_average": max(loads) if loads else math.nan}


def times_note(df: pd.DataFrame) -> str:
    """One sentence stating the machine state of a long table's measured mapping times: ``mapping
    times measured at a calibration of 85-91 GFLOP/s (single-thread fp32 matmul) and a load average
    of at most 3.4``; "" where no measured row recorded one."""
    rows = df[df["source"] != REPORTED] if "source" in df else df.iloc[0:0]
    parts = []
    gflops = rows["calibration_gflops"].dropna() if "calibration_gflops" in rows else pd.Series(dtype=float)
    loads = rows["load_average"].dropna() if "load_average" in rows else pd.Series(dtype=float)
    if len(gflops):
        low, high = gflops.min(), gflops.max()
        span = f"{low:.0f}" if round(low) == round(high) else f"{low:.0f}-{high:.0f}"
        parts.append(f"a calibration of {span} GFLOP/s (single-thread fp32 matmul)")
    if len(loads):
        parts.append(f"a load average of at most {loads.max():.1f}")
    return ("mapping times measured at " + " and ".join(parts)) if parts else ""


def _indoor_recall(runs: pd.DataFrame) -> str | None:
    """The recall a scene's runs asked an Indoor6 stand-in block to show (their suite's
    ``indoor_recall``, recorded with each run), when they agree on one; None: the paper's 5cm/5deg."""
    found = {recorded_indoor_recall(e) for e in runs["extra"]} if "extra" in runs else set()
    return found.pop() if len(found) == 1 else None


def _gt_source(runs: pd.DataFrame) -> str | None:
    """The ground truth a scene's runs recorded (``extra["gt_source"]``), when they agree on one."""
    found = {e.get("gt_source") for e in runs["extra"] if isinstance(e, dict)} - {None}
    return found.pop() if len(found) == 1 else None


def _long_row(*, spec: TableSpec, label: str, method: str, source: str, block: str, column: str, metric: str,
              spread: dict, scene: str, runs: pd.DataFrame, provenance: list[dict], size_mib: float,
              mapping_min: float, cache_hits: int = 0, budget_note: str = "", regime: str = "",
              budget: str = "", calibration_gflops: float = math.nan, load_average: float = math.nan) -> dict:
    # the CSV's group column: the dataset block where the paper's table uses it so, else the source
    group = block if spec.group_is_block and not is_measured_block(block) else source
    return {
        "table": spec.name, "group": group, "method": label,
        "size": _format_size(size_mib) if spec.show_size_time else "",
        "mapping_time": (_format_minutes(mapping_min) + (CACHED_TIME_MARK if cache_hits and np.isfinite(mapping_min)
                                                           else "")) if spec.show_size_time else "",
        "scene": column, "metric": metric, "value": spread["mean"], "mark": "", "source": source, "block": block,
        "run_method": method, "scenes": scene, "suite": ", ".join(sorted(set(runs["suite"]))),
        "n_seeds": int(spread["n_seeds"]), "mean": spread["mean"], "std": spread["std"],
        "ci_low": spread["ci_low"], "ci_high": spread["ci_high"], "size_mib": size_mib,
        "mapping_min": mapping_min, "cache_hits": cache_hits, "calibration_gflops": calibration_gflops,
        "load_average": load_average, **merge(provenance),
        "regime": regime, "budget": budget, "budget_note": budget_note,
    }


def _regime_and_budget(runs: pd.DataFrame) -> dict[str, str]:
    """The ``regime`` and ``budget`` texts of a row's runs in the table (``benchmark.results.regime``):
    every printed number of the row carries them, so each cell's CSV row says it."""
    extras = list(runs["extra"]) if "extra" in runs else [{}] * len(runs)
    budgets = sorted({budget_text(run_budget(e)) for e in extras})
    return {"regime": group_text(group_regime(extras)), "budget": ", ".join(budgets)}


def _format_size(mib: float) -> str:
    if not np.isfinite(mib):
        return "-"
    return f"{mib:.0f}MB" if mib >= 10 else f"{mib:.1f}MB"


def _format_minutes(minutes: float) -> str:
    if not np.isfinite(minutes):
        return "-"
    return f"{minutes:.0f} min" if minutes >= 10 else f"{minutes:.1f} min"


# -- reported rows ---------------------------------------------------------------------------------


def _reported_long(spec: TableSpec, reference_dir: Path | str | None) -> pd.DataFrame:
    ref = load_reference(spec.name, reference_dir)
    out = ref.copy()
    out["value"] = pd.to_numeric(out["value"]).astype(float)
    out["source"] = REPORTED
    out["block"] = out["group"] if spec.group_is_block else spec.blocks[0].key
    for col in ("run_method", "scenes", "suite", *PROVENANCE_FIELDS, "regime", "budget", "budget_note"):
        out[col] = ""
    for col in ("n_seeds", "mean", "std", "ci_low", "ci_high", "size_mib", "mapping_min", "cache_hits",
                "calibration_gflops", "load_average"):
        out[col] = np.nan
    out["mark"] = ""  # recomputed below from the numbers; the CSV's marks are what the tests check it against
    return out[LONG_COLUMNS]


# -- marks -------------------------------------------------------------------------------------------


def _row_keys(df: pd.DataFrame, spec: TableSpec) -> pd.Series:
    if spec.group_is_block:
        return df["source"] + "\x1f" + df["method"] + "\x1f" + df["run_method"]
    return df["source"] + "\x1f" + df["group"] + "\x1f" + df["method"] + "\x1f" + df["run_method"]


def _row_scenes(df: pd.DataFrame) -> dict[tuple[str, str, str], list[str]]:
    """(source, block, row) -> the stored scenes of that row's per-scene cells (what its Average is over)."""
    per_scene = df[(df["source"] != REPORTED) & (df["scene"] != AVERAGE)]
    return {key: sorted(set(grp["scenes"])) for key, grp in per_scene.groupby(["source", "block", "_row"])}


def reference_rows(df: pd.DataFrame) -> pd.Series:
    """The long table's numbers of the reference rows (measured runs of ``rows.REFERENCE_LABELS``'
    methods; an imported file of the same name is no reference)."""
    return (df["source"] == MEASURED) & df["run_method"].map(is_reference_method).astype(bool)


def compute_marks(df: pd.DataFrame, spec: TableSpec, separated: Callable[..., bool] | None = None) -> pd.Series:
    """best / second per printed number (see the module docstring for the rule; the reference rows
    get none and are no one's rival). ``separated(source, a,
    b, scenes, metric)``: whether method ``a`` beats ``b`` on the stored ``scenes`` by its interval
    (``claims.Separation``); given, a measured (or imported) row gets a mark only where it is separated
    so from every row of the next printed value, judged on the cell's first metric (translation for
    Cambridge-style cells), and ranks below an unseparated one get none."""
    marks = pd.Series("", index=df.index, dtype=object)
    df = df.assign(_row=_row_keys(df, spec))
    scenes_of = _row_scenes(df) if separated is not None else {}
    ranked = (df["source"] != REPORTED) & ~reference_rows(df)  # a reference row is never ranked
    if spec.ranked_groups is None:
        ranked |= df["source"] == REPORTED
    else:
        ranked |= (df["source"] == REPORTED) & df["group"].isin(spec.ranked_groups)
    for (source, block, _scene), cell in df[ranked].groupby(["source", "block", "scene"], sort=False):
        style = block_style(block, spec.blocks)
        sign = -1.0 if STYLE_HIGHER_IS_BETTER[base_style(style)] else 1.0
        keys: dict[str, tuple[float, ...]] = {}
        for row, grp in cell.groupby("_row", sort=False):
            vals = dict(zip(grp["metric"], grp["value"], strict=True))
            if not all(m in vals and not np.isnan(vals[m]) for m in style_metrics(style)):
                continue
            keys[row] = tuple(sign * round_printed(vals[m], m) for m in style_metrics(style))
        if len(keys) < 2:
            continue  # one number alone is not "best" of anything
        distinct = sorted(set(keys.values()))
        if source != REPORTED:
            distinct = distinct[:-1]  # a mark says "better than another row": never the worst (or a full tie)
        for rank, mark in enumerate(spec.marks):
            if rank >= len(distinct):
                break
            winners = {row for row, k in keys.items() if k == distinct[rank]}
            if separated is not None and source != REPORTED:
                following = sorted(set(keys.values()))[rank + 1]
                runners = {row for row, k in keys.items() if k == following}
                if not _all_separated(cell, block, style_metrics(style)[0], winners, runners, scenes_of,
                                      separated):
                    break  # within the noise of the next row: no mark, and none below it
            hit = cell.index[cell["_row"].isin(winners)]
            marks.loc[hit] = mark
    return marks


def _all_separated(cell: pd.DataFrame, block: str, metric: str, winners: set[str], runners: set[str],
                   scenes_of: dict, separated: Callable[..., bool]) -> bool:
    """Every winner beats every runner-up by its interval on this cell's scenes."""
    method = {row: grp["run_method"].iloc[0] for row, grp in cell.groupby("_row")}
    source = cell["source"].iloc[0]
    for win in winners:
        for run in runners:
            if cell["scene"].iloc[0] == AVERAGE:
                scenes = sorted(set(scenes_of.get((source, block, win), []))
                                & set(scenes_of.get((source, block, run), [])))
            else:
                scenes = sorted(set(cell["scenes"]))
            if not scenes or not separated(source, method[win], method[run], scenes, metric):
                return False
    return True


# -- the table ---------------------------------------------------------------------------------------


def build_table(
    table: str,
    store=None,
    *,
    suites: Sequence[str] | None = None,
    include_reference: bool = True,
    reference_dir: Path | str | None = None,
    imported: bool = False,
    figures: Sequence[str] = (),
    cached_times: bool = True,
    separation: Callable[..., bool] | None = None,
    selection: RunSelection | None = None,
) -> pd.DataFrame:
    """The long table (see the module docstring): reported rows from results/reference (unless
    ``include_reference`` is False), then measured rows from ``store`` (a ``ResultStore``; None for
    none), optionally only the runs of ``suites`` (stored suite names); ``imported`` adds the runs of
    poses imported with ``scrbench score`` as rows of their own. ``figures`` (``OPTIONAL_FIGURES``:
    ``dcre``) adds those figures to the recall cells of the runs that have them. A mapping time the
    suite's cache shortened is marked ``CACHED_TIME_MARK``; with ``cached_times`` False it is left
    out ("-"). ``separation``: the ``table_separation`` of the same store, suites and ``imported``,
    shared by the tables of one suite so that each pair of rows is resampled once for all of them
    (None: one of this table's own). ``selection``: only its methods and scenes (``RunSelection``)."""
    unknown = sorted(set(figures) - set(OPTIONAL_FIGURES))
    if unknown:
        raise ScrbenchError(f"unknown table figure(s) {', '.join(unknown)}; known: {', '.join(OPTIONAL_FIGURES)}")
    spec = get_spec(table)
    parts = []
    if include_reference:
        parts.append(_reported_long(spec, reference_dir))
    if store is not None:
        # a suite's separation holds its table_runs: read once for every table of the suite, not per table
        known = getattr(separation, "runs", None)
        parts.append(_measured_long(store, spec, suites, imported, figures, cached_times, runs=known,
                                    selection=selection))
    parts = [p for p in parts if not p.empty]
    if not parts:
        return pd.DataFrame(columns=LONG_COLUMNS)
    df = pd.concat(parts, ignore_index=True) if len(parts) > 1 else parts[0].reset_index(drop=True)
    separated = None
    if store is not None and (df["source"] != REPORTED).any():
        separated = separation or table_separation(store, suites, imported, selection)
    df["mark"] = compute_marks(df, spec, separated)
    return df[LONG_COLUMNS]


def table_separation(store, suites: Sequence[str] | None, imported: bool = False,
                     selection: RunSelection | None = None):
    """What decides the measured marks of the tables of ``suites`` (``claims.Separation`` over their
    ``table_runs``): its bootstrap samples are drawn on first use and kept, so one per suite serves
    every table of it (and its claims table, ``Separation.pair_samples``)."""
    # here, not at the top: claims imports tables.placement, and loading the tables package loads this module
    from scrbench.benchmark.presentation.claims import Separation

    return Separation(store, table_runs(store, suites, imported, selection))


def _number(value, digits: int = 3) -> str:
    return "" if pd.isna(value) else f"{float(value):.{digits}f}"


def long_to_csv_frame(df: pd.DataFrame) -> pd.DataFrame:
    """The long table with numbers as printed (strings), the form written to ``<table>.csv``: ``value``
    as printed, ``mean``/``std``/``ci_*`` unrounded (6 significant digits), sizes and times to 3 decimals."""
    out = df.copy()
    out["value"] = [format_value(v, m) for v, m in zip(out["value"], out["metric"], strict=True)]
    for col in ("mean", "std", "ci_low", "ci_high"):
        out[col] = [("" if pd.isna(v) else f"{float(v):.6g}") for v in out[col]]
    for col in ("size_mib", "mapping_min"):
        out[col] = [_number(v) for v in out[col]]
    for col, digits in (("calibration_gflops", 1), ("load_average", 2)):
        out[col] = [_number(v, digits) for v in out[col]]
    out["n_seeds"] = [("" if pd.isna(v) else str(int(v))) for v in out["n_seeds"]]
    out["cache_hits"] = [("" if pd.isna(v) else str(int(v))) for v in out["cache_hits"]]
    return out


def measured_rows(df: pd.DataFrame) -> pd.DataFrame:
    """The long table's measured and imported rows (everything not from the paper)."""
    return df[df["source"] != REPORTED]


def _measured_labels(df: pd.DataFrame, table: str) -> dict[tuple[str, str], str]:
    """(label, run_method) -> printed method name; the registry name is added where two methods share
    a label (a plugin registered under the label of a built-in row)."""
    pairs = df[["method", "run_method"]].drop_duplicates()
    counts = pairs.groupby("method").size()
    return {(label, rm): (label if counts[label] == 1 else f"{label} ({rm})")
            for label, rm in pairs.itertuples(index=False)}


def _measured_order(table: str, pairs: Iterable[tuple[str, str]]) -> list[tuple[str, str]]:
    known = table_methods(table)
    # the table's rows in its order, then other methods (plugins) by name, then the reference rows
    return sorted(pairs, key=lambda p: (is_reference_method(p[1]), known.index(p[1]) if p[1] in known else len(known),
                                        p[1]))


def _seed_text(counts: Iterable[float]) -> str:
    values = sorted({int(c) for c in counts if not pd.isna(c)})
    if not values:
        return ""
    return str(values[0]) if len(values) == 1 else f"{values[0]}-{values[-1]}"


def cell_text(grp: pd.DataFrame, metrics: Sequence[str], spread: bool = False) -> str | None:
    """A cell as printed ("17/0.3", "52.9"); with ``spread``, each number with its spread: ``± std``
    over seeds, or ``[low, high]``, the bootstrap interval, where one seed ran. None when incomplete."""
    # only the columns read here, as lists: converting every cell's rows (``to_dict``) was most of the
    # tables of a 1,000-run store once the bootstrap samples are kept
    used = [c for c in ("metric", "value", "source", "std", "ci_low", "ci_high") if c in grp.columns]
    values = [grp[c].tolist() for c in used]  # a frame's to_dict per cell costs 10x its columns' tolist
    by_metric = {r["metric"]: r for r in (dict(zip(used, row, strict=True)) for row in zip(*values, strict=True))}
    if not all(m in by_metric and not pd.isna(by_metric[m]["value"]) for m in metrics):
        return None
    parts = []
    for m in metrics:
        r = by_metric[m]
        text = format_value(r["value"], m)
        if spread and r["source"] != REPORTED:
            if not pd.isna(r["std"]):
                text += f" ± {format_value(r['std'], m)}"
            elif not pd.isna(r["ci_low"]) and not pd.isna(r["ci_high"]):
                text += f" [{format_value(r['ci_low'], m)}, {format_value(r['ci_high'], m)}]"
        parts.append(text)
    return "/".join(parts)


def _blocks_of(df: pd.DataFrame, spec: TableSpec) -> list[Block]:
    """The paper's blocks, then one block per measured dataset (scenes sorted, an Average where printed)."""
    blocks = list(spec.blocks)
    mea = measured_rows(df)
    for key in sorted({k for k in mea["block"] if is_measured_block(k)}):
        scenes = sorted(set(mea.loc[(mea["block"] == key) & (mea["scene"] != AVERAGE), "scene"]))
        has_average = (mea.loc[mea["block"] == key, "scene"] == AVERAGE).any()
        blocks.append(measured_block(key, tuple(scenes) + ((AVERAGE,) if has_average else ())))
    if not (df["source"] == REPORTED).any():  # measured-only: drop paper blocks nobody fills
        filled = set(df["block"])
        blocks = [b for b in blocks if b.key in filled]
    return blocks


def _row_infos(mea: pd.DataFrame, key_of) -> dict[tuple[str, str], RowInfo]:
    """RowInfo per printed row; ``key_of(record)`` gives the printed row of a long record."""
    grouped: dict[tuple[str, str], list[dict]] = {}
    for r in mea.to_dict("records"):
        grouped.setdefault(key_of(r), []).append(r)
    infos = {}
    for row, records in grouped.items():
        prov = {f: ", ".join(sorted({p for r in records for p in str(r[f]).split(", ")} - {NONE, ""})) or NONE
                for f in PROVENANCE_FIELDS}
        infos[row] = RowInfo(records[0]["source"], _seed_text(r["n_seeds"] for r in records), prov,
                             tuple(dict.fromkeys(r["run_method"] for r in records)),
                             _row_regime(records), ", ".join(sorted({str(r.get("budget") or "-") for r in records})))
    return infos


def _row_regime(records: list[dict]) -> str:
    """A printed row's regime text: its methods' texts (one, unless a row gathers several methods, as a
    table printed with scenes as rows does), those out of regime or unknown joined."""
    texts = list(dict.fromkeys(str(r.get("regime") or "") for r in records if r.get("regime")))
    shown = [t for t in texts if t != "in regime"]
    return "; ".join(shown) if shown else ("in regime" if texts else "")


def to_wide(df: pd.DataFrame, table: str, spread: bool = False) -> WideTable:
    """Arrange a long table as printed (cells and marks): reported rows in the paper's order, then
    measured, then imported ones; a "Seeds" column where measured rows are shown. ``spread`` prints
    each measured number with its spread (``cell_text``)."""
    spec = get_spec(table)
    if spec.scenes_as_rows:
        return _to_wide_by_scene(df, spec, spread)
    rep = df[df["source"] == REPORTED]
    mea = measured_rows(df)

    row_index: list[tuple[str, str]] = []
    row_of: dict[tuple[str, str, str, str], tuple[str, str]] = {}  # (source, group, method, run_method) -> row
    for group, method in rep[["group", "method"]].drop_duplicates().itertuples(index=False):
        row = (GROUP_TITLES[REPORTED], method) if spec.group_is_block else (group, method)
        if row not in row_index:
            row_index.append(row)
        row_of[(REPORTED, group, method, "")] = row
    for source in (MEASURED, IMPORTED):
        part = mea[mea["source"] == source]
        labels = _measured_labels(part, table)
        for label, rm in _measured_order(table, part[["method", "run_method"]].drop_duplicates()
                                         .itertuples(index=False)):
            row = (GROUP_TITLES[source], labels[(label, rm)])
            row_index.append(row)
            for group in part.loc[(part["method"] == label) & (part["run_method"] == rm), "group"].unique():
                row_of[(source, group, label, rm)] = row

    blocks = _blocks_of(df, spec)
    columns: list[tuple[str, str]] = []
    if spec.show_size_time:
        columns += [("", "Size"), ("", "Mapping Time")]
    if len(mea):
        columns.append(SEEDS_COLUMN)
    col_of: dict[tuple[str, str], tuple[str, str]] = {}
    for b in blocks:
        for scene in b.scenes:
            columns.append((b.title, scene))
            col_of[(b.key, scene)] = (b.title, scene)
    index = pd.MultiIndex.from_tuples(row_index, names=["Group", "Method"])
    cols = pd.MultiIndex.from_tuples(columns)
    cells = pd.DataFrame("-", index=index, columns=cols, dtype=object)
    marks = pd.DataFrame("", index=index, columns=cols, dtype=object)
    origins: dict = {}

    styles = {b.key: b.style for b in blocks}
    for key, grp in df.groupby(["source", "group", "method", "run_method", "block", "scene"], sort=False):
        source, group, method, rm, block, scene = key
        placed_row, placed_col = row_of.get((source, group, method, rm)), col_of.get((block, scene))
        if placed_row is None or placed_col is None:
            continue
        row, col = placed_row, placed_col
        text = cell_text(grp, cell_metrics(styles[block], grp["metric"]), spread)
        if text is not None:
            cells.loc[row, col] = text
            marks.loc[row, col] = grp["mark"].iloc[0]
        if source != REPORTED:
            origins[(row, col)] = CellOrigin(source, rm, block, scene, str(grp["scenes"].iloc[0]))
        if spec.show_size_time:
            first = grp.iloc[0]
            cells.loc[row, ("", "Size")] = first["size"] or "-"
            cells.loc[row, ("", "Mapping Time")] = first["mapping_time"] or "-"
    infos = _row_infos(mea, lambda r: row_of[(r["source"], r["group"], r["method"], r["run_method"])])
    for row, info in infos.items():
        cells.loc[row, SEEDS_COLUMN] = _seeds_cell(info)
    if len(mea):
        cells.loc[[r for r in row_index if r not in infos], SEEDS_COLUMN] = ""
    return WideTable(spec, cells, marks, infos, origins, budget_notes=_budget_notes(mea),
                     times=times_note(df) if spec.show_size_time else "")


def _seeds_cell(info: RowInfo) -> str:
    """The Seeds cell, with ``OUT_MARK`` where a run of the row is out of regime (the wide CSV's and
    the terminal's mark; LaTeX and the report mark the row's name and say why below the table)."""
    return (info.seeds or "-") + (f" {OUT_MARK}" if info.out_of_regime else "")


def _budget_notes(mea: pd.DataFrame) -> tuple[str, ...]:
    """The table's budget footnotes, as its measured rows carry them."""
    notes = [n for n in mea["budget_note"].dropna().unique() if n] if "budget_note" in mea else []
    return tuple(part for note in notes for part in str(note).split("; "))


def regime_footnote(wide: WideTable) -> str:
    """What the regime mark of a table's rows says (empty when no row is out of regime): the rows,
    their failed checks, and where the checks are defined."""
    rows = [f"{method}: {info.regime}" for (_, method), info in wide.rows.items() if info.out_of_regime]
    if not rows:
        return ""
    return ("out of the method's regime (the head did not converge on its own mapping images by the "
            "regime check, docs/profiles.md): " + "; ".join(rows) + ".")


def reference_note(wide: WideTable) -> str:
    """The footnote of the reference rows (or columns) a printed table shows ("" for none): their
    marker, what each is, and that they are never ranked."""
    methods = {o.run_method for o in wide.origins.values()
               if o.source == MEASURED and is_reference_method(o.run_method)}
    return reference_footnote(methods) if methods else ""


#: Top header of the method columns in a table printed with scenes as rows.
METHOD_COLUMNS_TITLE = "Masks"


def _to_wide_by_scene(df: pd.DataFrame, spec: TableSpec, spread: bool) -> WideTable:
    """Scenes as rows (grouped by source and block, the Average last), methods as columns, as the
    paper prints its error-mask table."""
    rep = df[df["source"] == REPORTED]
    mea = measured_rows(df)
    blocks = _blocks_of(df, spec)
    method_cols: list[tuple[str, str]] = []
    col_of: dict[tuple[str, str, str], tuple[str, str]] = {}  # (source, method, run_method) -> column
    for method in rep["method"].drop_duplicates():
        col = (METHOD_COLUMNS_TITLE, method)
        method_cols.append(col)
        col_of[(REPORTED, method, "")] = col
    for source in (MEASURED, IMPORTED):
        part = mea[mea["source"] == source]
        labels = _measured_labels(part, spec.name)
        for label, rm in _measured_order(spec.name, part[["method", "run_method"]].drop_duplicates()
                                         .itertuples(index=False)):
            name = labels[(label, rm)] + (" (imported)" if source == IMPORTED else "")
            col = (METHOD_COLUMNS_TITLE, name)
            if col not in method_cols:
                method_cols.append(col)
            col_of[(source, label, rm)] = col
    row_index: list[tuple[str, str]] = []
    row_of: dict[tuple[str, str, str], tuple[str, str]] = {}  # (source, block, scene) -> row
    for source in (REPORTED, MEASURED, IMPORTED):
        part = df[df["source"] == source]
        for b in blocks:
            present = set(part.loc[part["block"] == b.key, "scene"])
            title = b.title if source == REPORTED else f"{GROUP_TITLES[source]}: {b.title}"
            if is_measured_block(b.key) and source != REPORTED:
                title = f"{GROUP_TITLES[source]}: {b.title.split(': ', 1)[1]}"
            for scene in b.scenes:
                if scene in present:
                    row = (title, scene)
                    row_index.append(row)
                    row_of[(source, b.key, scene)] = row
    columns = ([SEEDS_COLUMN] if len(mea) else []) + method_cols
    index = pd.MultiIndex.from_tuples(row_index, names=["Group", "Scene"])
    cols = pd.MultiIndex.from_tuples(columns)
    cells = pd.DataFrame("-", index=index, columns=cols, dtype=object)
    marks = pd.DataFrame("", index=index, columns=cols, dtype=object)
    origins: dict = {}
    for key, grp in df.groupby(["source", "method", "run_method", "block", "scene"], sort=False):
        source, method, rm, block, scene = key
        placed_row, placed_col = row_of.get((source, block, scene)), col_of.get((source, method, rm))
        if placed_row is None or placed_col is None:
            continue
        row, col = placed_row, placed_col
        text = cell_text(grp, cell_metrics(block_style(block, spec.blocks), grp["metric"]), spread)
        if text is not None:
            cells.loc[row, col] = text
            marks.loc[row, col] = grp["mark"].iloc[0]
        if source != REPORTED:
            origins[(row, col)] = CellOrigin(source, rm, block, scene, str(grp["scenes"].iloc[0]))
    infos = _row_infos(mea, lambda r: row_of[(r["source"], r["block"], r["scene"])])
    for row, info in infos.items():
        cells.loc[row, SEEDS_COLUMN] = _seeds_cell(info)
    if len(mea):
        cells.loc[[r for r in row_index if r not in infos], SEEDS_COLUMN] = ""
    return WideTable(spec, cells, marks, infos, origins, budget_notes=_budget_notes(mea),
                     times=times_note(df) if spec.show_size_time else "")


__all__ = ["CellOrigin", "RowInfo", "WideTable", "block_title", "build_table", "cell_text", "compute_marks",
           "long_to_csv_frame", "measured_rows", "reference_note", "reference_rows", "table_runs", "table_separation",
           "to_wide"]
