"""Builders shared by the store, tables, compare and plot tests (not a test module)."""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial.transform import Rotation

from scrbench.benchmark.results.store import RunRecord
from scrbench.benchmark.scoring.records import QueryResults


def make_results(n: int = 20, seed: int = 0, t_noise_m: float = 0.05, r_noise_deg: float = 1.0,
                 n_failed: int = 2) -> QueryResults:
    rng = np.random.default_rng(seed)
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    gt[:, :3, 3] = np.cumsum(rng.normal(size=(n, 3)), axis=0)
    est = gt.copy()
    est[:, :3, 3] += rng.normal(scale=t_noise_m, size=(n, 3))
    est[:, :3, :3] = Rotation.from_rotvec(np.radians(r_noise_deg) * rng.normal(size=(n, 3))).as_matrix() @ gt[:, :3, :3]
    est[:n_failed] = np.nan
    return QueryResults([f"q{i:04d}" for i in range(n)], est, gt, rng.integers(0, 500, n),
                        rng.uniform(0.01, 0.1, n))


def make_run(method: str = "ace", scene: str = "synthetic-outdoor", seed: int = 0, suite: str = "demo",
             status: str = "done", config_hash: str = "abc123", dataset: str = "synthetic",
             mapping_s: float | None = 120.0, model_bytes: int | None = 4 * 2**20, **kw) -> RunRecord:
    now = time.time()
    fields = dict(suite=suite, method=method, family=method.split("-")[0], config={"name": method, "lr": 5e-3},
                  config_hash=config_hash, scene=scene, dataset=dataset, seed=seed, profile="cpu",
                  code_version="0.1.0", device="cpu", host="testhost", backbone="xfeat", started_at=now - 10,
                  finished_at=now, status=status, error=None if status == "done" else "RuntimeError: boom",
                  mapping_s=mapping_s, model_bytes=model_bytes, scene_path=f"/data/{scene}")
    fields.update(kw)
    return RunRecord(**fields)
