"""Baselines: a suite's runs as a small JSON file that round-trips, is read as the BASE side of a compare,
and gates: the same errors pass, other draws of the same error model pass, errors 1.5x larger fail.

The runs here are stored error sets (``helpers.errors.ErrorModel``: per-query difficulty shared by
every run of a scene, a log-normal draw per run, a scale offset per seed), so every case takes
milliseconds; the end-to-end gate, which maps heads, is in ``test_gate.py``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from helpers.errors import ErrorModel, results_with_errors
from helpers.store import make_run

from scrbench.benchmark.cli import main
from scrbench.benchmark.results.baseline import (
    FORMAT,
    baseline_document,
    is_baseline_file,
    read_baseline,
    write_baseline,
)
from scrbench.benchmark.results.compare import compare_sides, default_rules, load_baseline_side, load_side
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.bootstrap import summarize_with_ci
from scrbench.benchmark.suites import Suite
from scrbench.errors import DataError, ScrbenchError

SUITE = Suite(name="gt", methods=("ace", "egfs"), scenes=("room", "street"), profile="quick", seeds=(0, 1, 2, 3))
KEYS = [("ace", "room"), ("ace", "street"), ("egfs", "room"), ("egfs", "street")]
N_QUERIES = 40


def _draw(method: str, scene: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """One seed's errors: each (method, scene) has its own scale, and its scene its own difficulties."""
    k = KEYS.index((method, scene))
    model = ErrorModel(n_queries=N_QUERIES, scale_t_m=0.2 * (1 + k), scale_r_deg=2.0 + k, seed_sd=0.15, fail_p=0.05)
    return model.run(model.difficulty(SUITE.scenes.index(scene)), np.random.default_rng([k, seed]))


def _fill(path, seeds=(0, 1, 2, 3), factor=1.0, draw_offset=0, suite="gt", host="testhost"):
    """One run per key and seed; ``factor`` scales every error (a degradation); ``draw_offset`` picks
    other random draws (other seeds) of the same error model."""
    with ResultStore(path) as store:
        for method, scene in KEYS:
            for seed in seeds:
                t, r = _draw(method, scene, seed + draw_offset)
                res = results_with_errors(factor * t, factor * r, seed=seed)
                store.record(make_run(method=method, scene=scene, seed=seed, suite=suite, host=host),
                             res, summarize_with_ci(*res.errors(), res.seconds, n_resamples=1000))
    return path


@pytest.fixture
def base_store(tmp_path):
    return _fill(tmp_path / "base.sqlite")


@pytest.fixture
def baseline(base_store, tmp_path):
    with ResultStore(base_store) as db:
        doc = baseline_document(db, SUITE, reason="first baseline", absent=["kitti:seq1"])
    return write_baseline(doc, tmp_path / "baselines" / "gt.json")


def test_the_file_is_small_text_with_one_line_per_run_and_its_provenance(baseline):
    text = baseline.read_text()
    lines = text.splitlines()
    run_lines = [line for line in lines if line.startswith('  {"method": ')]
    assert len(run_lines) == len(KEYS) * 4
    doc = json.loads(text)
    assert doc["format"] == FORMAT and doc["suite"]["name"] == "gt" and doc["suite"]["seeds"] == [0, 1, 2, 3]
    (update,) = doc["updates"]
    assert update["reason"] == "first baseline" and update["version"]
    assert {"date", "commit", "dirty", "host"} <= set(update)
    assert doc["absent_scenes"] == ["kitti:seq1"]
    run = doc["runs"][0]
    assert {"method", "scene", "seed", "config_hash", "host", "harness", "summary", "queries"} <= set(run)
    assert len(run["queries"]["t_err_m"]) == N_QUERIES
    assert "Infinity" not in text and "NaN" not in text  # plain JSON


def test_round_trip_keeps_every_figure_and_error(base_store, baseline):
    with ResultStore(base_store) as db:
        store_side = load_side(db, suite="gt")
    file_side = load_baseline_side(baseline, suite="gt")
    assert len(file_side.runs) == len(store_side.runs)
    key = ["method", "scene", "seed"]
    a = store_side.runs.sort_values(key).reset_index(drop=True)
    b = file_side.runs.sort_values(key).reset_index(drop=True)
    for figure in store_side.figures():
        np.testing.assert_array_equal(a[figure].to_numpy(float), b[figure].to_numpy(float), err_msg=figure)
    for ra, rb in zip(a["run_id"], b["run_id"], strict=True):
        qa, qb = store_side.errors[int(ra)], file_side.errors[int(rb)]
        assert list(qa["frame_id"]) == list(qb["frame_id"])
        np.testing.assert_array_equal(qa["t_err_m"].to_numpy(), qb["t_err_m"].to_numpy())  # inf kept
        np.testing.assert_array_equal(qa["r_err_deg"].to_numpy(), qb["r_err_deg"].to_numpy())
    assert any(np.isinf(q["t_err_m"]).any() for q in file_side.errors.values()), "no failed query round-tripped"
    result = compare_sides(file_side, store_side, default_rules(timing=False), n_resamples=1000)
    assert not result.regressed and (result.rows["delta"] == 0).all()


def test_an_update_appends_its_reason(base_store, baseline):
    previous = read_baseline(baseline).document
    with ResultStore(base_store) as db:
        doc = baseline_document(db, SUITE, reason="a new pose solver", previous=previous)
        with pytest.raises(ScrbenchError, match="needs a --reason"):
            baseline_document(db, SUITE, reason="  ")
        with pytest.raises(ScrbenchError, match=r"no done runs of suite 'gt' \(methods ace, seeds 9\)"):
            baseline_document(db, Suite(name="gt", methods=("ace",), scenes=("room",), seeds=(9,)), reason="x")
        with pytest.raises(ScrbenchError, match="no done runs of suite 'other'"):
            baseline_document(db, Suite(name="other", methods=("ace",), scenes=("room",)), reason="x")
    write_baseline(doc, baseline)
    assert [u["reason"] for u in read_baseline(baseline).updates] == ["first baseline", "a new pose solver"]


def test_compare_takes_a_baseline_as_base(baseline, tmp_path, capsys):
    same = _fill(tmp_path / "same.sqlite")
    assert main(["compare", str(baseline), str(same), "--suite", "gt", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["base"].endswith("(baseline of suite gt)") and not doc["regressed"]
    worse = _fill(tmp_path / "worse.sqlite", factor=3.0)
    assert main(["compare", str(baseline), str(worse), "--suite", "gt", "--no-timing"]) == 1
    out = capsys.readouterr().out
    assert "**regressed**" in out and "baseline of suite gt" in out
    assert main(["compare", str(baseline), str(same), "--suite", "other"]) == 2
    assert "a baseline of suite 'gt', not 'other'" in capsys.readouterr().err


def test_the_gate_passes_other_draws_and_fails_a_one_and_a_half_fold_degradation(baseline, tmp_path):
    """The statistics of the gate on known answers: four seeds per side, 40 queries per run."""
    base = load_baseline_side(baseline, suite="gt")
    rules = default_rules(timing=False)

    def verdicts(path):
        with ResultStore(path) as db:
            result = compare_sides(base, load_side(db, suite="gt"), rules, n_resamples=1000)
        return result

    other = verdicts(_fill(tmp_path / "other.sqlite", draw_offset=100))
    assert not other.regressed, other.to_markdown(only_changes=True)
    degraded = verdicts(_fill(tmp_path / "degraded.sqlite", factor=1.5))
    regressed = degraded.regressions
    assert degraded.regressed
    assert set(regressed["figure"]) >= {"median_t_cm"}
    assert len(set(zip(regressed["method"], regressed["scene"], strict=True))) >= 3, degraded.to_markdown()


def test_baseline_commands(base_store, tmp_path, capsys):
    suite = tmp_path / "gt.toml"
    suite.write_text('name = "gt"\nmethods = ["ace", "egfs"]\nscenes = ["room", "street"]\nseeds = 4\n')
    out = tmp_path / "b" / "gt.json"
    args = ["--suite", str(suite), "--file", str(out)]
    assert main(["baseline", "update", "--store", str(base_store), "--reason", "first", *args]) == 0
    assert "reason: first" in capsys.readouterr().out
    assert is_baseline_file(out) and not is_baseline_file(base_store)
    assert main(["baseline", "check", "--store", str(base_store), *args]) == 0
    captured = capsys.readouterr()
    assert "**pass**" in captured.out and "gate passed" in captured.err
    worse = _fill(tmp_path / "worse.sqlite", factor=3.0)
    assert main(["baseline", "check", "--store", str(worse), *args]) == 1
    assert "gate FAILED" in capsys.readouterr().err
    assert main(["baseline", "update", "--store", str(base_store), *args]) == 2  # --reason is required
    capsys.readouterr()
    assert main(["baseline", "check", "--store", str(base_store), "--suite", str(suite), "--file",
                 str(tmp_path / "none.json")]) == 2
    assert "baseline not found" in capsys.readouterr().err


@pytest.mark.parametrize(("text", "match"), [
    ("{not json", "malformed JSON"),
    ('{"format": "something else"}', "not a baseline file"),
    (json.dumps({"format": FORMAT, "format_version": 99}), "newer than this"),
    (json.dumps({"format": FORMAT, "suite": {"name": "gt"}}), "malformed baseline: missing 'runs'"),
    (json.dumps({"format": FORMAT, "suite": {"name": "gt"}, "runs": [
        {"method": "ace", "scene": "room", "seed": 0, "summary": {},
         "queries": {"frame_id": ["a", "b"], "t_err_m": [0.1], "r_err_deg": [1.0, 2.0]}}]}),
     "2 frame ids, 1 translation and 2 rotation errors"),
])
def test_bad_baseline_files_are_one_line_errors(tmp_path, text, match):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(DataError, match=match) as info:
        read_baseline(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_infinite_summary_values_survive(tmp_path):
    t = np.full(10, np.inf)
    t[:3] = 0.1
    res = results_with_errors(t, np.where(np.isfinite(t), 1.0, np.inf), seed=0)
    summary = summarize_with_ci(*res.errors(), res.seconds, n_resamples=1000)
    assert math.isinf(summary["median_t_cm"])
    with ResultStore(tmp_path / "db.sqlite") as db:
        db.record(make_run(suite="gt", scene="room"), res, summary)
        doc = baseline_document(db, SUITE, reason="failing scene")
    assert doc["runs"][0]["summary"]["median_t_cm"] == "inf"
    back = read_baseline(write_baseline(doc, tmp_path / "b.json"))
    assert math.isinf(back.runs["median_t_cm"].iloc[0])


def test_power_on_known_answers(tmp_path):
    """``gate_power`` on runs of known spread: a tripling is caught in every trial, and two sets of
    random draws of the same model are rarely told apart."""
    from scrbench.benchmark.results.power import gate_power, seed_spread_table

    path = _fill(tmp_path / "many.sqlite", seeds=range(8))
    with ResultStore(path) as db:
        side = load_side(db, suite="gt", methods=["ace"])
    rules = default_rules(timing=False)
    tripled = gate_power(side, rules, n_new=3, n_base=3, factor=3.0, trials=3)
    assert list(tripled["regressed_share"]) == [1.0] * 3 and "median_t_cm" in tripled["figures_regressed"].iloc[0]
    same = gate_power(side, rules, n_new=3, n_base=3, factor=1.0, trials=6)
    assert same["regressed_share"].iloc[-1] <= 1 / 6
    others = gate_power(side, rules, n_new=3, factor=1.5, trials=2)  # BASE: all the other seeds
    assert set(others["n_base"]) == {5} and set(others["trials"]) == {2}
    with pytest.raises(ScrbenchError, match="has 8 seeds; 6 NEW and 3 BASE seeds need at least 9"):
        gate_power(side, rules, n_new=6, n_base=3)
    spread = seed_spread_table(side)
    assert set(spread["figure"]) == {"median_t_cm", "median_r_deg"} and (spread["n_seeds"] == 8).all()
    assert ((spread["cv"] > 0) & (spread["cv"] < 1)).all()


def test_a_run_without_a_backbone_is_written_with_null(tmp_path):
    """A method without a backbone (the reference rows) is stored with backbone NULL, read back as
    NaN: the baseline writes null there, not a NaN that its strict JSON refuses."""
    with ResultStore(tmp_path / "s.sqlite") as store:
        res = results_with_errors(np.full(5, 0.3), np.full(5, 2.0), seed=0)
        store.record(make_run(method="retrieval", scene="room", family="reference", backbone=None), res,
                     summarize_with_ci(*res.errors(), res.seconds, n_resamples=1000))
        doc = baseline_document(store, Suite(name="demo", methods=("retrieval",), scenes=("room",), seeds=(0,)),
                                reason="reference rows")
    path = write_baseline(doc, tmp_path / "b.json")
    (run,) = read_baseline(path).document["runs"]
    assert run["method"] == "retrieval" and run["backbone"] is None
