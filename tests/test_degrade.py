"""The deliberate degradations of ``SCRBENCH_FAULT=degrade:...``: parsed strictly, exact where they
claim to be (errors scaled F-fold), the schedule halved, recorded with the run, never cached as real."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.store import make_results
from scipy.spatial.transform import Rotation

from scrbench.benchmark.execution.faults import Degradation, degradation, parse_degradation
from scrbench.benchmark.scoring.metrics import pose_errors
from scrbench.defaults import FAULT_ENV
from scrbench.errors import ScrbenchError
from scrbench.methods.base import Estimate
from scrbench.methods.profiles import get_profile


def test_parse():
    d = parse_degradation("degrade:iterations=0.5")
    assert (d.iterations, d.error, d.spec) == (0.5, 1.0, "degrade:iterations=0.5")
    d = parse_degradation("degrade:iterations=0.5, error=1.5")
    assert (d.iterations, d.error) == (0.5, 1.5)
    for bad, match in [("degrade:", "name a factor"), ("degrade:speed=2", "use degrade:iterations"),
                       ("degrade:error=abc", "must be a number"), ("degrade:error=0", "positive factor"),
                       ("degrade:iterations=-1", "positive factor"), ("degrade:error=inf", "positive factor")]:
        with pytest.raises(ScrbenchError, match=match):
            parse_degradation(bad)


def test_only_degrade_specs_are_degradations(monkeypatch):
    monkeypatch.delenv(FAULT_ENV, raising=False)
    assert degradation() is None
    monkeypatch.setenv(FAULT_ENV, "runner:localize@2")  # a kill point, not a degradation
    assert degradation() is None
    monkeypatch.setenv(FAULT_ENV, "degrade:error=2")
    assert degradation().error == 2.0


def test_errors_scale_exactly():
    res = make_results(n=30, seed=3, t_noise_m=0.2, r_noise_deg=5.0, n_failed=4)
    estimates = [Estimate(f, None if not np.isfinite(T).all() else T, 10, 0.1)
                 for f, T in zip(res.frame_ids, res.est_c2w, strict=True)]
    t0, r0 = pose_errors(res.est_c2w, res.gt_c2w)
    out = Degradation("degrade:error=1.5", error=1.5).estimates(estimates, res.gt_c2w)
    est = np.stack([np.full((4, 4), np.nan) if e.cam_to_world is None else e.cam_to_world for e in out])
    t1, r1 = pose_errors(est, res.gt_c2w)
    ok = np.isfinite(t0)
    assert (~ok).sum() == 4 and np.array_equal(np.isfinite(t1), ok)  # failed queries stay failed
    np.testing.assert_allclose(t1[ok], 1.5 * t0[ok], rtol=1e-9)
    np.testing.assert_allclose(r1[ok], 1.5 * r0[ok], rtol=1e-6)
    for e in out:  # still proper rigid poses
        if e.cam_to_world is not None:
            R = e.cam_to_world[:3, :3]
            np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
            assert np.linalg.det(R) == pytest.approx(1.0)
    assert [e.frame_id for e in out] == res.frame_ids
    assert Degradation("x").estimates(estimates, res.gt_c2w) == estimates  # a factor of 1 changes nothing


def test_rotation_only_error_scales():
    gt = np.eye(4)
    est = np.eye(4)
    est[:3, :3] = Rotation.from_euler("z", 10, degrees=True).as_matrix()
    out = Degradation("d", error=2.0).estimates([Estimate("a", est)], gt[None])
    _, r = pose_errors(out[0].cam_to_world[None], gt[None])
    assert r[0] == pytest.approx(20.0)


def test_schedule_is_halved():
    quick = get_profile("quick")
    halved = Degradation("d", iterations=0.5).profile(quick)
    assert (halved.epochs, halved.egfs_epochs) == (quick.epochs // 2, quick.egfs_epochs // 2)
    assert halved.name == "quick+degraded" and halved.head_width == quick.head_width
    assert Degradation("d", iterations=0.01).profile(quick).epochs == 1  # never zero epochs
    assert Degradation("d", error=2.0).profile(quick) is quick
