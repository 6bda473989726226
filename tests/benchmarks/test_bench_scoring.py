"""Speed of scoring: 1,000,000 estimates (errors + summary with every threshold); target < 0.5 s."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from benchmark.scoring import pose_errors, summarize

N = 1_000_000


@pytest.fixture(scope="module")
def poses():
    rng = np.random.default_rng(0)
    gt = np.tile(np.eye(4), (N, 1, 1))
    gt[:, :3, :3] = Rotation.random(N, random_state=1).as_matrix()
    gt[:, :3, 3] = rng.normal(size=(N, 3)) * 10
    est = gt.copy()
    est[:, :3, 3] += rng.normal(scale=0.05, size=(N, 3))
    est[:, :3, :3] = Rotation.from_rotvec(rng.normal(scale=0.01, size=(N, 3))).as_matrix() @ gt[:, :3, :3]
    est[::20] = np.nan  # 5 % failures
    return est, gt


@pytest.mark.benchmark(group="scoring")
def test_score_1m_estimates(benchmark, poses):
    est, gt = poses

    def score():
        t, r = pose_errors(est, gt)
        return summarize(t, r, query_seconds=np.zeros(N))

    summary = benchmark(score)
    assert summary["n_queries"] == N
    assert summary["localized_pct"] == pytest.approx(95.0)
