"""Tables: the reference-only regeneration reproduces results/reference exactly (values and marks, in
CSV and LaTeX); measured runs land in the right rows and columns; the LaTeX compiles."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from helpers.store import make_results, make_run

from scrbench.benchmark.presentation.tables import (
    TABLE_ROWS,
    TABLES,
    build_table,
    compute_marks,
    load_reference,
    register_table_row,
    to_wide,
    write_tables,
)
from scrbench.benchmark.presentation.tables.latex import PACKAGES, PREAMBLE, to_latex
from scrbench.benchmark.presentation.tables.reference import REFERENCE_COLUMNS, format_value, round_printed
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.bootstrap import summarize_with_ci
from scrbench.errors import DataError


@pytest.fixture(scope="module")
def reference_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("tables")
    written = write_tables(out)
    assert sorted(p.name for p in written) == sorted(
        f"{t}{suffix}" for t in TABLES for suffix in (".csv", "_wide.csv", ".tex"))
    return out


@pytest.mark.parametrize("table", list(TABLES))
def test_reference_only_csv_is_identical(reference_out, table):
    ref = load_reference(table)
    out = pd.read_csv(reference_out / f"{table}.csv", dtype=str, keep_default_na=False)
    assert set(out["source"]) == {"reported"}
    # marks are recomputed from the numbers by the ranking rule, values re-printed from floats
    pd.testing.assert_frame_equal(out[REFERENCE_COLUMNS], ref)


def _latex_cells(tex: str) -> list[tuple[str, str, list[str]]]:
    """(group, method, cells) per body row of a table written by to_latex."""
    body = tex.split("\\midrule", 1)[1].split("\\bottomrule")[0]
    rows, group = [], ""
    for line in body.splitlines():
        line = line.strip()
        if not line.endswith("\\\\") or line.startswith("\\midrule"):
            continue
        parts = [p.strip() for p in re.split(r"(?<!\\)&", line[:-2])]
        m = re.match(r"\\multirow\[c\]\{\d+\}\{\*\}\{(.*)\}$", parts[0])
        if m:
            group = m.group(1)
        elif parts[0]:  # a one-row group is written without \multirow
            group = parts[0]
        rows.append((group, parts[1], parts[2:]))
    return rows


def _mark_of(cell: str) -> str:
    if cell.startswith("\\textbf{"):
        return "best"
    if cell.startswith("\\underline{"):
        return "second"
    assert "\\textbf" not in cell and "\\underline" not in cell, cell
    return ""


def _unescape(text: str) -> str:
    return text.replace("$\\sim$", "~").replace("\\%", "%").replace("\\_", "_")


@pytest.mark.parametrize("table", list(TABLES))
def test_reference_only_latex_marks_match_the_paper(reference_out, table):
    spec = TABLES[table]
    ref = load_reference(table)
    wide = to_wide(build_table(table), table)
    tex = (reference_out / f"{table}.tex").read_text()
    rows = _latex_cells(tex)
    assert len(rows) == len(wide.cells)
    n_size = 2 if spec.show_size_time else 0
    data_cols = list(wide.cells.columns)[n_size:]
    blocks = {b.title: b.key for b in spec.blocks}
    seen_marks, seen_values = {}, {}
    for group, label, cells in rows:
        label = _unescape(label)
        for (title, column), cell in zip(data_cols, cells[n_size:], strict=True):
            if spec.scenes_as_rows:  # rows are (dataset block, scene), columns the methods
                key = (blocks[group], column, label)
            else:
                key = (blocks[title] if spec.group_is_block else group, label, column)
            seen_marks[key] = _mark_of(cell)
            seen_values[key] = re.sub(r"\\(textbf|underline)\{(.*)\}", r"\2", cell)
    expected_marks, expected_values = {}, {}
    for (group, method, scene), grp in ref.groupby(["group", "method", "scene"], sort=False):
        assert grp["mark"].nunique() == 1  # both numbers of a t/r cell carry one mark
        expected_marks[(group, method, scene)] = grp["mark"].iloc[0]
        expected_values[(group, method, scene)] = "/".join(grp["value"])
    assert seen_marks == expected_marks
    assert seen_values == expected_values
    assert sum(m != "" for m in expected_marks.values()) > 0


def test_reference_size_and_time_columns(reference_out):
    wide = pd.read_csv(reference_out / "cambridge_wide.csv", header=[0, 1], index_col=[0, 1])
    row = wide.loc[("SCR", "EGFS (dual)")]
    assert row[("Unnamed: 2_level_0", "Size")] == "9MB"
    assert row[("Unnamed: 3_level_0", "Mapping Time")] == "21 min"
    tex = (reference_out / "cambridge.tex").read_text()
    assert "$\\sim$800MB" in tex and "\\toprule" in tex and "\\bottomrule" in tex
    # shrunk only where wider than the text (adjustbox max width), never scaled to it
    assert "\\begin{adjustbox}{max width=\\textwidth}" in tex and "\\resizebox" not in tex
    assert "\\cline" not in tex and tex.count("\\midrule") == 3  # header rule + 2 between 3 groups


def test_paper_averages_follow_the_rule():
    """The paper's Average is the mean of its per-scene numbers, rounded as printed (one exception,
    where the paper's unrounded per-scene values round the other way)."""
    mismatches = []
    for table in ("cambridge", "indoor6", "error_mask"):
        ref = load_reference(table)
        for (_group, method, metric), grp in ref.groupby(["group", "method", "metric"]):
            scenes = grp[grp["scene"] != "Average"]["value"].astype(float)
            printed = grp[grp["scene"] == "Average"]["value"].iloc[0]
            if format_value(scenes.mean(), metric) != printed:
                mismatches.append((table, method, metric))
    assert mismatches == [("error_mask", "Q0.4", "median_r_deg")]


def test_rounding_is_half_up_as_printed():
    assert round_printed(35.55, "recall_5cm_5deg_pct") == 35.6  # binary 35.549999... must not print 35.5
    assert format_value(16.5, "median_t_cm") == "17"
    assert format_value(0.25, "median_r_deg") == "0.3"
    assert format_value(float("inf"), "median_t_cm") == "inf"
    assert format_value(float("nan"), "median_t_cm") == ""


def _record(store, method, scene, dataset="synthetic", seed=0, t_noise=0.05, n_failed=2, suite="demo", **kw):
    # the draws' seed from the names by a fixed hash: Python's hash() of a tuple of strings changes with
    # PYTHONHASHSEED, and so did these tables' numbers (two tests failed under some hash seeds)
    draws = zlib.crc32(f"{method}\0{scene}\0{seed}".encode()) % 1000
    res = make_results(n=41, seed=draws, t_noise_m=t_noise, n_failed=n_failed)
    run = make_run(method=method, scene=scene, dataset=dataset, seed=seed, suite=suite, **kw)
    summary = summarize_with_ci(*res.errors(), res.seconds, n_resamples=1000)
    store.record(run, res, summary)
    return summary


CAMBRIDGE_STORED = ["KingsCollege", "GreatCourt", "OldHospital", "ShopFacade", "StMarysChurch"]
SYN_TR = "Measured: synthetic (median cm / deg)"
SYN_PCT = "Measured: synthetic (5cm/5deg recall, %)"


def _tr(summary) -> str:
    t, r = format_value(summary["median_t_cm"], "median_t_cm"), format_value(summary["median_r_deg"], "median_r_deg")
    return f"{t}/{r}"


def test_measured_rows_and_columns(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        s_ace = _record(store, "ace", "synthetic-outdoor", t_noise=0.03)
        _record(store, "ace", "synthetic-indoor", t_noise=0.03)
        _record(store, "egfs", "synthetic-outdoor", t_noise=0.01)
        per_scene = [_record(store, "egfs", s, dataset="cambridge", t_noise=0.2 + 0.05 * i, suite="cambridge")
                     for i, s in enumerate(CAMBRIDGE_STORED)]
        _record(store, "ace", "KingsCollege", dataset="cambridge", suite="cambridge")  # not all 5 scenes
        _record(store, "quantile-q0.5", "synthetic-outdoor")
        store.record(make_run(method="bench", scene="cpu", suite="bench"), None, {"score_1m_s": 0.2})
        store.record(make_run(method="egfs-dual", scene="synthetic-outdoor", status="failed"), None, None)
        df = build_table("cambridge", store)
        wide = to_wide(df, "cambridge")
    mea = df[df["source"] == "measured"]
    assert set(mea["method"]) == {"ACE", "EGFS"}  # failed egfs-dual and quantile runs are not Cambridge rows
    cells = wide.cells
    assert cells.loc[("Measured", "ACE"), (SYN_TR, "synthetic-outdoor")] == _tr(s_ace)
    # the indoor scene stands in for Indoor6: it is not a column of the Cambridge table
    assert "synthetic-indoor" not in {c for _, c in cells.columns}
    # EGFS has all five Cambridge scenes: its Average is the mean of the per-scene medians
    avg = np.mean([s["median_t_cm"] for s in per_scene])
    got = mea[(mea["method"] == "EGFS") & (mea["scene"] == "Average") & (mea["block"] == "cambridge")
              & (mea["metric"] == "median_t_cm")]["value"].item()
    assert got == pytest.approx(avg)
    # ACE has only King's College: that cell, but no Average; one synthetic scene: no Average either
    assert cells.loc[("Measured", "ACE"), ("Cambridge Landmarks", "King's College")] != "-"
    assert cells.loc[("Measured", "ACE"), ("Cambridge Landmarks", "Average")] == "-"
    assert (SYN_TR, "Average") not in cells.columns
    assert cells.loc[("Measured", "ACE"), ("", "Size")] == "4.0MB"
    assert cells.loc[("Measured", "ACE"), ("", "Mapping Time")] == "2.0 min"
    assert cells.loc[("Measured", "ACE"), ("", "Seeds")] == "1"
    assert cells.loc[("SCR", "EGFS"), ("", "Seeds")] == ""  # reported rows have no seed count
    # measured rows are ranked among themselves: EGFS (1 cm noise) beats ACE on synthetic-outdoor; the
    # worse of two rows gets no "second" (a mark says better than another row); reported marks untouched
    assert wide.marks.loc[("Measured", "EGFS"), (SYN_TR, "synthetic-outdoor")] == "best"
    assert wide.marks.loc[("Measured", "ACE"), (SYN_TR, "synthetic-outdoor")] == ""
    ref_marks = df[df["source"] == "reported"]["mark"].tolist()
    assert ref_marks == load_reference("cambridge")["mark"].tolist()


def test_every_table_places_the_synthetic_scenes_by_one_rule(tmp_path):
    """The outdoor scene stands in for Cambridge (median cm/deg cells), the indoor one for Indoor6
    (recall cells), in every table that has that dataset, and never in the other's columns."""
    from scrbench.benchmark.presentation.tables.placement import block_style

    methods = {m for t in TABLES for m in TABLE_ROWS[t].names()}
    with ResultStore(tmp_path / "s.sqlite") as store:
        for method in methods:
            _record(store, method, "synthetic_outdoor")
            _record(store, method, "synthetic_indoor")
        for table, spec in TABLES.items():
            df = build_table(table, store, include_reference=False)
            mea = df[df["source"] == "measured"]
            placed = {scene: {block_style(b, spec.blocks) for b in grp["block"]}
                      for scene, grp in mea.groupby("scenes") if scene}
            keys = {b.key for b in spec.blocks}
            assert placed.get("synthetic_outdoor", set()) == ({"tr"} if "cambridge" in keys else set()), table
            assert placed.get("synthetic_indoor", set()) == ({"pct"} if "indoor6" in keys else set()), table
            assert not (mea["scene"] == "Average").any(), table  # one scene per dataset: nothing to average


def test_averages_only_over_one_dataset(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        a = _record(store, "ace", "chess", dataset="7scenes", t_noise=0.01)
        b = _record(store, "ace", "fire", dataset="7scenes", t_noise=0.02)
        _record(store, "ace", "synthetic_indoor")
        wide = to_wide(build_table("indoor6", store, include_reference=False), "indoor6")
    cols = list(wide.cells.columns)
    assert cols == [("", "Size"), ("", "Mapping Time"), ("", "Seeds"),
                    ("Measured: 7scenes (5cm/5deg recall, %)", "chess"),
                    ("Measured: 7scenes (5cm/5deg recall, %)", "fire"),
                    ("Measured: 7scenes (5cm/5deg recall, %)", "Average"),
                    (SYN_PCT, "synthetic_indoor")]
    mean = (a["recall_5cm_5deg_pct"] + b["recall_5cm_5deg_pct"]) / 2
    assert wide.cells.loc[("Measured", "ACE"), ("Measured: 7scenes (5cm/5deg recall, %)", "Average")] == \
        format_value(mean, "recall_5cm_5deg_pct")


def test_marks_only_for_values_better_than_another_row(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        for method in ("ace", "ace-quad", "egfs", "egfs-dual"):  # every recall 0.0: a full tie
            _record(store, method, "synthetic_indoor", t_noise=5.0)
        tie = to_wide(build_table("indoor6", store, include_reference=False), "indoor6")
        assert set(tie.cells[(SYN_PCT, "synthetic_indoor")]) == {"0.0"}
        assert set(tie.marks.to_numpy().ravel()) == {""}  # nobody is best when everybody ties
        _record(store, "egfs", "synthetic_indoor", t_noise=0.01, config_hash="better")
        _record(store, "ace-quad", "synthetic_indoor", t_noise=0.035, config_hash="better")
        wide = to_wide(build_table("indoor6", store, include_reference=False), "indoor6")
    col = (SYN_PCT, "synthetic_indoor")
    cells, marks = wide.cells[col], wide.marks[col]
    assert float(cells[("Measured", "EGFS")]) > float(cells[("Measured", "ACE (quad.)")]) > 0.0
    assert marks[("Measured", "EGFS")] == "best" and marks[("Measured", "ACE (quad.)")] == "second"
    assert marks[("Measured", "ACE")] == marks[("Measured", "EGFS (dual)")] == ""  # the tied worst: no mark


def test_bold_only_where_the_interval_separates_the_best_from_the_second(tmp_path):
    """A measured cell is bold only where the paired bootstrap of best minus second (the claims
    machinery) clears 0; a better printed number within the noise gets no mark, and nothing below it."""
    from scrbench.benchmark.presentation.claims import Separation
    from scrbench.benchmark.presentation.tables.build import table_runs

    with ResultStore(tmp_path / "s.sqlite") as store:
        _record(store, "ace", "synthetic_outdoor", t_noise=0.30)
        _record(store, "egfs", "synthetic_outdoor", t_noise=0.05)
        _record(store, "ace-quad", "synthetic_outdoor", t_noise=0.056)
        _record(store, "egfs-dual", "synthetic_outdoor", t_noise=0.31)
        df = build_table("cambridge", store, include_reference=False)
        wide = to_wide(df, "cambridge")
        separated = Separation(store, table_runs(store, None))
        assert separated("measured", "egfs", "ace", ["synthetic_outdoor"], "median_t_cm")
        close = separated("measured", "egfs", "ace-quad", ["synthetic_outdoor"], "median_t_cm") or \
            separated("measured", "ace-quad", "egfs", ["synthetic_outdoor"], "median_t_cm")
        # the same table ranked by printed numbers alone (the rule before intervals)
        ranked = compute_marks(df, TABLES["cambridge"])
    col = (SYN_TR, "synthetic_outdoor")
    cells, marks = wide.cells[col], wide.marks[col]
    assert not close and cells[("Measured", "EGFS")] != cells[("Measured", "ACE (quad.)")]
    assert set(marks) == {""}  # the best two are within the noise of each other: no bold, no underline
    assert set(ranked[ranked != ""]) == {"best", "second"}


def test_two_style_tables_split_synthetic_scenes(tmp_path):
    register_table_row("prompts", "mine-tau10", "tau=10")  # a plugin's method feeding a paper row
    with ResultStore(tmp_path / "s.sqlite") as store:
        for method in ("egfs-nomask-noconf", "egfs", "egfs-tau5", "mine-tau10"):
            _record(store, method, "synthetic-outdoor")
            _record(store, method, "synthetic-indoor")
        _record(store, "egfs", "kitti_seq1", dataset="kitti")
        ablation = to_wide(build_table("ablation", store, include_reference=False), "ablation")
        prompts = to_wide(build_table("prompts", store, include_reference=False), "prompts")
    cols = list(ablation.cells.columns)
    assert cols == [("", "Seeds"), ("Measured: kitti (median cm / deg)", "kitti_seq1"),
                    (SYN_TR, "synthetic-outdoor"), (SYN_PCT, "synthetic-indoor")]
    assert list(ablation.cells.index) == [("Measured", "masks=no,confidence=no"),
                                          ("Measured", "masks=yes,confidence=yes")]
    assert ablation.cells.loc[("Measured", "masks=no,confidence=no"),
                              ("Measured: kitti (median cm / deg)", "kitti_seq1")] == "-"
    # two methods feed the tau=10 row: both shown, named
    assert [m for _, m in prompts.cells.index] == ["tau=5", "tau=10 (egfs)", "tau=10 (mine-tau10)"]
    TABLE_ROWS["prompts"].unregister("mine-tau10")


def test_seeds_are_averaged_with_their_spread_and_latest_run_counts(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        a = _record(store, "ace", "synthetic-indoor", seed=0)
        b = _record(store, "ace", "synthetic-indoor", seed=1)
        old = _record(store, "ace", "office", dataset="12scenes", config_hash="old", finished_at=1.0, t_noise=5.0)
        new = _record(store, "ace", "office", dataset="12scenes", config_hash="new", t_noise=0.01)
        df = build_table("indoor6", store, include_reference=False)
        wide = to_wide(df, "indoor6", spread=True)
    two = df[(df["scenes"] == "synthetic-indoor")].iloc[0]
    values = [a["recall_5cm_5deg_pct"], b["recall_5cm_5deg_pct"]]
    assert two["value"] == two["mean"] == pytest.approx(np.mean(values))
    assert two["n_seeds"] == 2 and two["std"] == pytest.approx(np.std(values, ddof=1))
    assert np.isnan(two["ci_low"])  # several seeds: the spread is the std
    one = df[(df["scenes"] == "office")].iloc[0]
    assert one["value"] == pytest.approx(new["recall_5cm_5deg_pct"]) != old["recall_5cm_5deg_pct"]
    assert one["n_seeds"] == 1 and np.isnan(one["std"])
    assert (one["ci_low"], one["ci_high"]) == (new["recall_5cm_5deg_pct_ci_low"], new["recall_5cm_5deg_pct_ci_high"])
    row = wide.cells.loc[("Measured", "ACE")]
    assert row[("", "Seeds")] == "1-2"
    pct = "recall_5cm_5deg_pct"
    assert row[(SYN_PCT, "synthetic-indoor")] == \
        f"{format_value(np.mean(values), pct)} ± {format_value(np.std(values, ddof=1), pct)}"
    assert row[("Measured: 12scenes (5cm/5deg recall, %)", "office")] == \
        f"{format_value(new[pct], pct)} [{format_value(new[pct + '_ci_low'], pct)}, " \
        f"{format_value(new[pct + '_ci_high'], pct)}]"
    assert "$\\pm$" in to_latex(wide) and "bootstrap interval" in to_latex(wide)


def test_long_csv_states_spread_and_provenance(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        _record(store, "ace", "synthetic_outdoor", seed=0)
        _record(store, "ace", "synthetic_outdoor", seed=1)
        paper = {"backbone": "ace", "expander": "sam-onnx", "pose_solver": "dsac", "profile": "paper",
                 "overridden": []}
        _record(store, "egfs", "synthetic_outdoor", config={"provenance": paper}, profile="paper",
                backbone="ace")
        written = write_tables(tmp_path / "out", store, tables=["cambridge"], include_reference=False)
        wide = to_wide(build_table("cambridge", store, include_reference=False), "cambridge")
    csv = pd.read_csv(written[0], dtype=str, keep_default_na=False)
    for col in ("n_seeds", "mean", "std", "ci_low", "ci_high", "backbone", "expander", "pose_solver", "profile",
                "device", "suite"):
        assert col in csv.columns
    ace = csv[csv["method"] == "ACE"]
    assert set(ace["n_seeds"]) == {"2"} and all(ace["std"] != "") and set(ace["ci_low"]) == {""}
    # runs stored before provenance was recorded: the run's backbone, profile, device and configuration
    assert set(ace["backbone"]) == {"xfeat"} and set(ace["profile"]) == {"cpu"} and set(ace["device"]) == {"cpu"}
    assert set(ace["pose_solver"]) == {"-"} and set(ace["expander"]) == {"-"}
    egfs = csv[csv["method"] == "EGFS"]
    assert set(egfs["n_seeds"]) == {"1"} and set(egfs["std"]) == {""} and all(egfs["ci_low"] != "")
    assert (egfs[["backbone", "expander", "pose_solver", "profile"]].drop_duplicates().values.tolist()
            == [["ace", "sam-onnx", "dsac", "paper"]])
    # LaTeX: a marker and a footnote on the row made otherwise than the paper's, none on the paper-made row
    tex = to_latex(wide)
    assert "ACE\\textsuperscript{a}" in tex and "EGFS\\textsuperscript" not in tex
    assert "backbone xfeat" in tex and "profile cpu" in tex


def test_imported_runs_are_left_out_unless_asked_and_kept_apart(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        measured = _record(store, "ace", "synthetic_indoor", t_noise=5.0)
        imported = _record(store, "ace", "synthetic_indoor", t_noise=0.01, family="external", profile="external",
                           config_hash="file")  # `scrbench score --method ace --suite demo`
        assert imported["recall_5cm_5deg_pct"] > measured["recall_5cm_5deg_pct"]
        plain = to_wide(build_table("indoor6", store, include_reference=False), "indoor6")
        both = to_wide(build_table("indoor6", store, include_reference=False, imported=True), "indoor6")
    col = (SYN_PCT, "synthetic_indoor")
    assert list(plain.cells.index) == [("Measured", "ACE")]
    assert plain.cells.loc[("Measured", "ACE"), col] == format_value(measured["recall_5cm_5deg_pct"],
                                                                      "recall_5cm_5deg_pct")
    assert list(both.cells.index) == [("Measured", "ACE"), ("Imported", "ACE")]
    assert both.cells.loc[("Measured", "ACE"), col] == plain.cells.loc[("Measured", "ACE"), col]
    assert both.cells.loc[("Imported", "ACE"), col] == format_value(imported["recall_5cm_5deg_pct"],
                                                                     "recall_5cm_5deg_pct")
    assert set(both.marks.to_numpy().ravel()) == {""}  # one row per source: nothing is ranked across them
    assert "imported poses" in to_latex(both)


def test_error_mask_table_has_scenes_as_rows(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        for method in ("quantile-q0.3", "egfs"):
            _record(store, method, "synthetic_outdoor")
            _record(store, method, "KingsCollege", dataset="cambridge")
        wide = to_wide(build_table("error-mask", store), "error-mask")  # either spelling of the name
    labels = [c for _, c in wide.cells.columns]
    assert labels == ["Seeds", "Q0.3", "Q0.4", "Q0.5", "Q0.6", "Q0.7", "EGFS masks"]
    index = list(wide.cells.index)
    assert index[:6] == [("Cambridge Landmarks", s) for s in (*CAMBRIDGE_SCENES_PRINTED, "Average")]
    assert ("Indoor6", "scene1") in index
    assert index[-2:] == [("Measured: Cambridge Landmarks", "King's College"),
                          ("Measured: synthetic (median cm / deg)", "synthetic_outdoor")]
    assert wide.cells.loc[("Measured: Cambridge Landmarks", "King's College"), ("Masks", "Q0.4")] == "-"
    assert wide.cells.loc[("Measured: Cambridge Landmarks", "King's College"), ("Masks", "EGFS masks")] != "-"


def test_quantile_conf_runs_get_their_own_error_mask_columns_and_no_stray_rows(tmp_path):
    """The second reading of the quantile baselines (quantile-conf-q*) is read in Table 3's own
    columns, beside the first reading's, and never appears as a row of Tables 1 or 2."""
    with ResultStore(tmp_path / "s.sqlite") as store:
        for method in ("quantile-q0.5", "quantile-conf-q0.5", "quantile-conf-q0.7", "egfs"):
            _record(store, method, "synthetic_outdoor")
            _record(store, method, "synthetic_indoor")
        tables = {t: to_wide(build_table(t, store), t) for t in ("cambridge", "indoor6", "error_mask")}
    for table in ("cambridge", "indoor6"):
        measured = [m for g, m in tables[table].cells.index if g == "Measured"]
        assert measured == ["EGFS"], (table, measured)
    labels = [c for _, c in tables["error_mask"].cells.columns]
    assert labels == ["Seeds", "Q0.3", "Q0.4", "Q0.5", "Q0.6", "Q0.7", "EGFS masks", "Q0.5+conf", "Q0.7+conf"]
    row = ("Measured: synthetic (median cm / deg)", "synthetic_outdoor")
    assert tables["error_mask"].cells.loc[row, ("Masks", "Q0.5+conf")] != "-"
    assert tables["error_mask"].cells.loc[row, ("Masks", "Q0.5+conf")] != tables["error_mask"].cells.loc[
        row, ("Masks", "Q0.5")]


def test_paper_custom_rows_carry_a_marker_naming_the_overridden_fields(tmp_path):
    """A run at ``paper`` with fields set on top (paper+custom) is marked like any other deviation,
    and its footnote names the fields, even when backbone, expander and solver are the paper's."""
    paper = {"backbone": "ace", "expander": "sam-onnx", "pose_solver": "dsac", "profile": "paper",
             "overridden": [], "profile_overrides": []}
    custom = {**paper, "profile_overrides": ["epochs", "buffer_size"]}
    with ResultStore(tmp_path / "s.sqlite") as store:
        _record(store, "egfs", "synthetic_outdoor", config={"provenance": paper}, profile="paper", backbone="ace")
        _record(store, "egfs-dual", "synthetic_outdoor", config={"provenance": custom}, profile="paper+custom",
                backbone="ace")
        long = build_table("cambridge", store, include_reference=False)
        tex = to_latex(to_wide(long, "cambridge"))
    profiles = long.drop_duplicates("method").set_index("method")["profile"].to_dict()
    assert profiles == {"EGFS": "paper", "EGFS (dual)": "paper+custom (buffer_size; epochs)"}
    assert "EGFS (dual)\\textsuperscript{a}" in tex and "EGFS\\textsuperscript" not in tex
    assert "profile paper+custom (buffer\\_size; epochs)" in tex


def test_mapping_times_a_cache_shortened_are_marked_or_left_out(tmp_path):
    """A run served cached per-image results (extra.cache.hits) has a mapping time that depends on
    what ran before it: its cell is marked and footnoted, and ``cached_times=False`` leaves it out."""
    with ResultStore(tmp_path / "s.sqlite") as store:
        _record(store, "ace", "synthetic_outdoor", extra={"cache": {"hits": 0, "misses": 40}}, mapping_s=90.0)
        _record(store, "egfs", "synthetic_outdoor", extra={"cache": {"hits": 120, "misses": 0}}, mapping_s=300.0)
        long = build_table("cambridge", store, include_reference=False)
        cold = build_table("cambridge", store, include_reference=False, cached_times=False)
    times = long.drop_duplicates("method").set_index("method")["mapping_time"].to_dict()
    assert times == {"ACE": "1.5 min", "EGFS": "5.0 min*"}
    assert long.drop_duplicates("method").set_index("method")["cache_hits"].to_dict() == {"ACE": 0, "EGFS": 120}
    assert cold.drop_duplicates("method").set_index("method")["mapping_time"].to_dict() == {"ACE": "1.5 min",
                                                                                           "EGFS": "-"}
    tex = to_latex(to_wide(long, "cambridge"))
    assert "5.0 min*" in tex and "shortened by the suite's cache" in tex
    assert "shortened by the suite's cache" not in to_latex(to_wide(cold, "cambridge"))


def test_the_cold_times_option_prints_as_two_hyphens_in_latex(tmp_path):
    """Issue 37 item 10: LaTeX sets `--` as an en dash; the footnote names `--cold-times` as typed."""
    with ResultStore(tmp_path / "s.sqlite") as store:
        _record(store, "egfs", "synthetic_outdoor", extra={"cache": {"hits": 120, "misses": 0}})
        tex = to_latex(to_wide(build_table("cambridge", store, include_reference=False), "cambridge"))
    assert "\\texttt{scrbench run -{}-cold-times}" in tex and " --cold" not in tex


def test_a_tables_mapping_time_is_over_the_scenes_it_shows(tmp_path):
    """Issue 37 item 6: Table 1 shows the outdoor stand-in only, so its mapping time (and size) is the
    outdoor runs' mean, not a mean with the indoor scene it does not show; Table 4 shows both."""
    with ResultStore(tmp_path / "s.sqlite") as store:
        _record(store, "egfs", "synthetic_outdoor", mapping_s=60.0)
        _record(store, "egfs", "synthetic_indoor", mapping_s=600.0)
        cambridge = build_table("cambridge", store, include_reference=False)
        ablation = build_table("ablation", store, include_reference=False)
    assert set(cambridge["mapping_time"]) == {"1.0 min"}
    assert set(cambridge["mapping_min"]) == {1.0}
    assert set(ablation["mapping_min"]) == {5.5}  # (no time printed in Table 4: both scenes shown)


def test_each_table_states_the_machine_state_of_its_times(tmp_path):
    """Issue 37 item 6: a measured row's times carry the calibration and load they were measured at
    (long CSV), and the LaTeX says them under the table."""
    with ResultStore(tmp_path / "s.sqlite") as store:
        for method, gflops, load in (("ace", 91.0, 1.2), ("egfs", 85.0, 3.4)):
            _record(store, method, "synthetic_outdoor", extra={"machine": {
                "calibration_gflops": gflops, "load_average": load, "load_average_end": load - 0.5}})
        long = build_table("cambridge", store, include_reference=False)
    rows = long.drop_duplicates("method").set_index("method")
    assert rows["calibration_gflops"].to_dict() == {"ACE": 91.0, "EGFS": 85.0}
    assert rows["load_average"].to_dict() == {"ACE": 1.2, "EGFS": 3.4}
    wide = to_wide(long, "cambridge")
    assert wide.times == ("mapping times measured at a calibration of 85-91 GFLOP/s (single-thread fp32 matmul) "
                          "and a load average of at most 3.4")
    assert "Mapping times measured at a calibration of 85-91 GFLOP/s" in to_latex(wide)


CAMBRIDGE_SCENES_PRINTED = ("King's College", "Great Court", "Old Hospital", "Shop Facade", "St Mary's Church")


def test_every_table_row_resolves_to_a_registered_method():
    from scrbench.methods.registry import available_methods

    known = available_methods()
    for table in TABLES:
        assert set(TABLE_ROWS[table].names()) <= set(known), table


def test_infinite_median_prints_as_infinity(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        _record(store, "ace", "synthetic-outdoor", n_failed=30)
        wide = to_wide(build_table("cambridge", store, include_reference=False), "cambridge")
    assert wide.cells.loc[("Measured", "ACE"), (SYN_TR, "synthetic-outdoor")] == "inf/inf"
    assert "$\\infty$/$\\infty$" in to_latex(wide)


def test_suite_filter_and_empty_store(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        assert build_table("cambridge", store, include_reference=False).empty
        _record(store, "ace", "synthetic-outdoor", suite="demo")
        _record(store, "egfs", "synthetic-outdoor", suite="other")
        df = build_table("cambridge", store, suites=["demo"], include_reference=False)
        assert set(df["run_method"]) == {"ace"}
        assert write_tables(tmp_path / "none", store, suites=["absent"], include_reference=False) == []


def test_tables_command_writes_one_folder_per_suite(tmp_path, capsys):
    from scrbench.benchmark.cli import main

    assert main(["tables", "--store", str(tmp_path / "none.sqlite")]) == 2
    assert "results database not found" in capsys.readouterr().err
    db = tmp_path / "s.sqlite"
    with ResultStore(db) as store:
        _record(store, "egfs", "synthetic_outdoor")
        _record(store, "ace", "synthetic_indoor", suite="error-mask")  # stored before the suite was renamed
        _record(store, "ace", "synthetic_indoor", suite="external", family="external", config_hash="f")
    out = tmp_path / "out"
    assert main(["tables", "--store", str(db), "--out", str(out), "--table", "prompts,cambridge"]) == 0
    captured = capsys.readouterr()
    # the tables themselves on stdout (`scrbench tables > log`); the files written are messages on stderr
    assert "== demo / cambridge ==" in captured.out and "== demo / prompts ==" in captured.out
    assert "tau=10" in captured.out and "wrote " not in captured.out
    assert "wrote " in captured.err and "suite external: 1 imported run(s) left out" in captured.err
    assert "suite error_mask: no measured row in prompts, cambridge" in captured.err
    assert sorted(p.name for p in (out / "tables").iterdir()) == ["demo"]
    assert sorted(p.name for p in (out / "tables" / "demo").iterdir()) == [
        "cambridge.csv", "cambridge.tex", "cambridge_wide.csv", "prompts.csv", "prompts.tex", "prompts_wide.csv"]
    csv = pd.read_csv(out / "tables" / "demo" / "prompts.csv", dtype=str, keep_default_na=False)
    assert set(csv["source"]) == {"reported", "measured"}
    assert set(csv.loc[csv["source"] == "measured", "method"]) == {"tau=10"}
    # without --table: only the tables a suite has rows in; --json lists what was written
    assert main(["tables", "--store", str(db), "--out", str(tmp_path / "o2"), "--suite", "error_mask",
                 "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert [s["suite"] for s in payload["suites"]] == ["error_mask"]
    assert sorted(Path(p).name for p in payload["suites"][0]["written"]) == [
        "indoor6.csv", "indoor6.tex", "indoor6_wide.csv"]
    assert main(["tables", "--store", str(db), "--suite", "nosuch"]) == 2
    assert "no scored runs of suite 'nosuch'" in capsys.readouterr().err
    assert main(["tables", "--store", str(db), "--table", "nosuch"]) == 2


def _paper_store(path):
    """A store of two suites with every kind of row the tables typeset (markers, imported, spread)."""
    store = ResultStore(path)
    for suite in ("demo", "plugin-run"):
        for method in ("ace", "egfs", "quantile-q0.3", "egfs-mask-noconf", "egfs-tau20", "my_plugin&co"):
            _record(store, method, "synthetic-outdoor", suite=suite)
            _record(store, method, "synthetic-indoor", suite=suite)
        _record(store, "ace", "KingsCollege", dataset="cambridge", n_failed=30, suite=suite)
        _record(store, "ace", "synthetic-indoor", seed=1, suite=suite)
        _record(store, "egfs", "synthetic-outdoor", family="external", config_hash="imported", suite=suite)
    return store


def _generated_tables(tmp_path) -> list[Path]:
    """Every .tex the command writes for two suites, plain and with --spread, and the reported-only ones."""
    from scrbench.benchmark.presentation.tables.export import write_store_tables

    out = tmp_path / "tables"
    with _paper_store(tmp_path / "s.sqlite") as store:
        plain = [p for r in write_store_tables(out, store) for p in r.written]
        spread = [p for r in write_store_tables(out, store, spread=True, imported=True) for p in r.written]
    # --spread writes files of its own (the claims table has no spread form: the same file again)
    assert all(p.stem.endswith("_spread") for p in spread if p.suffix == ".tex" and p.stem != "claims")
    printed = {p for p in plain if p.stem != "claims" and (p.suffix == ".tex" or p.name.endswith("_wide.csv"))}
    assert printed and not printed & set(spread)  # (the long CSV is the same either way: written again)
    written = plain + spread + write_tables(out / "reported", None)
    return sorted({p for p in written if p.suffix == ".tex"})


def test_latex_labels_are_unique_per_suite_and_spread_has_its_own_files(tmp_path):
    texs = _generated_tables(tmp_path)
    assert len(texs) == len(set(texs))  # --spread wrote files of its own, nothing was overwritten
    names = {p.relative_to(tmp_path / "tables").as_posix() for p in texs}
    assert {"demo/cambridge.tex", "demo/cambridge_spread.tex", "plugin-run/cambridge.tex",
            "reported/cambridge.tex"} <= names
    labels = [re.search(r"\\label\{([^}]*)\}", p.read_text()).group(1) for p in texs]
    assert len(labels) == len(set(labels)), labels
    assert {"tab:demo-cambridge", "tab:demo-cambridge-spread", "tab:plugin-run-cambridge",
            "tab:reported-cambridge"} <= set(labels)
    for tex in texs:  # each file says what it needs, on its first line
        first = tex.read_text().splitlines()[0]
        named = re.search(r"needs \\usepackage\{([^}]*)\}", first)
        assert first.startswith("%") and named and set(named.group(1).split(",")) <= set(PACKAGES), tex
    assert "\\pm" in (tmp_path / "tables" / "demo" / "cambridge_spread.tex").read_text()
    assert "\\pm" not in (tmp_path / "tables" / "demo" / "cambridge.tex").read_text()


@pytest.mark.skipif(shutil.which("pdflatex") is None,
                    reason="pdflatex not installed (Debian: apt-get install texlive-latex-base "
                           "texlive-latex-recommended texlive-latex-extra)")
def test_every_generated_table_compiles_in_one_document(tmp_path):
    """Every table, of two suites, plain and spread, \\input into one article as docs/tables.md says:
    it compiles, and no label is defined twice."""
    texs = _generated_tables(tmp_path)
    assert any("\\textsuperscript" in p.read_text() for p in texs)
    doc = tmp_path / "doc.tex"
    body = "\n\\clearpage\n".join(f"\\input{{{p.relative_to(tmp_path).as_posix()}}}" for p in texs)
    doc.write_text("\\documentclass{article}\n" + PREAMBLE + "\\begin{document}\n" + body + "\n\\end{document}\n")
    result = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", doc.name], cwd=tmp_path,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:]
    log = (tmp_path / "doc.log").read_text(errors="replace")
    assert "multiply defined" not in log and "Undefined control sequence" not in log
    assert (tmp_path / "doc.pdf").stat().st_size > 1000


def _doc_table(heading_text: str) -> list[list[str]]:
    """Body rows of the first table after the line containing ``heading_text`` in docs/tables.md."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "tables.md").read_text()
    section = text.split(heading_text, 1)[1]
    rows = []
    for line in section.splitlines():
        if line.startswith("|"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif rows:
            break
    return rows[2:]


def test_the_placement_rule_is_the_documented_one():
    from scrbench.benchmark.presentation.tables.placement import INDOOR_DATASETS, OUTDOOR_DATASETS, place, stand_in

    rule = _doc_table("stands in for the paper dataset it resembles")
    outdoor, indoor = rule[0][0], rule[1][0]
    assert set(re.findall(r"`(\w+)`", outdoor.split(", or")[0])) == OUTDOOR_DATASETS
    assert set(re.findall(r"`(\w+)`", indoor.split(", or")[0])) == INDOOR_DATASETS
    assert stand_in("synthetic_outdoor", "synthetic") == ("cambridge",)
    assert stand_in("synthetic_indoor", "synthetic") == ("indoor6",)
    assert stand_in("chess", "7scenes") == ("indoor6",) and stand_in("seq1", "kitti") == ("cambridge",)
    assert stand_in("mystery", "colmap") == ("cambridge", "indoor6")
    # the shared KITTI sequence is stored with dataset "ace" (the ACE layout default): its name places it
    assert stand_in("kitti_seq1", "ace") == ("cambridge",)
    styles = {"tr": "median cm / deg", "pct": "recall %"}
    for table, outdoor_cell, indoor_cell in _doc_table("the demo's two synthetic scenes land as follows"):
        name = re.match(r"(\w+)", table).group(1)
        spec = TABLES[name]
        for scene, cell in (("synthetic_outdoor", outdoor_cell), ("synthetic_indoor", indoor_cell)):
            placed = {p.style for p in place(scene, "synthetic", spec.blocks)}
            documented = {s for s, words in styles.items() if words in cell or
                          (s == "tr" and "Cambridge-style" in cell) or (s == "pct" and "Indoor6-style" in cell)}
            assert placed == documented, (name, scene, cell)


def test_a_suites_indoor_recall_gets_a_block_of_its_own(tmp_path):
    """A suite's ``indoor_recall`` (recorded with each run) makes its indoor scenes show that recall, in a
    block titled by it; runs of another suite keep the paper's 5cm/5deg in a block of their own, and
    the ranking is by the block's own recall."""
    wide_recall = {"indoor_recall": "50cm_5deg"}
    with ResultStore(tmp_path / "s.sqlite") as store:
        ace = _record(store, "ace", "synthetic-indoor", t_noise=0.4, extra=wide_recall)
        egfs = _record(store, "egfs", "synthetic-indoor", t_noise=0.02, extra=wide_recall)
        plain = _record(store, "ace", "synthetic-indoor", t_noise=0.03, suite="other")
        _record(store, "ace-quad", "synthetic-indoor", t_noise=0.1, extra=wide_recall)
        _record(store, "egfs", "synthetic-indoor", seed=1, t_noise=0.02, suite="other")  # EGFS: two choices
        only = to_wide(build_table("indoor6", store, suites=["demo"]), "indoor6")
        both = to_wide(build_table("indoor6", store), "indoor6")
    wide_title = "Measured: synthetic (50cm/5deg recall, %)"
    assert {b for b, _ in only.cells.columns} >= {wide_title} and SYN_PCT not in {b for b, _ in only.cells.columns}
    for method, summary in (("ACE", ace), ("EGFS", egfs)):
        text = only.cells.loc[("Measured", method), (wide_title, "synthetic-indoor")]
        assert text.split(" ")[0] == format_value(summary["recall_50cm_5deg_pct"], "recall_50cm_5deg_pct")
    assert ace["recall_50cm_5deg_pct"] != ace["recall_5cm_5deg_pct"]  # the test tells the two apart
    # the better row by 50cm/5deg is the one marked (EGFS: 2 cm noise against ACE's 40 cm)
    assert egfs["recall_50cm_5deg_pct"] > ace["recall_50cm_5deg_pct"]
    assert only.marks.loc[("Measured", "EGFS"), (wide_title, "synthetic-indoor")] == "best"  # 95 % vs 32 %
    assert only.marks.loc[("Measured", "ACE"), (wide_title, "synthetic-indoor")] == ""
    # two suites, two thresholds: never one column
    blocks = {b for b, _ in both.cells.columns}
    assert {wide_title, SYN_PCT} <= blocks
    shown_plain = both.cells.loc[("Measured", "ACE"), (SYN_PCT, "synthetic-indoor")]
    assert shown_plain.split(" ")[0] == format_value(plain["recall_5cm_5deg_pct"], "recall_5cm_5deg_pct")
    # a row whose seeds chose differently (two suites in one table) shows the paper's recall, which
    # every run has: no cell averages two thresholds
    assert both.cells.loc[("Measured", "EGFS"), (wide_title, "synthetic-indoor")] == "-"
    assert both.cells.loc[("Measured", "EGFS"), (SYN_PCT, "synthetic-indoor")] != "-"
    assert both.cells.loc[("Measured", "ACE (quad.)"), (wide_title, "synthetic-indoor")] != "-"


def test_a_suites_indoor_recall_is_a_known_threshold(tmp_path):
    from scrbench.benchmark.suites import load_suite, parse_suite

    data = {"name": "s", "methods": ["ace"], "scenes": ["synthetic:indoor"], "indoor_recall": "50cm_5deg"}
    assert parse_suite(data, tmp_path / "s.toml").indoor_recall == "50cm_5deg"
    assert parse_suite({**data, "indoor_recall": ""}, tmp_path / "s.toml").indoor_recall == ""
    for bad in ("50cm", 5, "../x"):
        with pytest.raises(DataError, match=r"s\.toml.*'indoor_recall' must name a recall threshold"):
            parse_suite({**data, "indoor_recall": bad}, tmp_path / "s.toml")
    assert load_suite("ci").indoor_recall == ""  # the gate's suite keeps the paper's figure


def test_reference_rows_are_in_every_table_marked_and_never_ranked(tmp_path):
    """The reference rows (retrieval, nearest-camera) land in every table, after the methods, with
    their marker and footnote; they are never marked best or second, even where they are the
    smallest numbers, and they change no method's mark (ACE stays best, EGFS second among methods)."""
    from scrbench.benchmark.presentation.tables.build import reference_note
    from scrbench.benchmark.presentation.tables.rows import REFERENCE_LABELS, REFERENCE_MARK

    methods = {"ace": 0.02, "egfs": 0.2, "egfs-nomask-noconf": 0.3, "egfs-tau5": 0.3, "quantile-q0.5": 0.3,
               "retrieval": 0.001, "nearest-camera": 0.0005}
    with ResultStore(tmp_path / "s.sqlite") as store:
        for method, noise in methods.items():
            for scene in ("synthetic_outdoor", "synthetic_indoor"):
                family = "reference" if method in REFERENCE_LABELS else method.split("-")[0]
                _record(store, method, scene, t_noise=noise, n_failed=0, family=family)
        for table in TABLES:
            df = build_table(table, store, include_reference=False)
            wide = to_wide(df, table)
            refs = df[df["run_method"].isin(list(REFERENCE_LABELS))]
            assert set(refs["method"]) == set(REFERENCE_LABELS.values()), table
            assert (refs["mark"] == "").all(), table
            labels = [label for label in (wide.cells.columns.get_level_values(1) if TABLES[table].scenes_as_rows
                                          else wide.cells.index.get_level_values(1))]
            assert labels[-2:] == list(REFERENCE_LABELS.values()), (table, labels)  # last, in their order
            assert all(label.endswith(REFERENCE_MARK) for label in labels[-2:])
            assert reference_note(wide).startswith(f"{REFERENCE_MARK} Reference rows, never ranked"), table
            tex = to_latex(wide)
            assert "Retrieval$^\\ddagger$" in tex and "$^\\ddagger$ Reference rows" in tex
        df = build_table("cambridge", store, include_reference=False)
    ace = df[(df["run_method"] == "ace") & (df["metric"] == "median_t_cm")]
    assert set(ace["mark"]) == {"best"}  # the references, far smaller, do not take it from ACE


def test_reference_rows_alone_do_not_make_a_suites_table(tmp_path):
    """A suite writes the tables a method of it has a row in: the reference rows, which every table
    has, do not add the ablation, error-mask and prompt tables to a suite of ACE alone."""
    with ResultStore(tmp_path / "s.sqlite") as store:
        for method in ("ace", "retrieval", "nearest-camera"):
            _record(store, method, "synthetic_outdoor", family="reference" if method != "ace" else "ace")
        written = write_tables(tmp_path / "out", store, suites=["demo"], measured_only_tables=True)
    assert sorted({p.name.split(".")[0].removesuffix("_wide") for p in written}) == ["cambridge"]
