"""The regime check (``methods.regime``, ``methods.common.convergence``) and its readers
(``benchmark.results.regime``): figures of small fabricated predictions with known answers, the
verdict, bad input, and what a stored record reads back as."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scrbench.benchmark.results.regime import (
    UNKNOWN,
    group_regime,
    group_text,
    pair_note,
    regime_text,
    run_budget,
    run_regime,
    table_budget_notes,
)
from scrbench.errors import ScrbenchError
from scrbench.methods.common.convergence import mapping_residuals
from scrbench.methods.profiles import get_profile
from scrbench.methods.regime import (
    INCOMPLETE,
    RegimeFigures,
    TrainingBudget,
    clamp_share,
    combine,
    combine_budgets,
    incomplete_record,
    judge,
    query_figures,
    regime_frames,
    regime_record,
    residual_figures,
)

PASSING = RegimeFigures(clamp_share_mid=0.6, clamp_share_end=0.2, mapping_median_px=6.0, mapping_median_cells=0.75,
                        mapping_inlier_share=0.5, mapping_valid_share=1.0)


def test_clamp_share_counts_valid_rows_strictly_inside_the_clamp():
    errors = np.array([1.0, 2.0, 30.0, 5.0, 10.0])
    valid = np.array([True, True, True, False, True])
    # rows 0 and 1 are valid and below 10; row 3 is inside but invalid; row 4 sits on the clamp
    assert clamp_share(errors, valid, 10.0) == pytest.approx(2 / 5)


def test_residual_figures_upper_median_cells_and_inlier_share():
    l1 = np.array([1.0, 2.0, 3.0, np.inf, 5.0])
    l2 = np.array([1.0, 2.0, 2.5, np.inf, 4.9])
    figures = residual_figures(l1, l2, threshold_px=2.5, stride=8)
    assert figures["mapping_median_px"] == 3.0  # sorted 1, 2, 3, 5, inf: element 5 // 2
    assert figures["mapping_median_cells"] == pytest.approx(3.0 / 8)
    assert figures["mapping_inlier_share"] == pytest.approx(2 / 5)  # strictly within 2.5 px
    assert figures["mapping_valid_share"] == pytest.approx(4 / 5)
    assert figures["mapping_cells"] == 5
    # more than half invalid: the median is infinite
    assert math.isinf(residual_figures(np.array([1.0, np.inf, np.nan]), np.zeros(3), 1.0, 8)["mapping_median_px"])


def test_mapping_residuals_of_fabricated_predictions():
    profile = get_profile("paper")  # 480 px: the validity limit is ACE's own 1000 px
    K = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])
    pose = np.eye(4)  # the camera at the origin, looking down +z
    pixels = np.array([[60.0, 50.0], [50.0, 50.0], [40.0, 40.0]])
    # cell 0: its point reprojects at (63, 54): L1 7, Euclidean 5; cell 1: exact; cell 2: behind the camera
    coords = np.array([[1.3, 0.4, 10.0], [0.0, 0.0, 5.0], [-0.1, -0.1, -1.0]])
    l1, l2 = mapping_residuals(coords, pixels, pose, K, profile)
    assert l1[:2] == pytest.approx([7.0, 0.0], abs=1e-4) and l2[:2] == pytest.approx([5.0, 0.0], abs=1e-4)
    assert math.isinf(l1[2]) and math.isinf(l2[2])


def test_judge_names_every_failed_check_and_the_missing_ones():
    assert judge(PASSING) == (True, [], [])
    bad = RegimeFigures(clamp_share_mid=0.5, mapping_median_px=9.0, mapping_median_cells=1.125,
                        mapping_inlier_share=0.29)
    ok, failed, missing = judge(bad)  # 50 % is not more than half
    assert not ok and failed == ["clamp_mid", "mapping_median", "mapping_inliers"] and missing == []
    ok, failed, missing = judge(RegimeFigures(mapping_median_cells=0.5, mapping_inlier_share=0.9))
    assert not ok and failed == missing == ["clamp_mid"]


def test_an_ensemble_is_as_good_as_its_worst_head():
    worse = RegimeFigures(clamp_share_mid=0.9, clamp_share_end=0.1, mapping_median_px=12.0,
                          mapping_median_cells=1.5, mapping_inlier_share=0.6, mapping_valid_share=0.9,
                          mapping_images=8, mapping_cells=100)
    both = combine([PASSING, worse])
    assert (both.clamp_share_mid, both.clamp_share_end, both.mapping_median_cells, both.mapping_inlier_share) \
        == (0.6, 0.1, 1.5, 0.5)
    assert both.heads == 2 and both.mapping_images == 8
    assert judge(both)[1] == ["mapping_median"]
    assert combine([PASSING, RegimeFigures()]).clamp_share_mid is None


@pytest.mark.parametrize("field, value", [("clamp_share_mid", 1.5), ("mapping_inlier_share", -0.1),
                                          ("mapping_median_px", -1.0), ("mapping_median_cells", math.nan),
                                          ("clamp_share_end", "half"), ("mapping_valid_share", True)])
def test_bad_figures_are_refused_naming_the_figure(field, value):
    with pytest.raises(ScrbenchError, match=field):
        RegimeFigures(**{field: value})


def test_bad_figure_inputs_are_refused():
    with pytest.raises(ScrbenchError, match="3 errors for 2"):
        clamp_share(np.zeros(3), np.zeros(2, bool), 1.0)
    with pytest.raises(ScrbenchError, match="no rows"):
        clamp_share(np.zeros(0), np.zeros(0, bool), 1.0)
    with pytest.raises(ScrbenchError, match="no cells"):
        residual_figures(np.zeros(0), np.zeros(0), 1.0, 8)
    with pytest.raises(ScrbenchError, match="stride 0"):
        residual_figures(np.zeros(2), np.zeros(2), 1.0, 0)


def test_records_ok_out_unknown_and_incomplete():
    query = query_figures([5, 1, 9], [1.0, 6.0, math.inf])
    assert query == {"median_inliers": 5.0, "within_5deg_pct": pytest.approx(100 / 3)}
    record = regime_record(PASSING, query=query)
    assert record["ok"] is True and record["failed"] == [] and record["query"]["median_inliers"] == 5.0
    assert record["checks"]["clamp_mid"] == "clamp_share_mid > 0.5"
    unknown = regime_record(None, "method 'x' reports none")
    assert unknown["ok"] is None and "reports none" in unknown["note"]
    infinite = regime_record(RegimeFigures(clamp_share_mid=0.9, mapping_median_px=math.inf,
                                           mapping_median_cells=math.inf, mapping_inlier_share=0.1))
    assert infinite["ok"] is False and infinite["mapping_median_px"] is None and "infinite" in infinite["note"]
    failed = incomplete_record("the run failed before it was scored (boom)", PASSING)
    assert failed["ok"] is False and failed["failed"] == [INCOMPLETE] and failed["clamp_share_mid"] == 0.6
    assert incomplete_record("killed")["failed"] == [INCOMPLETE]


def test_readers_treat_missing_and_malformed_records_as_unknown():
    for extra in ({}, {"regime": "yes"}, {"regime": {"ok": "true"}}, "not json", None):
        assert run_regime(extra)["ok"] is None
        assert regime_text(run_regime(extra)) == UNKNOWN
    stored = {"extra": '{"regime": {"ok": false, "failed": ["clamp_mid"], "note": ""}}'}
    assert regime_text(run_regime(stored)) == "out (clamp_mid)"
    summary = group_regime([stored, {}, {"extra": {"regime": {"ok": True, "failed": []}}}])
    assert summary == {"out": 1, "unknown": 1, "n": 3, "failed": ["clamp_mid"]}
    assert group_text(summary) == "out of regime in 1/3 runs (clamp_mid); regime unknown in 1/3 runs"
    assert run_budget({"budget": {"epochs": 3}}) is None
    failed = run_regime({"status": "failed", "extra": {"traceback": "..."}})  # a failed run stored before
    assert failed["ok"] is False and failed["failed"] == [INCOMPLETE]


def _budget(schedule: str, epochs: int, steps: int, heads: int = 1) -> dict:
    return TrainingBudget(schedule, epochs, steps, heads, steps * 2048 / 60, 1.0, 2048, 60_000).as_dict()


def test_budget_pairs_in_and_out_of_the_papers_ratio():
    assert pair_note(_budget("ace", 16, 464), _budget("egfs", 20, 580)) is None
    assert pair_note(_budget("ace", 100, 2900), _budget("egfs", 120, 3480)) is None  # 1.20: within 5 %
    note = pair_note(_budget("ace", 40, 1160), _budget("egfs", 20, 580))
    assert "20 : 40 (0.50), not the paper's 20 : 16 (1.25)" in note
    assert pair_note(_budget("ace", 20, 580), _budget("ace", 20, 580, heads=4)) is None  # a quad head is one head
    assert "budgets differ" in pair_note(_budget("ace", 20, 580), _budget("ace", 40, 1160))
    assert pair_note(_budget("ace", 20, 580), None) is None


def test_ensemble_budget_counts_heads_and_keeps_per_head_steps():
    head = TrainingBudget("egfs", 20, 580, 1, 19_797.0, 1.0, 2048, 60_000)
    two = combine_budgets([head, TrainingBudget("egfs", 20, 580, 1, 39_594.0, 2.0, 2048, 60_000)])
    assert (two.heads, two.steps_per_head, two.presentations_per_frame) == (2, 580, pytest.approx(29_695.5))


def test_table_notes_say_an_override_set_one_schedule_alone():
    def run(budget, epochs):
        return {"extra": {"budget": budget}, "profile": "quick+custom",
                "config": {"config": {"profile": {"epochs": epochs, "egfs_epochs": 20}}}}

    notes = table_budget_notes([run(_budget("ace", 40, 1160), 40), run(_budget("egfs", 20, 580), 40)])
    assert "ACE-schedule rows: 40 epochs, 1160 steps per head" in notes
    assert any("not the paper's 20 : 16" in n for n in notes)
    assert any("override of epochs sets the ACE schedule's budget alone" in n for n in notes)


def test_regime_frames_are_evenly_spaced_and_deterministic():
    assert regime_frames(3) == [0, 1, 2]
    assert regime_frames(60) == regime_frames(60) == [0, 4, 8, 12, 16, 20, 24, 28, 31, 35, 39, 43, 47, 51, 55, 59]
    assert regime_frames(0) == []


def test_the_readers_spell_incomplete_as_the_runner_writes_it():
    from scrbench.benchmark.results import regime as readers

    assert readers.INCOMPLETE == INCOMPLETE
