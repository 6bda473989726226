"""A figure over time: every done run of a store with the code that produced it (``provenance``), its
value of one figure and that value's bootstrap interval (the ``<figure>_ci_low`` / ``_ci_high`` keys
every run stores), and a plot of it.

Why every run, not only the latest per key: the history is the point. A rerun of a key with new code
supersedes the old run in the tables, but both belong on the time axis.

``history_table`` gives one row per run, oldest first; ``history_points`` groups the runs of one
(method, scene) that the same code produced (commit and dirty flag, else the version) into one point,
the mean over its seeds. ``history_figure`` draws every run with its CI as an error bar and one line
per (method, scene) through those points; x is the time they finished, tick labels the commits.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from scrbench.benchmark.execution.harness import run_harness, short_commit
from scrbench.benchmark.scoring.bootstrap import ci_keys
from scrbench.errors import ScrbenchError

if TYPE_CHECKING:
    from matplotlib.figure import Figure  # imported where a figure is drawn: the table needs none

DEFAULT_FIGURE = "median_t_cm"
#: Columns of ``history_table``.
COLUMNS = ["run_id", "suite", "method", "scene", "seed", "finished_at", "version", "commit", "dirty", "code",
           "value", "ci_low", "ci_high"]
POINT_COLUMNS = ["method", "scene", "code", "version", "commit", "dirty", "finished_at", "n_runs", "seeds",
                 "value", "low", "high", "interval"]


def history_table(store, figure: str = DEFAULT_FIGURE, *, methods: Sequence[str] | None = None,
                  scenes: Sequence[str] | None = None, suite: str | None = None) -> pd.DataFrame:
    """One row per done run (``COLUMNS``), oldest first. ``code`` is the short commit (``+`` when the
    tree was dirty), else the version; runs recorded before the commit was kept have commit None."""
    runs = store.runs(status="done", method=list(methods) if methods else None,
                      scene=list(scenes) if scenes else None, suite=suite)
    return history_rows(runs, figure)


def history_rows(runs: pd.DataFrame, figure: str = DEFAULT_FIGURE) -> pd.DataFrame:
    """``history_table`` of runs already read (``ResultStore.runs`` rows; failed runs are left out)."""
    if "status" in runs.columns:
        runs = runs[runs["status"] == "done"]
    if runs.empty:
        return pd.DataFrame(columns=COLUMNS)
    if figure not in runs.columns:
        known = sorted(c for c in runs.columns if f"{c}_ci_low" in runs.columns)
        raise ScrbenchError(f"no run selected stores the figure {figure!r}; figures with intervals: "
                            f"{', '.join(known) or 'none'}")
    runs = runs[runs[figure].notna()]
    lo_key, hi_key = ci_keys(figure)
    rows = []
    for r in runs.sort_values(["finished_at", "run_id"]).to_dict(orient="records"):
        info = run_harness(r.get("extra"))
        version = info["version"] or r.get("code_version")
        rows.append({"run_id": int(r["run_id"]), "suite": r["suite"], "method": r["method"], "scene": r["scene"],
                     "seed": int(r["seed"]), "finished_at": float(r["finished_at"]), "version": version,
                     "commit": info["commit"], "dirty": info["dirty"],
                     "code": short_commit(info) if info["commit"] else str(version),
                     "value": float(r[figure]), "ci_low": _float(r.get(lo_key)), "ci_high": _float(r.get(hi_key))})
    return pd.DataFrame(rows, columns=COLUMNS)


def _float(value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return math.nan
    return v


def history_points(table: pd.DataFrame) -> pd.DataFrame:
    """The runs of ``history_table`` grouped per (method, scene, code): the mean over the group's runs
    (its seeds; infinite when one is), when the last of them finished, how many and which seeds."""
    if table.empty:
        return pd.DataFrame(columns=POINT_COLUMNS)
    rows = []
    for (method, scene, code), g in table.groupby(["method", "scene", "code"], sort=False):
        rows.append({"method": method, "scene": scene, "code": code, "version": g["version"].iloc[-1],
                     "commit": g["commit"].iloc[-1], "dirty": g["dirty"].iloc[-1],
                     "finished_at": float(g["finished_at"].max()), "n_runs": len(g),
                     "seeds": ",".join(str(s) for s in sorted(g["seed"])), "value": float(g["value"].mean())})
    return pd.DataFrame(rows, columns=POINT_COLUMNS).sort_values(["method", "scene", "finished_at"],
                                                                 kind="stable").reset_index(drop=True)


def history_markdown(table: pd.DataFrame, figure: str) -> str:
    """The table as markdown: one line per run, oldest first."""
    lines = [f"# scrbench history: {figure}", ""]
    if table.empty:
        return "\n".join(lines + ["No done runs with this figure.", ""])
    from scrbench.benchmark.presentation.report.model import when

    lines += [f"| finished | code | version | suite | method | scene | seed | {figure} | CI |",
              "|---|---|---|---|---|---|---:|---:|---:|"]
    for r in table.itertuples(index=False):
        ci = "-" if math.isnan(r.ci_low) or math.isnan(r.ci_high) else f"[{r.ci_low:.4g}, {r.ci_high:.4g}]"
        lines.append(f"| {when(r.finished_at)} | {r.code} | {r.version} | {r.suite} | {r.method} | {r.scene} | "
                     f"{r.seed} | {r.value:.4g} | {ci} |")
    return "\n".join(lines) + "\n"


def _dates(seconds: pd.Series) -> np.ndarray:
    from matplotlib.dates import date2num

    return date2num(pd.to_datetime(seconds.to_numpy(float), unit="s").to_numpy())


def history_figure(table: pd.DataFrame, figure: str) -> Figure:
    """Per (method, scene): every run as a marker with its bootstrap CI as error bar, and a line through
    the mean of each code's runs (``history_points``); x is when they finished (UTC), the x tick labels
    name the code (commit, or version) of each point. A log y axis when values span more than 20x."""
    from matplotlib.figure import Figure

    from scrbench.benchmark.presentation import plots

    fig = Figure(figsize=(8.0, 4.2), layout="constrained")
    ax = fig.add_subplot()
    runs = table[np.isfinite(table["value"].to_numpy(float))] if not table.empty else table
    if runs.empty:
        ax.text(0.5, 0.5, "no runs with a finite value", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return fig
    points = history_points(runs)
    keys = list(dict.fromkeys(zip(runs["method"], runs["scene"], strict=True)))
    styles = plots.method_styles([f"{m} @ {s}" for m, s in keys])
    for method, scene in keys:
        label = f"{method} @ {scene}"
        style = styles[label]
        g = runs[(runs["method"] == method) & (runs["scene"] == scene)]
        y = g["value"].to_numpy(float)
        below = np.nan_to_num(np.clip(y - g["ci_low"].to_numpy(float), 0, None), nan=0.0, posinf=0.0)
        above = np.nan_to_num(np.clip(g["ci_high"].to_numpy(float) - y, 0, None), nan=0.0, posinf=0.0)
        ax.errorbar(_dates(g["finished_at"]), y, yerr=[below, above], color=style.color, linestyle="none",
                    marker=style.marker, markersize=4, capsize=3, alpha=0.75)
        p = points[(points["method"] == method) & (points["scene"] == scene)]
        ax.plot(_dates(p["finished_at"]), p["value"].to_numpy(float), color=style.color, linestyle=style.dashes,
                label=label)
    ticks = points.drop_duplicates("code", keep="last")
    ax.set_xticks(_dates(ticks["finished_at"]),
                  [f"{c}\n{pd.Timestamp(t, unit='s'):%m-%d %H:%M}" for c, t in
                   zip(ticks["code"], ticks["finished_at"], strict=True)], fontsize=7)
    values = runs["value"].to_numpy(float)
    if values.min() > 0 and values.max() / values.min() > 20:
        ax.set_yscale("log")
    ax.set_ylabel(figure)
    ax.set_xlabel("finished (UTC), and the code that ran")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"{figure} over time: each run with its bootstrap CI, lines through the mean per code", fontsize=9)
    return fig


def write_history_plot(store, out: Path | str, figure: str = DEFAULT_FIGURE, **filters) -> Path:
    """``history_figure`` of a store's runs written to ``out`` (.png or .svg)."""
    from scrbench.files import save_figure

    return save_figure(history_figure(history_table(store, figure, **filters), figure), out)
