"""Pictures of stored runs (matplotlib ``Figure`` objects on the Agg canvas: no pyplot state, no display).

- ``cumulative_figure``: per method, the share of a scene's queries whose translation (left) and
  rotation (right) error is below x. Failed queries never count, so a curve that stops below 100 %
  shows the failure rate. Several seeds are drawn faintly one by one, and their *average curve*
  on top: at each height p, the mean over seeds of the error below which p of that seed's queries
  fall (the mean of the per-seed quantile functions). At 50 % that is the mean of the per-seed
  medians, which is exactly what the tables print, so the curve, the dot on its 50 % crossing and
  the legend agree with the table; pooling the queries of all seeds into one curve would not.
- ``trajectory_figure``: a run's query camera centres (ground truth), seen along the direction in which
  the trajectory varies least (its two main axes span the picture, whatever the world's up axis: a
  top view for a ground-level trajectory), coloured by translation error on a log scale; failed
  queries as black crosses, the first query as a triangle.
- ``bench_figure``: ``scrbench bench`` figures against their limits, one bar chart per target, every
  axis starting at zero.

Every method gets a (colour, line style, marker) triple from ``method_styles``: ten colours times four
line styles, so 40 methods are told apart even in print. ``save_figure`` writes PNG or SVG by the
file's suffix; SVG keeps its text as text (small files, selectable labels).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib as mpl
import numpy as np
import pandas as pd
from matplotlib.colorbar import Colorbar
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from scrbench.benchmark.presentation.tables.reference import format_value
from scrbench.errors import ScrbenchError
from scrbench.files import save_figure
from scrbench.names import file_name

#: Colour-blind-safe ten-colour cycle (matplotlib's "tab10" reordered so neighbours differ most).
PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#17becf", "#e377c2",
           "#7f7f7f", "#bcbd22")
LINESTYLES: tuple[tuple[str, str | tuple], ...] = (
    ("solid", "-"), ("dashed", (0, (5, 2))), ("dotted", (0, (1, 1.5))), ("dashdot", (0, (6, 2, 1, 2))))
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">", "h")
#: Most levels a cumulative curve is drawn at: thousands of queries still make a small SVG.
MAX_LEVELS = 400
#: Levels of a faint single-seed curve under a method's average: a scene of 100 runs stays a small file.
SEED_LEVELS = 50
TRAJECTORY_CMAP = "RdYlBu_r"
#: Colours of the trajectory's error scale: few enough that the colour bar stays vector in SVG.
TRAJECTORY_LEVELS = 40
#: Plain tick labels on log axes ("0.1", "10", not mathtext powers): readable, and far cheaper to lay out.
_PLAIN = FuncFormatter(lambda v, _pos: f"{v:g}")


def _plain_log_ticks(axis) -> None:
    """Ticks at 1, 2, 5 x 10^k, labelled plainly, no minor ticks (each tick is costly to lay out)."""
    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(_PLAIN)
    axis.set_minor_locator(LogLocator(base=10, subs=()))
    axis.set_minor_formatter(NullFormatter())


@dataclass(frozen=True)
class Style:
    """How one method is drawn; ``dash_name`` is the line style in words (for legends and tests)."""

    color: str
    dash_name: str
    dashes: Any  # a named line style or a dash tuple (offset, (on, off, ...)), as matplotlib takes it
    marker: str


def method_styles(methods: Sequence[str]) -> dict[str, Style]:
    """A distinct (colour, line style) pair, plus a marker, for each method, in the order given: the
    first ten get the ten colours with solid lines, the next ten dashed, and so on. Pass the same full
    list to every figure of a report so a method looks the same everywhere."""
    styles = {}
    for i, method in enumerate(dict.fromkeys(methods)):
        name, dashes = LINESTYLES[(i // len(PALETTE)) % len(LINESTYLES)]
        styles[method] = Style(PALETTE[i % len(PALETTE)], name, dashes, MARKERS[i % len(MARKERS)])
    return styles


# -- numbers the tables print --------------------------------------------------------------------------


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """(mean, sample standard deviation) over seeds, the way the tables average seeds; std is NaN for
    one seed, and both are infinite when a seed's median is (most of its queries failed)."""
    v = np.asarray([float(x) for x in values], dtype=float)
    v = v[~np.isnan(v)]
    if v.size == 0:
        return float("nan"), float("nan")
    mean = float(v.mean())
    if v.size < 2:
        return mean, float("nan")
    return mean, (float(v.std(ddof=1)) if np.isfinite(v).all() else float("inf"))


def format_mean_std(values: Sequence[float], metric: str) -> str:
    """"12", or "12 ± 3" over several seeds, with the decimals the tables print for ``metric``."""
    mean, std = mean_std(values)
    text = format_value(mean, metric) or "-"
    if np.isfinite(std):
        text += f" ± {format_value(std, metric)}"
    return text


# -- cumulative error curves -----------------------------------------------------------------------------


@dataclass
class MethodErrors:
    """A method's per-query errors on one scene, one array per seed, with the per-seed summaries the
    store holds (the numbers the tables average)."""

    method: str
    seeds: list[int] = field(default_factory=list)
    t_cm: list[np.ndarray] = field(default_factory=list)
    r_deg: list[np.ndarray] = field(default_factory=list)
    median_t_cm: list[float] = field(default_factory=list)
    median_r_deg: list[float] = field(default_factory=list)
    localized_pct: list[float] = field(default_factory=list)

    def label(self) -> str:
        """The legend text: the table's cell (mean ± std over seeds), then the share localized."""
        n = len(self.seeds)
        seeds = f", {n} seeds" if n > 1 else ""
        loc = mean_std(self.localized_pct)[0]
        return (f"{self.method}: {format_mean_std(self.median_t_cm, 'median_t_cm')} cm / "
                f"{format_mean_std(self.median_r_deg, 'median_r_deg')}° ({loc:.0f}% localized{seeds})")


def _levels(sizes: Sequence[int], max_levels: int = MAX_LEVELS) -> np.ndarray:
    """Heights (shares of queries, 0..1) where some seed's empirical CDF jumps; 0.5 always included,
    thinned to ``max_levels`` for long runs."""
    total = sum(sizes)
    if total > max_levels:
        return np.linspace(0.0, 1.0, max_levels + 1)[:-1]
    levels = np.unique(np.concatenate([np.arange(n) / n for n in sizes if n] + [np.array([0.5])]))
    return levels


def _upper_quantile(sorted_values: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """``sorted(x)[floor(p n)]`` for each level p: the inverse of the empirical CDF, and at p = 0.5
    the upper median the scorer reports."""
    n = sorted_values.size
    idx = np.minimum(np.floor(levels * n + 1e-9).astype(int), n - 1)
    return sorted_values[idx]


def curve_steps(per_seed: Sequence[np.ndarray],
                max_levels: int = MAX_LEVELS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The steps of the cumulative curve of several seeds: for step k, the error ``x[k]`` (the mean
    over seeds of their quantiles at that level, ``MethodErrors``'s docstring says why) where the
    curve rises from ``bottom[k]`` to ``top[k]`` (shares of queries, 0..1). Infinite errors (failed
    queries) end the curve; one seed gives its own empirical CDF exactly. ``average_curve`` draws
    the staircase in matplotlib, the report's run pages in the browser, both from these steps; at
    most ``max_levels`` steps (a long run's curve is drawn at evenly spaced levels)."""
    arrays = [np.sort(np.where(np.isnan(a), np.inf, np.asarray(a, float))) for a in per_seed if len(a)]
    if not arrays:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    levels = _levels([a.size for a in arrays], max_levels)
    x = np.mean([_upper_quantile(a, levels) for a in arrays], axis=0)
    finite = np.isfinite(x)
    if not finite.any():
        return np.zeros(0), np.zeros(0), np.zeros(0)
    last = int(np.flatnonzero(finite)[-1])  # quantiles grow with the level: finite ones come first
    top = np.append(levels[1:], 1.0)[: last + 1]  # each level's step rises to the next level
    return x[: last + 1], levels[: last + 1], top


def average_curve(per_seed: Sequence[np.ndarray], max_levels: int = MAX_LEVELS) -> tuple[np.ndarray, np.ndarray]:
    """The cumulative curve of several seeds as a staircase (x = error, y = % of queries) through
    the steps of ``curve_steps``."""
    x, bottom, top = curve_steps(per_seed, max_levels)
    return np.repeat(x, 2), 100.0 * np.column_stack([bottom, top]).ravel()


def scene_errors(runs: pd.DataFrame, queries: Callable[[int], pd.DataFrame],
                 methods: Sequence[str] | None = None) -> list[MethodErrors]:
    """``MethodErrors`` per method from one scene's latest runs (one row per seed) and a function
    returning a run's per-query errors (``ResultStore.query_errors``: no poses needed)."""
    order = list(methods) if methods else sorted(runs["method"].unique())
    out = []
    for method in order:
        grp = runs[runs["method"] == method].sort_values("seed")
        errs = MethodErrors(method)
        for row in grp.itertuples(index=False):
            q = queries(int(row.run_id))
            if q.empty:
                continue
            errs.seeds.append(int(row.seed))
            errs.t_cm.append(q["t_err_m"].to_numpy(float) * 100.0)
            errs.r_deg.append(q["r_err_deg"].to_numpy(float))
            for attr, col in (("median_t_cm", "median_t_cm"), ("median_r_deg", "median_r_deg"),
                              ("localized_pct", "localized_pct")):
                getattr(errs, attr).append(float(getattr(row, col)) if col in grp.columns else float("nan"))
        if errs.seeds:
            out.append(errs)
    return out


def cumulative_figure(scene: str, errors: Sequence[MethodErrors], styles: dict[str, Style] | None = None) -> Figure:
    """Translation and rotation cumulative error curves of ``errors`` (see the module docstring)."""
    if not errors:
        raise ScrbenchError(f"no stored queries on scene {scene!r}")
    styles = styles or method_styles([e.method for e in errors])
    n_rows = int(np.ceil(len(errors) / 2))
    # fixed placement in inches (a layout engine would cost more than the drawing): the plots on top,
    # the legend's rows below them
    plot_h, legend_h, top_h, bottom_h = 3.6, 0.19 * n_rows + 0.1, 0.4, 0.5
    height = plot_h + legend_h + top_h + bottom_h
    fig = Figure(figsize=(10.5, height))
    fig.subplots_adjust(left=0.065, right=0.985, wspace=0.22, top=1 - top_h / height,
                        bottom=(legend_h + bottom_h) / height)
    ax_t, ax_r = fig.subplots(1, 2)
    ranges = {"t": [np.inf, 0.0], "r": [np.inf, 0.0]}
    for errs in errors:
        st = styles[errs.method]
        for ax, key, per_seed, medians in ((ax_t, "t", errs.t_cm, errs.median_t_cm),
                                           (ax_r, "r", errs.r_deg, errs.median_r_deg)):
            if len(per_seed) > 1:
                for values in per_seed:
                    xs, ys = average_curve([values], SEED_LEVELS)
                    ax.plot(xs, ys, color=st.color, lw=0.7, alpha=0.35, linestyle=st.dashes)
            xs, ys = average_curve(per_seed)
            ax.plot(xs, ys, color=st.color, lw=1.7, linestyle=st.dashes)
            median = mean_std(medians)[0]
            if np.isfinite(median):
                ax.plot([median], [50.0], marker=st.marker, color=st.color, ms=5, mec="white", mew=0.6,
                        linestyle="none")
            pos = xs[xs > 0]
            if pos.size:
                ranges[key][0] = min(ranges[key][0], pos.min())
                ranges[key][1] = max(ranges[key][1], pos.max())
    for ax, key, what, unit in ((ax_t, "t", "translation error", "cm"), (ax_r, "r", "rotation error", "deg")):
        lo, hi = ranges[key]
        ax.set_xscale("log")
        _plain_log_ticks(ax.xaxis)
        if np.isfinite(lo) and hi > 0:
            ax.set_xlim(min(lo, 5.0) / 1.5, max(hi, 5.0) * 1.5)
        ax.axvline(5.0, color="0.4", ls=":", lw=1)
        ax.axhline(50.0, color="0.6", ls=":", lw=0.8)
        ax.set_ylim(0, 100)
        ax.set_xlabel(f"{what} ({unit}, log scale)")
        ax.set_ylabel(f"queries with {what} below x (%)")
        ax.grid(True, which="major", alpha=0.25)
    handles = [Line2D([], [], color=styles[e.method].color, linestyle=styles[e.method].dashes, lw=1.7,
                      marker=styles[e.method].marker, ms=5, mec="white", mew=0.6) for e in errors]
    fig.legend(handles, [e.label() for e in errors], loc="lower center", bbox_to_anchor=(0.5, 0.0), ncols=2,
               fontsize=8, frameon=False, handlelength=3.2, borderaxespad=0.2)
    fig.suptitle(f"Cumulative pose errors on {scene}: medians as the tables print them (dot = median)",
                 fontsize=10)
    return fig


def plot_cumulative_errors(store, scene: str, out: Path | str, methods: Sequence[str] | None = None,
                           suites: Sequence[str] | None = None, styles: dict[str, Style] | None = None) -> Path:
    """Cumulative translation and rotation error curves of every method (or ``methods``) on ``scene``,
    from the latest run per (method, seed)."""
    runs = store.latest_runs(scene=scene, method=list(methods) if methods else None,
                             suite=list(suites) if suites else None)
    if runs.empty:
        raise ScrbenchError(f"{store.path}: no done runs on scene {scene!r}"
                            + (f" for {', '.join(methods)}" if methods else ""))
    errors = scene_errors(runs, store.queries, methods)
    if not errors:
        raise ScrbenchError(f"{store.path}: no stored queries on scene {scene!r}")
    return save_figure(cumulative_figure(scene, errors, styles), out)


# -- trajectories -----------------------------------------------------------------------------------------


def plane_axes(points: np.ndarray) -> np.ndarray:
    """Two orthonormal axes of largest spread (PCA); a degenerate set gets x/y."""
    centred = points - points.mean(axis=0)
    if len(points) < 2 or not np.any(centred):
        return np.eye(3)[:2]
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    return vt[:2] if vt.shape[0] >= 2 else np.eye(3)[:2]


def error_span(t_cm: np.ndarray) -> tuple[float, float] | None:
    """The span (cm) of the trajectories' log colour scale over ``t_cm``'s finite values (at least a
    factor of ten wide: one error alone still gets a scale); share one across the runs of a scene so
    a colour means the same error on each of its trajectories."""
    finite = np.asarray(t_cm, float)
    finite = np.clip(finite[np.isfinite(finite)], 1e-2, None)
    if finite.size == 0:
        return None
    lo, hi = float(finite.min()), float(finite.max())
    return lo, hi if hi > lo * 1.01 else lo * 10


def error_norm(t_cm: np.ndarray) -> LogNorm | None:
    """The colour scale of translation errors (cm, log) over ``error_span``."""
    span = error_span(t_cm)
    return None if span is None else LogNorm(vmin=span[0], vmax=span[1])


class TrajectoryPainter:
    """Draws trajectories on one reused figure: axes, colour bar and ticks are built once (most of a
    small figure's cost), and each ``figure`` call only swaps the data. Save (or copy) the figure
    before the next call. One painter per colour scale (``norm``), e.g. one per scene."""

    def __init__(self, norm: LogNorm | None = None):
        self.norm = norm
        self.fig = Figure(figsize=(6.4, 5.0))
        # fixed placement: a layout engine would cost more than the drawing
        self.ax = ax = self.fig.add_axes((0.11, 0.1, 0.7, 0.8))
        self.cax = self.fig.add_axes((0.84, 0.1, 0.03, 0.8))
        (self.path,) = ax.plot([], [], color="0.78", lw=1, zorder=1)
        (self.start,) = ax.plot([], [], marker="^", color="0.3", ms=8, linestyle="none", zorder=4, label="first query")
        cmap = mpl.colormaps[TRAJECTORY_CMAP].resampled(TRAJECTORY_LEVELS)
        self.points = ax.scatter(np.zeros(0), np.zeros(0), c=np.zeros(0), cmap=cmap,
                                 norm=norm or LogNorm(1, 10), s=26, zorder=2, edgecolors="0.3", linewidths=0.3)
        self.failed = ax.scatter(np.zeros(0), np.zeros(0), marker="x", color="black", s=36, zorder=3)
        self.bar: Colorbar | None = None
        if norm is not None:
            self._colour_bar()
        ax.set_xlabel("first main axis of the query positions (m)")
        ax.set_ylabel("second main axis (m)")
        ax.grid(True, alpha=0.2)

    def _colour_bar(self) -> None:
        bar = self.bar = self.fig.colorbar(self.points, cax=self.cax, label="translation error (cm, log scale)")
        _plain_log_ticks(bar.ax.yaxis)
        if bar.solids is not None:
            bar.solids.set_rasterized(False)  # vector, as the rest of the figure

    def figure(self, gt_xyz: np.ndarray, t_cm: np.ndarray, title: str) -> Figure:
        """Query positions (N, 3) coloured by translation error (cm); failures (inf) as crosses."""
        gt_xyz = np.asarray(gt_xyz, float).reshape(-1, 3)
        t_cm = np.asarray(t_cm, float)
        xy = (gt_xyz - gt_xyz.mean(axis=0)) @ plane_axes(gt_xyz).T if len(gt_xyz) else np.zeros((0, 2))
        ok = np.isfinite(t_cm)
        ax = self.ax
        self.path.set_data(xy[:, 0], xy[:, 1])
        self.start.set_data(xy[:1, 0], xy[:1, 1])
        if self.norm is None:  # a one-off picture: the scale of its own errors
            norm = error_norm(t_cm)
            if norm is not None:
                self.points.set_norm(norm)
                if self.bar is None:
                    self._colour_bar()
                else:  # a new norm resets the bar's ticks
                    _plain_log_ticks(self.bar.ax.yaxis)
                self.cax.set_axis_on()
            else:
                self.cax.set_axis_off()
        vmin = self.points.norm.vmin
        self.points.set_offsets(xy[ok] if ok.any() else np.zeros((0, 2)))
        self.points.set_array(np.clip(t_cm[ok], vmin, None))
        self.failed.set_offsets(xy[~ok] if (~ok).any() else np.zeros((0, 2)))
        self.failed.set_label(f"failed ({int((~ok).sum())})")
        handles = [self.start] + ([self.failed] if (~ok).any() else [])
        ax.legend(handles=handles, loc="upper right", fontsize=8)
        ax.ignore_existing_data_limits = True  # the previous picture's limits go
        if len(xy):
            ax.update_datalim(np.vstack([xy, xy.min(axis=0) - 0.05, xy.max(axis=0) + 0.05]))
        ax.autoscale_view()
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(title, fontsize=9)
        return self.fig


def trajectory_figure(gt_xyz: np.ndarray, t_cm: np.ndarray, title: str, norm: LogNorm | None = None) -> Figure:
    """One trajectory picture on a figure of its own (``TrajectoryPainter`` to draw many)."""
    return TrajectoryPainter(norm).figure(gt_xyz, t_cm, title)


def run_title(run: pd.Series, t_cm: np.ndarray) -> str:
    ok = np.isfinite(t_cm)
    median = format_value(float(run["median_t_cm"]), "median_t_cm") if "median_t_cm" in run else "-"
    return (f"{run['method']} on {run['scene']}, seed {int(run['seed'])} (run {int(run['run_id'])}): "
            f"median {median} cm, {100 * ok.mean() if ok.size else 0:.0f}% localized")


def plot_trajectory(store, run_id: int, out: Path | str, norm: LogNorm | None = None,
                    painter: TrajectoryPainter | None = None) -> Path:
    """A run's query positions, coloured by translation error (log scale); failures as crosses."""
    run = store.run(run_id)
    q = store.queries(int(run_id))
    if q.empty:
        raise ScrbenchError(f"{store.path}: run {run_id} has no stored queries")
    gt = np.stack([T[:3, 3] for T in q["gt_c2w"]])
    t_cm = q["t_err_m"].to_numpy(float) * 100.0
    painter = painter or TrajectoryPainter(norm)
    return save_figure(painter.figure(gt, t_cm, run_title(run, t_cm)), out)


def trajectory_filename(method: str, scene: str, seed: int, suffix: str = ".png") -> str:
    """One file per (method, scene, seed): the latest run of each, so seeds never overwrite each other
    (``trajectory_<method>@<scene>_seed<N>.png``: ``scrbench.names.file_name``, so no two collide)."""
    return file_name(method, scene, prefix="trajectory_", suffix=f"_seed{int(seed)}{suffix}")


def cumulative_filename(scene: str, suffix: str = ".png") -> str:
    """``cumulative_<scene>.png``, one per scene (``scrbench.names.file_name``)."""
    return file_name(scene, prefix="cumulative_", suffix=suffix)


def write_scene_plots(store, out_dir: Path | str, suites: Sequence[str] | None = None,
                      scenes: Sequence[str] | None = None) -> list[Path]:
    """``cumulative_<scene>.png`` per scene and a trajectory per latest run (``trajectory_filename``);
    returns the paths written."""
    out = Path(out_dir)
    runs = store.latest_runs(scored=True, suite=list(suites) if suites else None)
    if scenes:
        runs = runs[runs["scene"].isin(list(scenes))]
    styles = method_styles(sorted(runs["method"].unique()))
    written = []
    for scene in sorted(runs["scene"].unique()):
        latest = runs[runs["scene"] == scene]
        errors = scene_errors(latest, store.queries)
        cumulative = cumulative_figure(scene, errors, styles)
        written.append(save_figure(cumulative, out / cumulative_filename(scene)))
        painter = TrajectoryPainter(error_norm(np.concatenate([np.concatenate(e.t_cm) for e in errors])))
        for row in latest.sort_values(["method", "seed"]).itertuples(index=False):
            path = out / trajectory_filename(row.method, scene, row.seed)
            written.append(plot_trajectory(store, int(row.run_id), path, painter=painter))
    return written


# -- benchmark figures --------------------------------------------------------------------------------------


def bench_figure(rows: Sequence[tuple[str, str, float, float | None, bool | None]], title: str = "") -> Figure:
    """``perf.targets`` rows (figure, op, target, value, met) as horizontal bars: each figure as a share
    of its limit (units differ, so the limit is the common scale, the dashed line at 100 %), the axis
    starting at zero; green when met, red when missed, an empty row when not measured. The label
    gives the figure's own value and limit ("higher is better" for ``>=`` limits)."""
    rows = list(rows)
    if not rows:
        raise ScrbenchError("no benchmark targets to draw")
    height = 0.42 * len(rows) + 1.1
    fig = Figure(figsize=(8.0, height))
    ax = fig.add_axes((0.03, 0.55 / height, 0.94, 1 - 1.0 / height))
    shares = []
    for i, (key, op, target, value, met) in enumerate(rows):
        colour = "#bbbbbb" if met is None else ("#2ca02c" if met else "#d62728")
        share = 0.0 if value is None or not np.isfinite(value) or target == 0 else 100.0 * float(value) / target
        shares.append(share)
        ax.barh([i], [share], color=colour, height=0.62)
        state = "not measured" if met is None else ("met" if met else "MISSED")
        better = "higher is better" if op == ">=" else "lower is better"
        value_text = "-" if value is None else f"{value:.3g}"
        ax.text(1.0, i, f" {key}: {value_text} (limit {op} {target:.3g}, {better}): {state}", va="center",
                ha="left", fontsize=8)
    ax.axvline(100.0, color="black", ls="--", lw=1.2)
    ax.set_xlim(0, max([100.0, *shares]) * 1.15)
    ax.set_ylim(len(rows) - 0.5, -0.5)
    ax.set_yticks([])
    ax.set_xlabel("figure as a share of its limit (%)", fontsize=8)
    ax.tick_params(axis="x", labelsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return fig
