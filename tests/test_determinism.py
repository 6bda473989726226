"""Determinism: the same seed and configuration on CPU gives identical estimates.

Fast: ACE's own map/localize (buffer, augmentation, head, trainer, RANSAC) with the tests' stand-in
backbone, twice from fresh method objects: every estimate agrees bit for bit; another seed differs,
which shows the seed reaches training (otherwise "identical" would prove nothing).

Slow: the real ACE (XFeat backbone) with a tiny profile on a tiny synthetic scene through
``scrbench run``, twice, each into its own store and output folder (nothing shared but the inputs),
in this process and across two fresh processes; poses and inlier counts compared exactly.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from helpers.cli import run_cli
from helpers.profiles import TINY as TINY_PROFILE
from helpers.profiles import tiny_overrides_toml

from scrbench.benchmark.cli import main
from scrbench.datasets import synthetic

REPO = Path(__file__).resolve().parents[1]
TINY = tiny_overrides_toml(buffer_size=4000, samples_per_image=400, batch_size=1000)



@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    cfg = synthetic.SyntheticConfig(width=64, height=48, n_mapping=12, n_query=4)
    return Path(synthetic.generate_scene("outdoor", tmp_path_factory.mktemp("scene") / "outdoor", seed=1,
                                         config=cfg, progress=False))


def _suite(tmp_path: Path, scene: Path, seeds: str) -> Path:
    path = tmp_path / "suite.toml"
    path.write_text(f'name = "determinism"\nmethods = ["ace"]\nscenes = ["{scene}"]\nseeds = {seeds}\n'
                    f'profile = "cpu"\n{TINY}')
    return path


def _args(suite: Path, folder: Path) -> list[str]:
    return ["run", "--suite", str(suite), "--store", str(folder / "db.sqlite"), "--out", str(folder / "out"),
            "--device", "cpu", "--json", "--no-report"]


def _estimates(store: Path) -> dict[tuple[int, str], tuple[np.ndarray, int]]:
    from scrbench.benchmark.results.store import ResultStore

    with ResultStore(store) as db:
        runs = db.runs(status="done")
        out = {}
        for run_id, seed in zip(runs["run_id"], runs["seed"], strict=True):
            for _, q in db.queries(run_id).iterrows():
                out[(int(seed), q["frame_id"])] = (q["est_c2w"], int(q["inliers"]))
    return out


def _assert_identical(a: dict, b: dict) -> None:
    assert a.keys() == b.keys() and a
    for key in a:
        pose_a, inliers_a = a[key]
        pose_b, inliers_b = b[key]
        # NaN (a failed query) equals NaN here; any other difference, however small, fails
        assert np.array_equal(pose_a, pose_b, equal_nan=True), key
        assert inliers_a == inliers_b, key


def _ace_with_stand_in_backbone():
    from helpers.methods import TinyBackbone

    from scrbench.methods.ace import create_ace

    profile = TINY_PROFILE.replace(image_height=64)
    method = create_ace(profile, device="cpu")
    method._backbone = TinyBackbone()  # milliseconds instead of XFeat's seconds; the rest is ACE's code
    return method


def _map_and_localize(method, scene, workdir: Path, seed: int) -> dict[tuple[int, str], tuple[np.ndarray, int]]:
    model = method.map(scene, workdir, seed=seed, progress=False)
    return {(seed, e.frame_id): (np.full((4, 4), np.nan) if e.cam_to_world is None
                                               else e.cam_to_world, e.inliers)
            for e in method.localize(model, scene.queries)}


def test_ace_parts_same_seed_same_estimates(tmp_path):
    from helpers.methods import planar_scene

    scene = planar_scene(tmp_path / "wall", n_mapping=6, n_queries=3)
    first = _map_and_localize(_ace_with_stand_in_backbone(), scene, tmp_path / "a", 0)
    second = _map_and_localize(_ace_with_stand_in_backbone(), scene, tmp_path / "b", 0)
    _assert_identical(first, second)
    assert any(np.isfinite(pose).all() for pose, _ in first.values()), "no query localized: nothing compared"
    other = _map_and_localize(_ace_with_stand_in_backbone(), scene, tmp_path / "c", 1)
    poses = lambda est: np.stack([p for _, (p, _) in sorted(est.items())])  # noqa: E731
    assert not np.array_equal(poses(first), poses(other), equal_nan=True), "the seed does not reach ACE"


@pytest.mark.slow
def test_same_seed_same_estimates_on_cpu(scene, tmp_path, capsys):
    suite = _suite(tmp_path, scene, "[0]")
    for name in ("a", "b"):
        assert main(_args(suite, tmp_path / name)) == 0
        rows = json.loads(capsys.readouterr().out)
        assert [r["status"] for r in rows] == ["done"]
    first, second = _estimates(tmp_path / "a" / "db.sqlite"), _estimates(tmp_path / "b" / "db.sqlite")
    _assert_identical(first, second)
    assert any(np.isfinite(pose).all() for pose, _ in first.values()), "no query localized: nothing compared"

    other = _suite(tmp_path, scene, "[1]")
    assert main(_args(other, tmp_path / "c")) == 0
    capsys.readouterr()
    third = _estimates(tmp_path / "c" / "db.sqlite")
    poses = lambda est: np.stack([p for (_, f), (p, _) in sorted(est.items())])  # noqa: E731
    assert not np.array_equal(poses(first), poses(third), equal_nan=True), "the seed does not reach ACE"


@pytest.mark.slow
def test_same_seed_same_estimates_across_processes(scene, tmp_path):
    suite = _suite(tmp_path, scene, "[0, 1]")
    env = dict(os.environ, OMP_NUM_THREADS="2")
    for name in ("a", "b"):
        out = run_cli(_args(suite, tmp_path / name), tmp_path, env)
        assert out.returncode == 0, out.stderr[-3000:]
    _assert_identical(_estimates(tmp_path / "a" / "db.sqlite"), _estimates(tmp_path / "b" / "db.sqlite"))
