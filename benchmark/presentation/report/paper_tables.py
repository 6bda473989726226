"""The paper's tables as HTML-ready rows: ``tables.build_table`` / ``to_wide`` give the cells as the
paper prints them (reported rows, then measured ones, best / second marks); this adds what a page
needs on top: the run page each measured cell comes from, and ``± std`` where several seeds ran.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from scrbench.benchmark.presentation.plots import format_mean_std, mean_std
from scrbench.benchmark.presentation.report.model import ReportData
from scrbench.benchmark.presentation.tables.build import REPORTED, WideTable, reference_note, regime_footnote, to_wide
from scrbench.benchmark.presentation.tables.placement import block_style
from scrbench.benchmark.presentation.tables.reference import AVERAGE, TableSpec, format_value, style_metrics
from scrbench.benchmark.results.provenance import describe_changes, profile_changes
from scrbench.benchmark.results.regime import OUT_MARK
from scrbench.benchmark.scoring.thresholds import get_thresholds

#: The recall every table prints: shown first among a scene table's recalls.
KEY_RECALL = "recall_5cm_5deg_pct"


@dataclass
class Cell:
    text: str
    mark: str = ""          # "best" / "second" / ""
    href: str | None = None  # the run page of a measured per-scene cell
    title: str = ""
    spread: str = ""         # "± 2/0.1" over several seeds
    measured: bool = False


@dataclass
class Row:
    method: str
    cells: list[Cell]
    ran_with: str = ""       # seeds, backbone, expander, pose solver, profile, device of the row's runs


@dataclass
class Group:
    title: str
    rows: list[Row] = field(default_factory=list)
    measured: bool = False


@dataclass
class HtmlTable:
    name: str
    caption: str
    header_blocks: list[tuple[str, int]]   # (block title, colspan), the first header row
    header_columns: list[str]              # the second header row
    groups: list[Group]
    n_measured: int
    marks: tuple[str, ...]
    row_header: str = "Method"             # "Scene" where the paper prints scenes as rows
    #: Under the table: what its regime mark says, and its budget notes (``tables.WideTable``).
    notes: tuple[str, ...] = ()
    reference_note: str = ""               # the reference rows' footnote, where the table shows them


def _spread(per_metric: list[list[float]], metrics: tuple[str, ...]) -> str:
    parts = []
    for values, metric in zip(per_metric, metrics, strict=True):
        _, std = mean_std(values)
        if not np.isfinite(std):
            return ""
        parts.append(format_value(std, metric))
    return "± " + "/".join(parts)


def html_table(df: pd.DataFrame, spec: TableSpec, data: ReportData, run_href) -> HtmlTable:
    """The page form of ``build_table``'s long table ``df``; ``run_href(run_id)`` gives a run page's link."""
    wide: WideTable = to_wide(df, spec.name)
    cells, marks = wide.cells, wide.marks
    mea = df[df["source"] != REPORTED]
    # stored scenes of each (run_method, block): what an Average cell averages
    block_scenes: dict[tuple[str, str], list[str]] = {}
    for (rm, block), grp in mea[mea["scene"] != AVERAGE].groupby(["run_method", "block"], sort=False):
        block_scenes[(rm, block)] = sorted(set(grp["scenes"]))

    header_blocks: list[tuple[str, int]] = []
    for title, _ in cells.columns:
        if header_blocks and header_blocks[-1][0] == title:
            header_blocks[-1] = (title, header_blocks[-1][1] + 1)
        else:
            header_blocks.append((title, 1))
    groups: list[Group] = []
    texts, row_marks = cells.to_numpy(dtype=object), marks.reindex_like(cells).to_numpy(dtype=object)
    columns = list(cells.columns)
    for i, (group, method) in enumerate(cells.index):
        info = wide.rows.get((group, method))
        if not groups or groups[-1].title != group:
            groups.append(Group(group, measured=info is not None))
        row_cells = []
        for j, col in enumerate(columns):
            cell = Cell(str(texts[i, j]), str(row_marks[i, j]))
            origin = wide.origins.get(((group, method), col))
            if origin is not None:
                _measured_cell(cell, (origin.run_method, origin.block, origin.stored_scene), block_scenes, spec,
                               data, run_href)
            row_cells.append(cell)
        ran_with = ""
        if info is not None:
            changes = runs_changes(data.latest[data.latest["method"].isin(info.run_methods)])
            budget = f"budget {info.budget}" if info.budget and info.budget != "-" else ""
            ran_with = " · ".join(p for p in (f"{info.seeds} seed(s)" if info.seeds else "", info.note(), changes,
                                              info.regime, budget) if p)
        label = f"{method} {OUT_MARK}" if info is not None and info.out_of_regime else method
        groups[-1].rows.append(Row(label, row_cells, ran_with))
    regime = regime_footnote(wide)
    notes = ((f"{OUT_MARK} {regime}",) if regime else ()) + tuple(f"Budgets: {n}." for n in wide.budget_notes)
    return HtmlTable(spec.name, spec.caption, header_blocks, [c[1] for c in cells.columns], groups, len(wide.rows),
                     spec.marks, "Scene" if spec.scenes_as_rows else "Method", notes, reference_note(wide))


def _measured_cell(cell: Cell, hit: tuple[str, str, str], block_scenes: dict, spec: TableSpec, data: ReportData,
                   run_href) -> None:
    run_method, block, stored_scene = hit
    metrics = style_metrics(block_style(block, spec.blocks))  # the figures the cell's intervals are about
    cell.measured = True
    if stored_scene:  # one scene's cell: its runs, one per seed
        runs = data.seed_runs(run_method, stored_scene)
        if runs.empty:
            return
        first = runs.iloc[0]
        cell.href = run_href(int(first["run_id"]))
        seed_runs = ", ".join(f"seed {int(s)}: run {int(r)}" for s, r in zip(runs["seed"], runs["run_id"], strict=True))
        cell.title = f"{run_method} on {stored_scene} ({seed_runs})"
        if len(runs) > 1:
            cell.spread = _spread([runs[m].astype(float).tolist() for m in metrics], metrics)
        return
    # an Average: per seed, the mean over the block's scenes (where every scene has that seed)
    scenes = block_scenes.get((run_method, block), [])
    per_scene = [data.seed_runs(run_method, s).set_index("seed") for s in scenes]
    if not per_scene:
        return
    seeds = sorted(set.intersection(*(set(p.index) for p in per_scene)))
    cell.title = f"{run_method}: mean over {len(scenes)} scenes ({', '.join(scenes)})"
    if len(seeds) > 1:
        per_metric = [[float(np.mean([p.loc[s, m] for p in per_scene])) for s in seeds] for m in metrics]
        cell.spread = _spread(per_metric, metrics)


def runs_changes(runs: pd.DataFrame) -> str:
    """What the runs behind a row set otherwise than their profile (``benchmark.results.provenance.profile_changes``):
    ``not the profile's: epochs 40``; the distinct values joined where seeds or scenes differ."""
    merged: dict[str, list[str]] = {}
    for _, run in runs.iterrows():
        for key, value in profile_changes(run).items():
            merged.setdefault(key, [])
            if str(value) not in merged[key]:
                merged[key].append(str(value))
    if not merged:
        return ""
    return "not the profile's: " + describe_changes({k: "/".join(v) for k, v in merged.items()})


def scene_rows(data: ReportData, scene: str, run_href) -> tuple[list[str], list[dict]]:
    """The per-scene method table: (recall columns present, one dict per method)."""
    runs = data.scene_runs(scene)

    known = [th.column for th in sorted(get_thresholds(), key=lambda th: (th.t_m, th.r_deg))]  # strictest first
    present = [c for c in runs.columns if c.startswith("recall_") and c.endswith("_pct") and runs[c].notna().any()]
    recalls = [c for c in known if c in present] + sorted(set(present) - set(known))
    # the key figure first (the tables' recall), then the others strictest first
    recalls = sorted(recalls, key=lambda c: c != KEY_RECALL)
    rows = []
    for method in [m for m in data.methods if m in set(runs["method"])]:
        grp = data.seed_runs(method, scene)

        def stat(col: str, metric: str, grp=grp) -> dict:
            values = grp[col].astype(float).tolist() if col in grp else []
            mean, _ = mean_std(values)
            return {"text": format_mean_std(values, metric) if values else "-",
                    "sort": _sort_key(mean)}

        profiles = ", ".join(sorted(set(map(str, grp["profile"])))) if "profile" in grp else ""
        rows.append({
            "method": method,
            "ran_with": " · ".join(p for p in (f"profile {profiles}" if profiles else "", runs_changes(grp)) if p),
            "seeds": [{"seed": int(s), "href": run_href(int(r))} for s, r in zip(grp["seed"], grp["run_id"],
                                                                                 strict=True)],
            "median_t_cm": stat("median_t_cm", "median_t_cm"),
            "median_r_deg": stat("median_r_deg", "median_r_deg"),
            "recalls": [stat(c, c) for c in recalls],
            "localized_pct": stat("localized_pct", "localized_pct"),
            "size_mib": _plain(grp["size_mib"], 2),
            "mapping_min": _plain(grp["mapping_min"], 1),
            "mean_query_s": _plain(grp["mean_query_s"] if "mean_query_s" in grp else pd.Series(dtype=float), 3),
        })
    return recalls, rows


def _sort_key(value: float) -> str:
    if value is None or np.isnan(value):
        return ""
    return "Infinity" if value == np.inf else repr(float(value))


def _plain(values: pd.Series, decimals: int) -> dict:
    mean, _ = mean_std(values.astype(float).tolist())
    return {"text": "-" if not np.isfinite(mean) else f"{mean:.{decimals}f}", "sort": _sort_key(mean)}


def recall_title(column: str) -> str:
    """``recall_5cm_5deg_pct`` -> "5cm/5deg"."""
    return column.removeprefix("recall_").removesuffix("_pct").replace("_", "/")
