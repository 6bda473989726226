"""history: every done run of a figure over time with its code and CI; the command, the plot, the report page."""

from __future__ import annotations

import json

import pytest
from helpers.store import make_results, make_run

from scrbench.benchmark.cli import main
from scrbench.benchmark.results.history import history_figure, history_points, history_table
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.bootstrap import summarize_with_ci
from scrbench.errors import ScrbenchError

COMMIT_A, COMMIT_B = "a" * 40, "b" * 40
T0 = 1_700_000_000.0


def _record(store, *, method="ace", scene="room", seed=0, noise=0.05, when=T0, harness=None, status="done",
            suite="demo"):
    res = make_results(n=40, seed=seed + int(when) % 97, t_noise_m=noise, n_failed=1)
    summary = summarize_with_ci(*res.errors(), res.seconds, n_resamples=1000)
    extra = {"harness": harness} if harness is not None else {}
    run = make_run(method=method, scene=scene, seed=seed, suite=suite, started_at=when - 5, finished_at=when,
                   extra=extra, status=status, config_hash=f"h{int(when)}")
    return store.record(run, res if status == "done" else None, summary if status == "done" else None)


@pytest.fixture
def store_path(tmp_path):
    path = tmp_path / "db.sqlite"
    with ResultStore(path) as db:
        _record(db, when=T0, harness=None)  # recorded before the commit was kept
        for seed in (0, 1):
            _record(db, seed=seed, when=T0 + 100 + seed,
                    harness={"version": "0.1.0", "commit": COMMIT_A, "dirty": False})
            _record(db, seed=seed, when=T0 + 200 + seed, noise=0.2,
                    harness={"version": "0.1.0", "commit": COMMIT_B, "dirty": True})
        _record(db, method="egfs", when=T0 + 150, harness={"version": "0.1.0", "commit": COMMIT_A, "dirty": False})
        _record(db, method="egfs", scene="street", when=T0 + 160, status="failed",
                harness={"version": "0.1.0", "commit": COMMIT_A, "dirty": False})
    return path


def test_table_lists_every_done_run_oldest_first_with_code_and_ci(store_path):
    with ResultStore(store_path) as db:
        table = history_table(db, methods=["ace"])
        runs = db.runs(status="done", method="ace")
    assert list(table["finished_at"]) == sorted(table["finished_at"])
    assert len(table) == 5  # every run, not only the latest per (method, scene, seed)
    assert list(table["code"]) == ["0.1.0", "aaaaaaaa", "aaaaaaaa", "bbbbbbbb+", "bbbbbbbb+"]
    stored = runs.set_index("run_id")
    for r in table.itertuples(index=False):
        assert r.value == stored.loc[r.run_id, "median_t_cm"]
        assert (r.ci_low, r.ci_high) == (stored.loc[r.run_id, "median_t_cm_ci_low"],
                                         stored.loc[r.run_id, "median_t_cm_ci_high"])
        assert r.ci_low <= r.value <= r.ci_high
    points = history_points(table)
    assert list(points["code"]) == ["0.1.0", "aaaaaaaa", "bbbbbbbb+"]
    assert list(points["n_runs"]) == [1, 2, 2] and points["seeds"].iloc[1] == "0,1"
    b = table[table["code"] == "bbbbbbbb+"]["value"].mean()
    assert points["value"].iloc[2] == pytest.approx(b)
    assert points["value"].iloc[2] > points["value"].iloc[1]  # the noisier commit reads worse


def test_filters_and_unknown_figure(store_path):
    with ResultStore(store_path) as db:
        assert set(history_table(db, scenes=["room"], methods=["egfs"])["method"]) == {"egfs"}
        assert history_table(db, suite="nope").empty
        assert set(history_table(db, "median_r_deg")["method"]) == {"ace", "egfs"}  # the failed run is left out
        with pytest.raises(ScrbenchError, match=r"no run selected stores the figure 'speed'.*median_t_cm"):
            history_table(db, "speed")


def test_command_prints_json_and_markdown_and_plots(store_path, tmp_path, capsys):
    out = tmp_path / "plots" / "history.png"
    assert main(["history", "--store", str(store_path), "--method", "ace", "--json", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["figure"] == "median_t_cm" and len(doc["runs"]) == 5 and len(doc["points"]) == 3
    assert {"run_id", "commit", "dirty", "version", "value", "ci_low", "ci_high"} <= set(doc["runs"][0])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "history:" in captured.err
    assert main(["history", "--store", str(store_path), "--figure", "median_r_deg"]) == 0
    text = capsys.readouterr().out
    assert "| finished | code |" in text and "bbbbbbbb+" in text and "egfs" in text
    assert main(["history", "--store", str(store_path), "--figure", "nope"]) == 2
    assert "no run selected stores the figure 'nope'" in capsys.readouterr().err
    assert main(["history", "--store", str(tmp_path / "missing.sqlite")]) == 2


def test_figure_draws_a_line_per_method_and_scene_and_ci_bars(store_path):
    with ResultStore(store_path) as db:
        table = history_table(db)
    fig = history_figure(table, "median_t_cm")
    ax = fig.axes[0]
    assert sorted(line.get_label() for line in ax.get_lines() if not line.get_label().startswith("_")) == \
        ["ace @ room", "egfs @ room"]
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert any(label.startswith("bbbbbbbb+") for label in labels) and any(label.startswith("0.1.0") for label in labels)
    assert len(ax.collections) >= 2  # the error bars of both lines
    empty = history_figure(table.iloc[0:0], "median_t_cm")
    assert "no runs" in empty.axes[0].texts[0].get_text()


def test_report_has_a_history_page_linked_from_the_overview(store_path, tmp_path):
    from scrbench.benchmark.presentation.report import write_html_report

    index = write_html_report(store_path, tmp_path / "site")
    assert 'href="history.html"' in index.read_text()
    page = (tmp_path / "site" / "history.html").read_text()
    assert "<h2" in page and "room" in page and "bbbbbbbb+" in page
    svg = [p for p in (tmp_path / "site" / "figures").iterdir() if p.name.startswith("history-room")]
    assert len(svg) == 1 and svg[0].suffix == ".svg" and f'src="figures/{svg[0].name}"' in page
