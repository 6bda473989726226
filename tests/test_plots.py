"""Plots: files are written and decodable; 16 methods are told apart; the curves and legends of
several seeds agree with the tables; one trajectory file per seed; bench bars start at zero; edge
cases (all failed, one query) do not crash."""

from __future__ import annotations

import re

import numpy as np
import pytest
from helpers.store import make_results, make_run
from matplotlib.colors import to_rgba
from matplotlib.image import imread

from scrbench.benchmark.presentation import plots
from scrbench.benchmark.presentation.plots import (
    average_curve,
    bench_figure,
    cumulative_figure,
    method_styles,
    plot_cumulative_errors,
    plot_trajectory,
    scene_errors,
    write_scene_plots,
)
from scrbench.benchmark.presentation.tables import build_table
from scrbench.benchmark.presentation.tables.reference import format_value
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.metrics import summarize, upper_median
from scrbench.errors import ScrbenchError

SCENE = "synthetic_outdoor"


def _png_ok(path, min_w=400):
    img = imread(path)
    assert img.ndim == 3 and img.shape[1] >= min_w
    assert img[..., :3].std() > 0.05  # not a blank canvas
    return img


@pytest.fixture
def store(tmp_path):
    """Two methods x two seeds; the seeds of a method differ in accuracy (noise x1 and x3) so pooling
    their queries gives another median than averaging their medians."""
    with ResultStore(tmp_path / "s.sqlite") as st:
        for i, (method, noise) in enumerate((("ace", 0.2), ("egfs", 0.05))):
            for seed in (0, 1):
                res = make_results(n=81, seed=10 * i + seed, t_noise_m=noise * (1 + 2 * seed), n_failed=5)
                st.record(make_run(method=method, scene=SCENE, seed=seed), res, summarize(*res.errors()))
        yield st


def test_sixteen_methods_get_distinct_colour_and_line_style_pairs():
    methods = [f"method-{i}" for i in range(16)]
    styles = method_styles(methods)
    pairs = {(to_rgba(s.color), s.dash_name) for s in styles.values()}
    assert len(pairs) == 16
    assert len({s.marker for s in styles.values()}) > 8
    assert method_styles(methods) == styles  # the same list gives the same styles (one look per report)
    # and the drawn lines carry them: every legend handle differs in (colour, dashes)
    rng = np.random.default_rng(0)
    errors = []
    for m in methods:
        e = plots.MethodErrors(m, [0], [rng.lognormal(1, 1, 30)], [rng.lognormal(0, 1, 30)], [3.0], [1.0], [100.0])
        errors.append(e)
    fig = cumulative_figure("s", errors, styles)
    legend = fig.legends[0]
    drawn = {(to_rgba(h.get_color()), h.get_linestyle()) for h in legend.legend_handles}
    assert len(drawn) == 16
    assert [t.get_text().split(":")[0] for t in legend.get_texts()] == methods


def test_average_curve_is_the_mean_of_seed_quantiles_and_crosses_50_at_the_mean_median():
    a = np.array([1.0, 2.0, 3.0, 4.0, np.inf])
    b = np.array([10.0, 20.0, 30.0, 40.0, np.inf, np.inf])
    xs, ys = average_curve([a])
    # one seed: its own empirical CDF, as a staircase, stopping at the localized share (80 %)
    assert sorted(set(xs)) == [1.0, 2.0, 3.0, 4.0] and ys[-1] == pytest.approx(80.0)
    assert [ys[xs == x].max() for x in (1.0, 2.0, 3.0, 4.0)] == pytest.approx([20.0, 40.0, 60.0, 80.0])
    xs, ys = average_curve([a, b])
    assert np.all(np.diff(xs) >= 0) and np.all(np.diff(ys) >= 0)  # a curve that only rises
    # where it first exceeds 50 %: the mean of the two upper medians (3 and 40), what the tables print
    assert xs[np.flatnonzero(ys > 50.0)[0]] == pytest.approx(np.mean([upper_median(a), upper_median(b)]))
    assert ys[-1] == pytest.approx(100 * 4 / 6)  # it ends where one of the seeds runs out of localized queries
    assert average_curve([np.full(3, np.inf)])[0].size == 0


def test_legend_median_equals_the_table_value_for_two_seeds(store, tmp_path):
    runs = store.latest_runs(scene=SCENE)
    errors = scene_errors(runs, store.queries)
    table = build_table("cambridge", store, include_reference=False)
    for errs in errors:
        cell = table[(table["run_method"] == errs.method) & (table["scenes"] == SCENE)]
        t_value = float(cell.loc[cell["metric"] == "median_t_cm", "value"].iloc[0])
        r_value = float(cell.loc[cell["metric"] == "median_r_deg", "value"].iloc[0])
        label = errs.label()
        shown = re.match(rf"{errs.method}: (\S+) ± \S+ cm / (\S+) ± \S+° ", label)
        assert shown, label
        assert shown.group(1) == format_value(t_value, "median_t_cm")
        assert shown.group(2) == format_value(r_value, "median_r_deg")
        # the average curve crosses 50 % exactly at the table's (unrounded) median ...
        xs, ys = average_curve(errs.t_cm)
        assert xs[np.flatnonzero(ys > 50.0)[0]] == pytest.approx(t_value)
        # ... which pooling the two seeds' queries would not give (the fixture makes sure they differ)
        pooled = 100 * upper_median(np.concatenate(errs.t_cm) / 100)
        assert format_value(pooled, "median_t_cm") != format_value(t_value, "median_t_cm")
    fig = cumulative_figure(SCENE, errors)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == [e.label() for e in errors]


def test_cumulative_errors(store, tmp_path):
    out = plot_cumulative_errors(store, SCENE, tmp_path / "p" / "cum.png")
    _png_ok(out, min_w=1000)
    only = plot_cumulative_errors(store, SCENE, tmp_path / "one.png", methods=["egfs"])
    _png_ok(only)
    svg = plot_cumulative_errors(store, SCENE, tmp_path / "cum.svg")
    text = svg.read_text()
    assert text.lstrip().startswith("<?xml") and "<svg" in text and "<image" not in text  # vector, nothing rasterized
    assert svg.stat().st_size < 200_000
    with pytest.raises(ScrbenchError, match="no done runs on scene 'nowhere'"):
        plot_cumulative_errors(store, "nowhere", tmp_path / "x.png")
    with pytest.raises(ScrbenchError, match=r"\.svg or \.png"):
        plot_cumulative_errors(store, SCENE, tmp_path / "x.gif")


def test_trajectory(store, tmp_path):
    run_id = int(store.runs()["run_id"].iloc[0])
    _png_ok(plot_trajectory(store, run_id, tmp_path / "traj.png"))
    with pytest.raises(ScrbenchError, match="no run with id 999"):
        plot_trajectory(store, 999, tmp_path / "x.png")


def test_a_reused_trajectory_painter_draws_each_run_alone(store, tmp_path):
    norm = plots.error_norm(np.array([1.0, 100.0]))
    painter = plots.TrajectoryPainter(norm)
    a = store.queries(1)
    gt = np.stack([T[:3, 3] for T in a["gt_c2w"]])
    t = a["t_err_m"].to_numpy() * 100
    painter.figure(gt, t, "first")
    fig = painter.figure(gt[:10], np.full(10, np.inf), "second")
    assert len(painter.points.get_offsets()) == 0 and len(painter.failed.get_offsets()) == 10
    assert fig.axes[0].get_title() == "second"
    assert len(fig.axes) == 2  # no colour bar piled up


def test_degenerate_runs(tmp_path):
    with ResultStore(tmp_path / "d.sqlite") as st:
        all_failed = make_results(n=5, n_failed=5)
        a = st.record(make_run(method="broken", scene="s"), all_failed, summarize(*all_failed.errors()))
        one = make_results(n=1, n_failed=0)
        b = st.record(make_run(method="single", scene="s"), one, summarize(*one.errors()))
        for run_id in (a, b):
            _png_ok(plot_trajectory(st, run_id, tmp_path / f"t{run_id}.png"))
        _png_ok(plot_cumulative_errors(st, "s", tmp_path / "c.png"))


def test_write_scene_plots_one_trajectory_per_seed(store, tmp_path):
    store.record(make_run(method="bench", scene="cpu", suite="bench"), None, {"score_1m_s": 0.2})  # no queries
    with pytest.raises(ScrbenchError, match="no stored queries on scene 'cpu'"):
        plot_cumulative_errors(store, "cpu", tmp_path / "x.png")
    written = write_scene_plots(store, tmp_path / "plots")
    names = sorted(p.name for p in written)
    assert names == [
        "cumulative_synthetic_outdoor.png",
        "trajectory_ace@synthetic_outdoor_seed0.png", "trajectory_ace@synthetic_outdoor_seed1.png",
        "trajectory_egfs@synthetic_outdoor_seed0.png", "trajectory_egfs@synthetic_outdoor_seed1.png"]
    for p in written:
        assert p.is_file() and np.asarray(imread(p)).size > 0
    seed0, seed1 = (tmp_path / "plots" / f"trajectory_ace@synthetic_outdoor_seed{s}.png" for s in (0, 1))
    assert seed0.read_bytes() != seed1.read_bytes()


def test_bench_bars_start_at_zero():
    rows = [("a_ratio", ">=", 0.9, 0.95, True), ("b_s", "<", 0.5, 0.7, False), ("c_ratio", ">=", 2.0, None, None)]
    fig = bench_figure(rows, "bench")
    (ax,) = fig.axes
    lo, hi = ax.get_xlim()
    bars = ax.patches
    assert lo == 0 and hi >= 140.0 and len(bars) == 3
    assert all(b.get_x() == 0 for b in bars)
    assert [round(b.get_width(), 6) for b in bars] == [round(100 * 0.95 / 0.9, 6), 140.0, 0.0]
    texts = [t.get_text() for t in ax.texts]
    assert "MISSED" in texts[1] and "not measured" in texts[2] and "0.95" in texts[0]
    with pytest.raises(ScrbenchError):
        bench_figure([])
