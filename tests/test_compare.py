"""compare: noise is not a regression, a real change is; timing by host; missing/failed/added; CLI modes.

The known-answer fixtures come from ``helpers.errors.ErrorModel`` (per-query difficulty shared by
every run of a scene, a log-normal draw per run, a random scale offset per seed).
"""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pandas as pd
import pytest
from helpers.errors import ErrorModel, results_with_errors
from helpers.store import make_results, make_run

from scrbench.benchmark.cli import main
from scrbench.benchmark.results.compare import (
    COMPARE_RULES,
    Comparison,
    Rule,
    compare_in_store,
    compare_stores,
    default_rules,
    judge,
    register_rule,
    rule_for,
    seeds_to_settle,
)
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.bootstrap import accuracy_figures, query_difference, summarize_with_ci
from scrbench.benchmark.scoring.metrics import summarize

SCENES = ("synthetic-outdoor", "synthetic-indoor")
ACCURACY = set(accuracy_figures())
FAST = dict(n_resamples=1000)


def _fill(path, t_noise=0.05, mapping_s=100.0, model_bytes=4 * 2**20, methods=("ace", "egfs"), suite="demo",
          failed=(), host="testhost", calibration=None):
    extra = {} if calibration is None else {"machine": {"calibration_gflops": calibration, "load_average": 1.0}}
    with ResultStore(path) as store:
        for m in methods:
            for i, scene in enumerate(SCENES):
                if (m, scene) in failed:
                    store.record(make_run(method=m, scene=scene, suite=suite, status="failed"), None, None)
                    continue
                noise = t_noise(m, scene) if callable(t_noise) else t_noise
                res = make_results(n=60, seed=i, t_noise_m=noise, n_failed=3)
                store.record(make_run(method=m, scene=scene, suite=suite, mapping_s=mapping_s, host=host,
                                      model_bytes=model_bytes, extra=extra), res, summarize(*res.errors(), res.seconds))


def _record_errors(store, runs, *, method="ace", scene="kitti", suite="demo", host="testhost", first_seed=0):
    """Store one run per (t_err_m, r_err_deg) pair of ``runs`` as seeds first_seed, first_seed + 1, ..."""
    ids = []
    for k, (t, r) in enumerate(runs):
        res = results_with_errors(t, r, seed=first_seed + k)
        ids.append(store.record(make_run(method=method, scene=scene, suite=suite, seed=first_seed + k, host=host),
                                res, summarize_with_ci(*res.errors(), res.seconds, n_resamples=1000)))
    return ids


def _rows(result: Comparison, **where) -> dict[str, str]:
    rows = result.rows
    for k, v in where.items():
        rows = rows[rows[k] == v]
    return dict(zip(rows["figure"], rows["verdict"], strict=True))


@pytest.fixture
def base(tmp_path):
    path = tmp_path / "base.sqlite"
    _fill(path)
    return path


# -- known answers ------------------------------------------------------------------------------------


# equally good models on an outdoor-sized scene (median ~1 m): runs disagree per query by ~30 %
EQUAL = ErrorModel(n_queries=2000, scale_t_m=1.0, noise_sd=0.3)


def test_same_error_distribution_is_ok_where_the_old_rule_flagged(tmp_path):
    """Two runs of equally good models (the same error distribution, fresh draws): every accuracy
    figure is ok, although the medians differ by more than the old fixed 0.5 cm."""
    difficulty = EQUAL.difficulty(scene_seed=3)
    rng = np.random.default_rng(11)
    a, b = EQUAL.run(difficulty, rng), EQUAL.run(difficulty, rng)
    if np.median(a[0]) > np.median(b[0]):
        a, b = b, a  # NEW is the draw that looks worse
    path = tmp_path / "s.sqlite"
    with ResultStore(path) as store:
        _record_errors(store, [a], suite="before")
        _record_errors(store, [b], suite="after")
    result = compare_in_store(path, "before", "after", **FAST)
    median = result.rows[result.rows["figure"] == "median_t_cm"].iloc[0]
    # the old rule (fixed absolute 0.5 cm) would have said regressed
    assert median["new"] - median["base"] > 0.5
    verdicts = _rows(result)
    assert {verdicts[f] for f in ACCURACY} == {"ok"}, verdicts
    assert median["ci_low"] < 0 < median["ci_high"]
    assert not result.regressed
    assert main(["compare", "--store", str(path), "before", "after", "--resamples", "1000"]) == 0


def _intervals(base, new, stream):
    """The difference's interval per figure and its basis, as compare computes them (the shared owner)."""
    diff = query_difference(base, new, level=0.95, n_resamples=1000, seed=stream)
    return diff.intervals(0.95), diff.basis


def test_equal_models_are_rarely_flagged_where_the_old_rule_mostly_was():
    """Over many scenes drawn from the model: pairs of equally good runs get a regression verdict on
    any figure rarely, while the old 0.5 cm rule would call most of them a change of the median.
    (Where not every figure is ok, a recall is inconclusive: 2000 queries do not settle 2 points.)"""
    rules = default_rules()
    draws, all_ok, flagged, old_rule = 16, 0, 0, 0
    for draw in range(draws):
        difficulty = EQUAL.difficulty(scene_seed=100 + draw)
        rng = np.random.default_rng([draw, 5])
        a, b = EQUAL.run(difficulty, rng), EQUAL.run(difficulty, rng)
        intervals, _ = _intervals([_frame(*a)], [_frame(*b)], [1, draw])
        sa, sb = summarize(*a), summarize(*b)
        verdicts = {f: judge(sa[f], sb[f], rule_for(f, rules), intervals[f]) for f in intervals}
        all_ok += set(verdicts.values()) == {"ok"}
        flagged += "regressed" in verdicts.values()
        old_rule += abs(sb["median_t_cm"] - sa["median_t_cm"]) > 0.5
    assert flagged <= 1 and all_ok >= draws / 2
    assert old_rule >= draws / 2


def test_errors_three_times_larger_are_a_regression(tmp_path):
    model = ErrorModel(n_queries=300)
    difficulty = model.difficulty(scene_seed=4)
    rng = np.random.default_rng(12)
    path = tmp_path / "s.sqlite"
    with ResultStore(path) as store:
        _record_errors(store, [model.run(difficulty, rng)], suite="before")
        _record_errors(store, [model.run(difficulty, rng, factor=3.0)], suite="after")
    result = compare_in_store(path, "before", "after", **FAST)
    verdicts = _rows(result)
    assert verdicts["median_t_cm"] == verdicts["median_r_deg"] == "regressed"
    assert "regressed" in {verdicts[f] for f in ACCURACY if f.startswith("recall_")}
    assert "improved" not in verdicts.values()
    row = result.rows[result.rows["figure"] == "median_t_cm"].iloc[0]
    assert 0 < row["ci_low"] <= row["ci_high"] and row["basis"].startswith("paired bootstrap, 300 queries, 1 vs 1")
    assert main(["compare", "--store", str(path), "before", "after", "--resamples", "1000"]) == 1


# 16 queries (a KITTI-sized query set), seed-to-seed offsets of the error scale of ~10 %
SEEDED = ErrorModel(n_queries=16, noise_sd=0.5, seed_sd=0.1, fail_p=0.0)


def _seeded_pair(draw: int, n_seeds: int = 3):
    difficulty = SEEDED.difficulty(scene_seed=draw)
    rng = np.random.default_rng([draw, 99])
    return SEEDED.seeds(difficulty, rng, n_seeds), SEEDED.seeds(difficulty, rng, n_seeds, factor=2.0)


def test_twice_the_error_is_found_with_three_seeds_where_one_seed_is_inconclusive(tmp_path):
    base, new = _seeded_pair(draw=2)
    path = tmp_path / "s.sqlite"
    with ResultStore(path) as store:
        ids_b = _record_errors(store, base, suite="before")
        ids_n = _record_errors(store, new, suite="after")
    three = compare_in_store(path, "before", "after", **FAST)
    one = compare_in_store(path, str(ids_b[0]), str(ids_n[0]), **FAST)
    row3 = three.rows[three.rows["figure"] == "median_t_cm"].iloc[0]
    row1 = one.rows[one.rows["figure"] == "median_t_cm"].iloc[0]
    assert row3["verdict"] == "regressed" and row3["n_seeds_base"] == row3["n_seeds_new"] == 3
    assert row1["verdict"] == "inconclusive"
    # one seed per side measured no seed spread: the row never asks for seeds, it names the queries
    assert pd.isna(row1["seeds_needed"]) and "queries would settle it" in row1["settle"]
    assert "seeds/side would settle it" not in one.to_markdown()
    assert "seed-to-seed variance not covered" in row1["basis"]
    assert row3["ci_high"] - row3["ci_low"] < row1["ci_high"] - row1["ci_low"]


def test_three_seeds_find_a_doubling_far_more_often_than_one():
    """Over many scenes drawn from the model, not one lucky fixture: the rate at which a doubling of
    the errors is called a regression, with 1 and with 3 seeds per side (and never an improvement)."""
    rule = rule_for("median_t_cm", default_rules())
    found = {1: 0, 3: 0}
    verdicts = []
    draws = 40
    for draw in range(draws):
        base, new = _seeded_pair(draw)
        for n_seeds in (1, 3):
            b, n = base[:n_seeds], new[:n_seeds]
            as_frames = [_frame(t, r) for t, r in b], [_frame(t, r) for t, r in n]
            intervals, _ = _intervals(*as_frames, [0, draw])
            bv = float(np.mean([summarize(*x)["median_t_cm"] for x in b]))
            nv = float(np.mean([summarize(*x)["median_t_cm"] for x in n]))
            verdict = judge(bv, nv, rule, intervals["median_t_cm"])
            verdicts.append(verdict)
            found[n_seeds] += verdict == "regressed"
    assert "improved" not in verdicts and "ok" not in verdicts
    assert found[3] / draws >= 0.8
    assert found[1] / draws <= 0.75
    assert (found[3] - found[1]) / draws >= 0.2


def test_the_suggested_seed_count_mostly_settles_it():
    """Where one seed per side is inconclusive about a doubling, running the number of seeds the row
    suggests settles it (a regression found, or ruled out) in most scenes."""
    rule = rule_for("median_t_cm", default_rules())

    def verdict(base, new, stream):
        intervals, _ = _intervals([_frame(*x) for x in base], [_frame(*x) for x in new], stream)
        b = float(np.mean([summarize(*x)["median_t_cm"] for x in base]))
        n = float(np.mean([summarize(*x)["median_t_cm"] for x in new]))
        ci = intervals["median_t_cm"]
        return judge(b, n, rule, ci), seeds_to_settle(b, n, rule, ci, len(base))

    outcomes = []
    for draw in range(30):
        found, suggested = verdict(*_seeded_pair(draw, n_seeds=1), [0, draw])
        if found == "inconclusive" and suggested is not None:
            outcomes.append(verdict(*_seeded_pair(draw, n_seeds=min(suggested, 20)), [2, draw])[0] != "inconclusive")
    assert len(outcomes) >= 5 and np.mean(outcomes) >= 0.6, outcomes


def _frame(t, r):
    import pandas as pd

    return pd.DataFrame({"frame_id": [f"q{i:04d}" for i in range(len(t))], "t_err_m": t, "r_err_deg": r})


# -- the store-level behaviour --------------------------------------------------------------------------


def test_identical_rerun_passes(base, tmp_path, capsys):
    new = tmp_path / "new.sqlite"
    _fill(new)
    assert main(["compare", str(base), str(new)]) == 0
    out = capsys.readouterr().out
    assert "**pass**" in out and "| ace | synthetic-indoor | median_t_cm |" in out
    assert "[+0, +0]" in out  # identical per-query errors: the difference's interval is a point
    shutil.copy(base, tmp_path / "copy.sqlite")
    assert main(["compare", str(base), str(tmp_path / "copy.sqlite"), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["regressed"] is False and result["n_regressions"] == 0 and result["confidence"] == 0.95
    # the same runs: every accuracy figure "identical" (seeds paired, zero width), the rest ok
    verdicts = {r["figure"]: r["verdict"] for r in result["rows"]}
    assert {verdicts[f] for f in ACCURACY if f in verdicts} == {"identical"}
    assert set(verdicts.values()) == {"identical", "ok"} and result["status"] == "pass"
    row = next(r for r in result["rows"] if r["figure"] == "median_t_cm")
    assert row["ci_low"] == row["ci_high"] == 0.0 and "(same seed)" in row["basis"]
    assert {"method", "scene", "figure", "base", "new", "delta", "ci_low", "ci_high", "verdict"} <= set(row)


def test_injected_accuracy_regression_is_flagged(base, tmp_path, capsys):
    new = tmp_path / "new.sqlite"
    _fill(new, t_noise=lambda m, s: 0.5 if (m, s) == ("egfs", "synthetic-outdoor") else 0.05)
    assert main(["compare", str(base), str(new), "--json"]) == 1
    result = json.loads(capsys.readouterr().out)
    bad = [(r["method"], r["scene"], r["figure"]) for r in result["rows"] if r["verdict"] == "regressed"]
    assert ("egfs", "synthetic-outdoor", "median_t_cm") in bad
    assert ("egfs", "synthetic-outdoor", "recall_5cm_5deg_pct") in bad
    assert all(m == "egfs" and s == "synthetic-outdoor" for m, s, _ in bad)
    # the markdown says so too, and a huge tolerance lets it pass
    assert main(["compare", str(base), str(new), "--changes-only"]) == 1
    assert "**regressed**" in capsys.readouterr().out
    assert main(["compare", str(base), str(new), "--tol-median", "100", "--tol-recall-pct", "100"]) == 0


def test_bootstrap_is_reproducible_and_the_level_matters(tmp_path):
    model = ErrorModel(n_queries=200)
    difficulty = model.difficulty(scene_seed=5)
    rng = np.random.default_rng(13)
    path = tmp_path / "s.sqlite"
    with ResultStore(path) as store:
        _record_errors(store, [model.run(difficulty, rng)], suite="before")
        _record_errors(store, [model.run(difficulty, rng)], suite="after")

    def interval(**kw):
        rows = compare_in_store(path, "before", "after", **kw).rows
        row = rows[rows["figure"] == "median_t_cm"].iloc[0]
        return float(row["ci_low"]), float(row["ci_high"])

    assert interval(n_resamples=1000, seed=3) == interval(n_resamples=1000, seed=3)
    assert interval(n_resamples=1000, seed=3) != interval(n_resamples=1000, seed=4)
    lo95, hi95 = interval(n_resamples=2000)
    lo50, hi50 = interval(n_resamples=2000, level=0.5)
    assert lo95 < lo50 < hi50 < hi95


def test_time_and_size_are_ratios_on_the_same_host(base, tmp_path, capsys):
    slow = tmp_path / "slow.sqlite"
    _fill(slow, mapping_s=140.0)  # x1.4: within the default x1.5
    assert main(["compare", str(base), str(slow)]) == 0
    capsys.readouterr()
    slower = tmp_path / "slower.sqlite"
    _fill(slower, mapping_s=200.0, model_bytes=5 * 2**20)
    assert main(["compare", str(base), str(slower), "--json"]) == 1
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert {r["figure"] for r in rows if r["verdict"] == "regressed"} == {"mapping_s", "size_mib"}
    assert {r["basis"] for r in rows if r["figure"] == "mapping_s"} == {
        "same host (testhost), machine state unknown (no calibration recorded)"}
    assert main(["compare", str(base), str(slower), "--no-timing", "--tol-size-ratio", "1.3"]) == 0
    faster = tmp_path / "faster.sqlite"
    _fill(faster, mapping_s=50.0)
    result = compare_stores(base, faster)
    assert not result.regressed
    assert set(result.rows.loc[result.rows["figure"] == "mapping_s", "verdict"]) == {"improved"}


def test_times_are_judged_only_where_the_machine_ran_at_the_same_speed(tmp_path):
    """The issue's case: two runs on one host meeting different loads. A time is judged only where both
    sides' calibrations agree within the band; otherwise the row says the machine state differed."""
    from scrbench.benchmark.perf.calibration import CALIBRATION_BAND

    idle, busy, alike = tmp_path / "idle.sqlite", tmp_path / "busy.sqlite", tmp_path / "alike.sqlite"
    _fill(idle, mapping_s=100.0, calibration=60.0)
    _fill(busy, mapping_s=45.0, calibration=60.0 / (CALIBRATION_BAND * 1.5))  # "x0.45 improved" under load
    _fill(alike, mapping_s=250.0, calibration=60.0 / (CALIBRATION_BAND * 0.9))
    rows = compare_stores(idle, busy).rows
    timed = rows[rows["figure"] == "mapping_s"]
    assert set(timed["verdict"]) == {"info"}
    assert set(timed["basis"]) == {"not judged: machine state differed (60 GFLOP/s vs 27 GFLOP/s)"}
    assert set(rows.loc[rows["figure"] == "median_t_cm", "verdict"]) == {"identical"}  # accuracy still judged
    result = compare_stores(idle, alike)
    timed = result.rows[result.rows["figure"] == "mapping_s"]
    assert set(timed["verdict"]) == {"regressed"} and result.regressed
    (basis,) = set(timed["basis"])
    assert basis.startswith("same host (testhost), calibrations agreed (60 GFLOP/s vs 44 GFLOP/s); NEW's time scaled")


def test_times_from_another_host_are_not_judged(base, tmp_path):
    elsewhere = tmp_path / "elsewhere.sqlite"
    _fill(elsewhere, mapping_s=500.0, host="otherhost")
    result = compare_stores(base, elsewhere)
    rows = result.rows[result.rows["figure"].isin(["mapping_s", "mean_query_s"])]
    assert set(rows["verdict"]) == {"info"}
    assert set(rows["basis"]) == {"not judged: different hosts (testhost vs otherhost)"}
    assert not result.regressed
    assert "not judged: different hosts" in result.to_markdown()


def test_within_run_ratios_are_judged_across_hosts(tmp_path):
    paths = []
    for name, host, ratio, seconds in (("a", "h1", 0.9, 0.2), ("b", "h2", 0.4, 0.1)):
        path = tmp_path / f"{name}.sqlite"
        with ResultStore(path) as store:
            store.record(make_run(method="bench", scene="cpu", suite="bench", mapping_s=None, model_bytes=None,
                                  host=host), None, {"trainer_vs_bare_ratio": ratio, "score_1m_s": seconds})
        paths.append(path)
    result = compare_stores(*paths)
    ratio = result.rows[result.rows["figure"] == "trainer_vs_bare_ratio"].iloc[0]
    assert ratio["verdict"] == "regressed" and ratio["basis"] == "within-run ratio"
    seconds = result.rows[result.rows["figure"] == "score_1m_s"].iloc[0]
    assert seconds["verdict"] == "info" and seconds["basis"].startswith("not judged: different hosts")


def test_missing_and_failed_in_new_are_regressions(base, tmp_path, capsys):
    new = tmp_path / "new.sqlite"
    _fill(new, methods=("ace", "egfs", "egfs-dual"), failed={("egfs", "synthetic-indoor")})
    with ResultStore(new) as store:  # drop one ace scene entirely
        store._db.execute("DELETE FROM runs WHERE method = 'ace' AND scene = 'synthetic-indoor'")
    result = compare_stores(base, new)
    status = {(r.method, r.scene): r.verdict for r in result.rows.itertuples() if r.figure == "-"}
    assert status == {("ace", "synthetic-indoor"): "missing", ("egfs", "synthetic-indoor"): "failed",
                      ("egfs-dual", "synthetic-indoor"): "added", ("egfs-dual", "synthetic-outdoor"): "added"}
    assert result.regressed
    assert "RuntimeError: boom" in result.to_markdown()
    # the headline counts by verdict: what did not run is "missing", not a regression of what ran
    counts = result.counts()
    assert counts["missing"] == 1 and counts["failed"] == 1 and counts["added"] == 2 and "regressed" not in counts
    headline = result.headline()
    assert headline.startswith("1 missing, 1 failed") and "regress" not in headline
    assert headline.endswith(f"in {len(result.rows)} comparisons") and f"- **FAIL**: {headline}" in result.to_markdown()
    assert json.loads(result.to_json())["counts"] == counts


def test_headline_counts_every_verdict_in_order():
    from scrbench.benchmark.results.compare import Comparison

    verdicts = ["ok", "info", "regressed", "missing", "missing", "improved", "regressed", "ok", "ok"]
    rows = pd.DataFrame({"verdict": verdicts})
    result = Comparison("a", "b", rows, [], 0.95, 10)
    assert result.headline() == "2 regressed, 2 missing, 1 improved, 3 ok, 1 info in 9 comparisons"
    assert result.regressed  # today's exit rule: a regressed, missing or failed row fails
    assert Comparison("a", "b", rows[rows["verdict"].isin(["ok", "improved"])], [], 0.95, 10).regressed is False


def test_suites_and_run_ids_in_one_store(tmp_path, capsys):
    path = tmp_path / "one.sqlite"
    _fill(path, suite="before")
    _fill(path, suite="after", t_noise=0.5)
    assert main(["compare", "--store", str(path), "before", "before"]) == 0
    capsys.readouterr()
    assert main(["compare", "--store", str(path), "before", "after"]) == 1
    capsys.readouterr()
    with ResultStore(path) as store:
        runs = store.runs()
    first, last = (str(int(x)) for x in runs["run_id"].iloc[[0, -1]])
    assert main(["compare", "--store", str(path), first, last, "--json"]) == 1
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert rows[0]["method"] == "ace->egfs" and rows[0]["scene"] == "synthetic-outdoor->synthetic-indoor"
    # different scenes: the queries differ, so the bootstrap is unpaired
    assert any("unpaired" in r["basis"] for r in rows if r["figure"] == "median_t_cm")
    assert main(["compare", "--store", str(path), "before", "nosuch"]) == 2
    assert "no runs of suite 'nosuch'" in capsys.readouterr().err
    assert main(["compare", str(tmp_path / "a.sqlite"), str(path)]) == 2
    assert main(["compare", "--store", str(path), "before", "after", "--confidence", "1.5"]) == 2
    assert main(["compare", "--store", str(path), "before", "after", "--resamples", "10"]) == 2


def test_run_stored_without_queries_is_judged_by_tolerance_only(tmp_path):
    paths = []
    for name, median in (("a", 10.0), ("b", 30.0)):
        path = tmp_path / f"{name}.sqlite"
        with ResultStore(path) as store:
            store.record(make_run(), None, {"median_t_cm": median, "recall_5cm_5deg_pct": 50.0})
        paths.append(path)
    result = compare_stores(*paths)
    row = result.rows[result.rows["figure"] == "median_t_cm"].iloc[0]
    assert row["verdict"] == "regressed" and row["basis"] == "tolerance only: no per-query errors"
    assert math.isnan(row["ci_low"])


# -- the rules -------------------------------------------------------------------------------------------


def test_judge_rules():
    rel = Rule("m", "lower", "rel", 0.10, floor=0.1)
    assert judge(10.0, 10.9, rel) == "ok"  # tolerance only: 9 % worse
    assert judge(10.0, 11.5, rel) == "regressed"
    assert judge(10.0, 8.5, rel) == "improved"
    assert judge(0.0, 0.05, rel) == "ok" and judge(0.0, 0.2, rel) == "regressed"  # the floor
    assert judge(10.0, math.inf, rel) == "regressed"  # a median that became a failure
    assert judge(math.inf, math.inf, rel) == "ok"
    assert judge(math.inf, 5.0, rel) == "improved"
    # with an interval of NEW - BASE
    assert judge(10.0, 12.0, rel, (0.5, 3.5)) == "regressed"
    assert judge(10.0, 12.0, rel, (-0.5, 3.5)) == "inconclusive"  # worse beyond tolerance, CI holds 0
    assert judge(10.0, 10.2, rel, (-0.5, 0.9)) == "ok"  # a 10 % regression is ruled out
    assert judge(10.0, 10.2, rel, (-0.5, 1.5)) == "inconclusive"  # it is not
    assert judge(10.0, 8.0, rel, (-3.0, -0.5)) == "improved"
    assert judge(10.0, 8.0, rel, (-3.0, 0.5)) == "ok"
    recall = Rule("r", "higher", "abs", 2.0)
    assert judge(60.0, 55.0, recall, (-8.0, -2.5)) == "regressed"
    assert judge(60.0, 61.0, recall, (-1.5, 3.0)) == "ok"
    assert judge(60.0, 61.0, recall, (-2.5, 3.0)) == "inconclusive"
    higher_ratio = Rule("x", "higher", "ratio", 1.2)
    assert judge(100.0, 90.0, higher_ratio) == "ok"
    assert judge(100.0, 80.0, higher_ratio) == "regressed"
    assert judge(100.0, 0.0, higher_ratio) == "regressed"
    assert judge(100.0, 130.0, higher_ratio) == "improved"
    assert judge(1.0, 2.0, None) == "info"
    with pytest.raises(Exception, match="bad tolerance"):
        Rule("x", "lower", "ratio", 0.5)


def test_seeds_to_settle_scales_with_the_interval():
    rel = Rule("m", "lower", "rel", 0.10)
    # looks fine (+0.2 on 10), interval reaches +1.8 past the +1.0 allowed: half-width 1.6, room 0.8
    assert seeds_to_settle(10.0, 10.2, rel, (-1.4, 1.8), n_seeds=1) == 4
    assert seeds_to_settle(10.0, 10.2, rel, (-1.4, 1.8), n_seeds=3) == 12
    # looks like a regression (+2 on 10) that the interval does not establish: half-width 2.5, room 2
    assert seeds_to_settle(10.0, 12.0, rel, (-0.5, 4.0), n_seeds=1) == 2
    assert seeds_to_settle(10.0, 11.0, rel, (-0.5, 2.0), n_seeds=1) is None  # on the tolerance


def test_registered_rule_for_bench_figures(tmp_path):
    """A figure `scrbench bench` stores (any numeric summary key) is compared by its rule."""
    rules = default_rules()
    assert next(r for r in rules if r.pattern == "*_s").better == "lower"
    register_rule(Rule("score_1m_s", "lower", "ratio", 1.1, per_host=True))
    try:
        paths = []
        for name, seconds in (("a", 0.20), ("b", 0.25)):
            path = tmp_path / f"{name}.sqlite"
            with ResultStore(path) as store:
                store.record(make_run(method="bench", scene="cpu", suite="bench", mapping_s=None, model_bytes=None),
                             None, {"score_1m_s": seconds, "trainer_vs_bare_ratio": 0.95})
            paths.append(path)
        result = compare_stores(*paths)
        row = result.rows[result.rows["figure"] == "score_1m_s"].iloc[0]
        assert row["verdict"] == "regressed" and row["tolerance"] == "x1.1"
        ratio_row = result.rows[result.rows["figure"] == "trainer_vs_bare_ratio"].iloc[0]
        assert ratio_row["verdict"] == "ok"
    finally:
        COMPARE_RULES.unregister("score_1m_s")


def test_interval_keys_are_not_compared_as_figures(tmp_path):
    path = tmp_path / "s.sqlite"
    res = make_results(n=40)
    with ResultStore(path) as store:
        store.record(make_run(suite="a"), res, summarize_with_ci(*res.errors(), res.seconds, n_resamples=1000))
        store.record(make_run(suite="b"), res, summarize_with_ci(*res.errors(), res.seconds, n_resamples=1000))
    figures = set(compare_in_store(path, "a", "b", **FAST).rows["figure"])
    assert "median_t_cm" in figures
    assert not any(f.endswith(("_ci_low", "_ci_high")) or f in ("ci_level", "ci_resamples") for f in figures)
