"""Scoring: errors, upper median, strict recalls, failures, the typed record (docs/scoring.md conventions)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from scrbench.benchmark.scoring import (
    THRESHOLDS,
    QueryResults,
    Threshold,
    get_thresholds,
    pose_errors,
    register_threshold,
    summarize,
    upper_median,
)
from scrbench.errors import ScrbenchError

quats = st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4).filter(
    lambda q: np.linalg.norm(q) > 0.1)
vecs = st.lists(st.floats(-100, 100, allow_nan=False), min_size=3, max_size=3)


def pose(q, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(np.asarray(q) / np.linalg.norm(q)).as_matrix()
    T[:3, 3] = t
    return T


@settings(max_examples=150, deadline=None)
@given(quats, vecs, quats, vecs, quats, vecs)
def test_invariant_to_a_common_rigid_transform(q1, t1, q2, t2, qw, tw):
    est, gt, W = pose(q1, t1), pose(q2, t2), pose(qw, tw)
    t_a, r_a = pose_errors(est[None], gt[None])
    t_b, r_b = pose_errors((W @ est)[None], (W @ gt)[None])  # same world change applied to both
    assert t_b[0] == pytest.approx(t_a[0], abs=1e-9 * (1 + t_a[0]) + 1e-6)
    assert r_b[0] == pytest.approx(r_a[0], abs=1e-6)


@settings(max_examples=150, deadline=None)
@given(quats, vecs, quats, vecs)
def test_symmetric_and_in_range(q1, t1, q2, t2):
    a, b = pose(q1, t1), pose(q2, t2)
    t_ab, r_ab = pose_errors(a[None], b[None])
    t_ba, r_ba = pose_errors(b[None], a[None])
    assert t_ab[0] == pytest.approx(t_ba[0], rel=1e-12)
    assert r_ab[0] == pytest.approx(r_ba[0], abs=1e-9)
    assert 0.0 <= r_ab[0] <= 180.0 and np.isfinite(r_ab[0])


@settings(max_examples=150, deadline=None)
@given(quats, vecs, st.floats(0, 180), st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(
    lambda v: np.linalg.norm(v) > 0.1))
def test_known_angle(qg, tg, angle_deg, axis):
    gt = pose(qg, tg)
    delta = Rotation.from_rotvec(np.radians(angle_deg) * np.asarray(axis) / np.linalg.norm(axis)).as_matrix()
    est = gt.copy()
    est[:3, :3] = delta @ gt[:3, :3]
    est[:3, 3] += [0.3, 0.0, -0.4]
    t, r = pose_errors(est[None], gt[None])
    assert r[0] == pytest.approx(angle_deg, abs=1e-6)
    assert t[0] == pytest.approx(0.5, abs=1e-9)


@pytest.mark.parametrize("angle_deg", [0.0, 1e-9, 1e-7, 1e-5, 1e-3, 0.1])
def test_near_identity_is_accurate(angle_deg):
    # arccos((trace - 1) / 2) loses everything below ~1e-6 deg and can give NaN; atan2 does not.
    R = Rotation.from_rotvec([0, 0, np.radians(angle_deg)]).as_matrix()
    est, gt = np.eye(4), np.eye(4)
    est[:3, :3] = R
    _, r = pose_errors(est[None], gt[None])
    assert not np.isnan(r[0])
    assert r[0] == pytest.approx(angle_deg, rel=1e-6, abs=1e-12)


def test_rounding_past_one_gives_no_nan():
    est = np.tile(np.eye(4), (3, 1, 1))
    est[0, :3, :3] *= 1 + 1e-12  # trace slightly above 3
    est[1, :3, :3] = np.diag([1.0, -1.0, -1.0]) * (1 + 1e-12)  # 180 deg, trace slightly below -1
    _, r = pose_errors(est, np.tile(np.eye(4), (3, 1, 1)))
    assert np.isfinite(r).all()
    assert r[1] == pytest.approx(180.0, abs=1e-6)


def test_matches_scipy_rotation_magnitude():
    n = 2000
    gt = np.tile(np.eye(4), (n, 1, 1))
    est = gt.copy()
    gt[:, :3, :3] = Rotation.random(n, random_state=3).as_matrix()
    est[:, :3, :3] = Rotation.random(n, random_state=4).as_matrix()
    _, r = pose_errors(est, gt)
    delta = Rotation.from_matrix(est[:, :3, :3]) * Rotation.from_matrix(gt[:, :3, :3]).inv()
    expected = np.degrees(delta.magnitude())
    np.testing.assert_allclose(r, expected, atol=1e-9)


def test_failed_rows_are_infinite():
    gt = np.tile(np.eye(4), (3, 1, 1))
    est = gt.copy()
    est[1] = np.nan
    est[2, 0, 3] = np.inf
    t, r = pose_errors(est, gt)
    assert t.tolist() == [0.0, np.inf, np.inf] and r.tolist() == [0.0, np.inf, np.inf]


def test_translation_is_between_camera_centres():
    gt = np.eye(4)
    est = np.eye(4)
    est[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()  # rotation alone moves no centre
    est[:3, 3] = [0.03, 0.04, 0.0]
    t, r = pose_errors(est[None], gt[None])
    assert t[0] == pytest.approx(0.05) and r[0] == pytest.approx(90.0)


def test_upper_median():
    assert upper_median(np.array([3.0, 1.0, 2.0, 4.0])) == 3.0  # sorted[4 // 2], not 2.5
    assert upper_median(np.array([5.0])) == 5.0
    assert upper_median(np.array([1.0, np.inf, np.inf])) == np.inf
    assert upper_median(np.array([1.0, 2.0, np.nan])) == 2.0  # NaN sorts as +inf
    assert np.isnan(upper_median(np.array([])))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(0, 1e6, allow_nan=False), min_size=1, max_size=50))
def test_upper_median_matches_definition(values):
    assert upper_median(np.array(values)) == sorted(values)[len(values) // 2]


def test_recall_is_strict_and_failures_fail():
    t = np.array([0.05, 0.0499, 0.01, np.inf, 0.02])
    r = np.array([1.0, 1.0, 5.0, np.inf, 4.999])
    s = summarize(t, r, query_seconds=np.array([1, 2, 3, 4, 5.0]))
    # 5cm/5deg: only rows 1 and 4 (row 0 is on the t limit, row 2 on the r limit, row 3 failed)
    assert s["recall_5cm_5deg_pct"] == pytest.approx(40.0)
    assert s["recall_10cm_5deg_pct"] == pytest.approx(60.0)
    assert s["recall_5m_10deg_pct"] == pytest.approx(80.0)
    assert s["n_queries"] == 5 and s["localized_pct"] == pytest.approx(80.0)
    assert s["median_t_cm"] == pytest.approx(4.99) and s["median_r_deg"] == pytest.approx(4.999)  # sorted[2]
    assert s["mean_query_s"] == pytest.approx(3.0)
    assert set(s) >= {f"recall_{name}_pct" for name in THRESHOLDS}


def test_mostly_failed_run_has_infinite_median():
    s = summarize(np.array([0.01, np.inf, np.inf]), np.array([0.1, np.inf, np.inf]))
    assert s["median_t_cm"] == np.inf and s["localized_pct"] == pytest.approx(100 / 3)
    assert np.isnan(s["mean_query_s"])


def test_threshold_registry():
    assert [th.name for th in get_thresholds()][:7] == [
        "10cm_5deg", "5cm_5deg", "2cm_2deg", "1cm_1deg", "25cm_2deg", "50cm_5deg", "5m_10deg"]
    assert THRESHOLDS.get("5m_10deg") == Threshold("5m_10deg", 5.0, 10.0)
    th = register_threshold("3cm_3deg_test", 0.03, 3.0)
    try:
        assert register_threshold("3cm_3deg_test", 0.03, 3.0) is not None  # idempotent
        with pytest.raises(ScrbenchError, match="already registered"):
            register_threshold("3cm_3deg_test", 0.04, 3.0)
        s = summarize(np.array([0.02, 0.035]), np.array([1.0, 1.0]), thresholds=["3cm_3deg_test", th])
        assert s["recall_3cm_3deg_test_pct"] == pytest.approx(50.0)
        assert "recall_5cm_5deg_pct" not in s
    finally:
        THRESHOLDS.unregister("3cm_3deg_test")
    with pytest.raises(ScrbenchError, match="unknown threshold"):
        get_thresholds(["nope"])
    with pytest.raises(ScrbenchError, match="positive"):
        register_threshold("bad", -1, 2)


def _gt(n):
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, :3, 3] = np.arange(3 * n).reshape(n, 3)
    return gt


def test_query_results_checks():
    n = 4
    ok = dict(frame_ids=list("abcd"), est_c2w=_gt(n), gt_c2w=_gt(n), inliers=np.arange(n),
              seconds=np.ones(n))
    res = QueryResults(**ok)
    assert len(res) == 4 and res.summary()["median_t_cm"] == 0.0
    QueryResults(**{**ok, "inliers": np.arange(n, dtype=float)})  # integral floats are accepted
    bad_cases = [
        ({"frame_ids": list("abc")}, "4 rows in est_c2w|3 frame ids"),
        ({"frame_ids": list("abca")}, "duplicate frame id 'a'"),
        ({"est_c2w": _gt(n)[:, :3]}, r"shape \(N, 4, 4\)"),
        ({"inliers": np.full(n, 0.5)}, "integer"),
        ({"seconds": np.ones(3)}, "3 rows in seconds"),
        ({"seconds": np.array(["x"] * n)}, "numeric"),
        ({"gt_c2w": _gt(n) * 2}, "not a rigid transform"),
        ({"gt_c2w": np.where(np.eye(4, dtype=bool), np.nan, _gt(n))}, "not finite"),
    ]
    for change, message in bad_cases:
        with pytest.raises(ScrbenchError, match=message):
            QueryResults(**{**ok, **change})
    partial = _gt(n)
    partial[2, 0, 0] = np.nan
    with pytest.raises(ScrbenchError, match="partly NaN"):
        QueryResults(**{**ok, "est_c2w": partial})
    reflected = _gt(n)
    reflected[1, :3, :3] = np.diag([1.0, 1.0, -1.0])
    with pytest.raises(ScrbenchError, match="det = -1"):
        QueryResults(**{**ok, "gt_c2w": reflected})


def test_from_estimates_matches_by_id_and_missing_fail():
    class E:
        def __init__(self, frame_id, T, inliers=10, seconds=0.5):
            self.frame_id, self.cam_to_world, self.inliers, self.seconds = frame_id, T, inliers, seconds

    gt = _gt(3)
    res = QueryResults.from_estimates(["a", "b", "c"], gt, [E("c", gt[2]), E("a", None)])
    assert res.failed.tolist() == [True, True, False]
    assert res.inliers.tolist() == [10, 0, 10]
    with pytest.raises(ScrbenchError, match="unknown frame 'z'"):
        QueryResults.from_estimates(["a"], gt[:1], [E("z", None)])


def test_figures_become_json_values():
    """One conversion for every --json output of figures: NumPy scalars as numbers, inf/NaN as null."""
    import json

    from scrbench.jsonsafe import figure_value

    values = [np.float32(1.5), np.int64(3), float("inf"), np.float64("nan"), -np.inf, "ace", None, 2]
    assert [figure_value(v) for v in values] == [1.5, 3, None, None, None, "ace", None, 2]
    assert type(figure_value(np.int64(3))) is int
    json.dumps([figure_value(v) for v in values], allow_nan=False)
