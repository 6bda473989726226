"""Where a run's regime and budget are shown: the tables (mark, footnote, budget notes), the LaTeX,
``scrbench compare`` (each side's regime and budget, pairs not in the paper's ratio flagged) and the
report's run page."""

from __future__ import annotations

import json

from helpers.store import make_results, make_run

from scrbench.benchmark.presentation.tables.build import build_table, to_wide
from scrbench.benchmark.presentation.tables.latex import to_latex
from scrbench.benchmark.results.compare import compare_in_store
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.metrics import summarize
from scrbench.methods.regime import RegimeFigures, TrainingBudget, regime_record

OUT = regime_record(RegimeFigures(clamp_share_mid=0.2, mapping_median_px=80.0, mapping_median_cells=10.0,
                                  mapping_inlier_share=0.05))
IN = regime_record(RegimeFigures(clamp_share_mid=0.8, mapping_median_px=4.0, mapping_median_cells=0.5,
                                 mapping_inlier_share=0.6))


def _budget(schedule: str, epochs: int) -> dict:
    steps = epochs * 29
    return TrainingBudget(schedule, epochs, steps, 1, steps * 2048 / 60, 1.0, 2048, 60_000).as_dict()


def _store(path, regimes, budgets, *, suite="demo", seed=0):
    with ResultStore(path) as store:
        ids = []
        for method in ("ace", "egfs"):
            for i, scene in enumerate(("synthetic_outdoor", "synthetic_indoor")):
                extra = {"budget": budgets[method]}
                if regimes.get(method) is not None:
                    extra["regime"] = regimes[method]
                res = make_results(n=30, seed=i + 7 * (method == "egfs"), t_noise_m=0.05, n_failed=1)
                ids.append(store.record(make_run(method=method, scene=scene, suite=suite, seed=seed, extra=extra,
                                                 profile="quick"), res, summarize(*res.errors(), res.seconds)))
    return ids


def test_tables_mark_out_of_regime_rows_and_state_budgets(tmp_path):
    _store(tmp_path / "s.sqlite", {"ace": OUT, "egfs": IN}, {"ace": _budget("ace", 40), "egfs": _budget("egfs", 20)})
    with ResultStore(tmp_path / "s.sqlite") as store:
        df = build_table("cambridge", store)
    wide = to_wide(df, "cambridge")
    measured = {m: info for (g, m), info in wide.rows.items()}
    assert measured["ACE"].out_of_regime and not measured["EGFS"].out_of_regime
    assert "clamp_mid" in measured["ACE"].regime and measured["EGFS"].regime == "in regime"
    seeds = {m: wide.cells.loc[(g, m), ("", "Seeds")] for (g, m) in wide.rows}
    assert seeds == {"ACE": "1 †", "EGFS": "1"}
    assert any("20 : 40 (0.50), not the paper's 20 : 16" in n for n in wide.budget_notes)
    assert "ACE-schedule rows: 40 epochs, 1160 steps per head" in wide.budget_notes
    latex = to_latex(wide)
    (ace_line,) = [line for line in latex.splitlines() if "& ACE\\textsuperscript" in line]
    assert ace_line.count("\\textsuperscript{\\dag}") == 1 and "$\\dagger$" in ace_line  # name and Seeds
    assert not any("EGFS\\textsuperscript{\\dag}" in line for line in latex.splitlines())
    assert "out of the method's regime" in latex and "Budgets: " in latex
    with ResultStore(tmp_path / "s.sqlite") as store:  # the room alone feeds Table 2: its one run counts
        indoor = to_wide(build_table("indoor6", store), "indoor6")
    assert {m: i.regime for (_, m), i in indoor.rows.items()}["ACE"] == \
        "out of regime in 1/1 runs (clamp_mid, mapping_median, mapping_inliers)"
    measured_long = df[df["source"] == "measured"]
    # Table 1 shows the street alone (the room goes to Table 2): the one run of its cells counts
    assert set(measured_long.loc[measured_long["method"] == "ACE", "regime"]) == {
        "out of regime in 1/1 runs (clamp_mid, mapping_median, mapping_inliers)"}


def test_a_table_of_runs_without_a_regime_marks_nothing_and_says_unknown(tmp_path):
    _store(tmp_path / "s.sqlite", {}, {"ace": _budget("ace", 16), "egfs": _budget("egfs", 20)})
    with ResultStore(tmp_path / "s.sqlite") as store:
        wide = to_wide(build_table("cambridge", store), "cambridge")
    assert not any(info.out_of_regime for info in wide.rows.values())
    assert all(info.regime == "regime unknown in 1/1 runs" for info in wide.rows.values())  # the street
    assert not any("not the paper's" in n for n in wide.budget_notes)  # 20 : 16 is the paper's ratio
    assert "\\dag" not in to_latex(wide)


def test_compare_shows_regimes_and_flags_budgets(tmp_path, capsys):
    db = tmp_path / "c.sqlite"
    _store(db, {"ace": IN, "egfs": IN}, {"ace": _budget("ace", 20), "egfs": _budget("egfs", 20)}, suite="old")
    _store(db, {"ace": OUT}, {"ace": _budget("ace", 40), "egfs": _budget("egfs", 20)}, suite="new")
    result = compare_in_store(db, "old", "new", n_resamples=1000)
    by_key = {(r["method"], r["scene"]): r for r in result.regimes}
    ace = by_key[("ace", "synthetic_outdoor")]
    assert ace["base_regime_ok"] is True and ace["new_regime_ok"] is False
    assert "budgets differ" in ace["budget_flag"]
    assert by_key[("egfs", "synthetic_outdoor")]["new_regime"] == "regime unknown in 1/1 runs"
    assert by_key[("egfs", "synthetic_outdoor")]["budget_flag"] is None
    text = result.to_markdown()
    assert "## Regime and budget" in text and "budgets not comparable" in text
    assert json.loads(result.to_json())["regimes"][0]["method"] == "ace"


def test_compare_of_an_ace_and_an_egfs_run_checks_the_papers_ratio(tmp_path):
    db = tmp_path / "r.sqlite"
    ids = _store(db, {"ace": IN, "egfs": IN}, {"ace": _budget("ace", 20), "egfs": _budget("egfs", 20)})
    result = compare_in_store(db, str(ids[0]), str(ids[2]), n_resamples=1000)  # ace vs egfs, one scene
    (pair,) = result.regimes
    assert "EGFS : ACE epochs 20 : 20 (1.00), not the paper's 20 : 16 (1.25)" in pair["budget_flag"]


def test_the_report_shows_the_regime_on_run_and_table_pages(tmp_path):
    from scrbench.benchmark.presentation.report import write_html_report

    ids = _store(tmp_path / "s.sqlite", {"ace": OUT, "egfs": IN},
                 {"ace": _budget("ace", 40), "egfs": _budget("egfs", 20)})
    write_html_report(tmp_path / "s.sqlite", tmp_path / "site")
    page = (tmp_path / "site" / f"run-{ids[0]}.html").read_text()
    section = page[page.index('id="h-regime"'):]
    section = section[:section.index("</section>")]
    assert "<strong>out (clamp_mid, mapping_median, mapping_inliers)</strong>" in section
    assert "clamp_share_mid &gt; 0.5" in section and "failed" in section
    assert "ace 40 ep, 1160 steps/head x1" in section
    in_regime = (tmp_path / "site" / f"run-{ids[2]}.html").read_text()
    assert "<strong>ok</strong>" in in_regime
    tables = [p.read_text() for p in (tmp_path / "site").glob("table-*.html")]
    cambridge = next(t for t in tables if "Table: cambridge" in t)
    assert "ACE †" in cambridge and "out of the method&#39;s regime" in cambridge
    assert "not the paper&#39;s 20 : 16" in cambridge
