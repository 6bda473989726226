from pathlib import Path

import numpy as np
import pytest

from scrbench.datasets.scene import Frame, Scene
from scrbench.errors import ScrbenchError
from scrbench.methods.base import Estimate, Method, Model
from scrbench.methods.common.ensemble import EnsembleMethod, cluster_cameras


def test_clusters_split_the_largest_and_are_numbered_by_size():
    rng = np.random.default_rng(0)
    blobs = [rng.normal(c, 0.1, size=(n, 3)) for c, n in (((0, 0, 0), 30), ((10, 0, 0), 20), ((0, 10, 0), 12))]
    centers = np.concatenate(blobs)
    labels = cluster_cameras(centers, 3)
    sizes = np.bincount(labels).tolist()
    assert sizes == [30, 20, 12]
    assert (labels[:30] == 0).all() and (labels[30:50] == 1).all() and (labels[50:] == 2).all()
    assert np.array_equal(labels, cluster_cameras(centers, 3))  # seeded
    assert (cluster_cameras(centers, 1) == 0).all()


def test_four_clusters_along_a_line_are_balanced():
    centers = np.c_[np.linspace(0, 100, 40), np.zeros(40), np.zeros(40)]
    labels = cluster_cameras(centers, 4)
    assert sorted(np.bincount(labels).tolist()) == [10, 10, 10, 10]
    # contiguous: each cluster is an interval of the line
    for k in range(4):
        idx = np.flatnonzero(labels == k)
        assert idx.max() - idx.min() == len(idx) - 1


def test_two_means_is_called_as_ace_calls_it(monkeypatch):
    """ACE's k-means: 100 iterations or a 0.1 shift, 10 k-means++ attempts; and seeded here, so the
    same seed gives the same split."""
    import cv2

    from scrbench.methods.common import ensemble

    calls = []
    real = cv2.kmeans

    def spy(data, k, best, criteria, attempts, flags):
        calls.append((data.dtype, k, criteria, attempts, flags))
        return real(data, k, best, criteria, attempts, flags)

    monkeypatch.setattr(ensemble.cv2, "kmeans", spy)
    rng = np.random.default_rng(1)
    centers = rng.normal(size=(40, 3)) * 5
    first = cluster_cameras(centers, 4, seed=7)
    assert len(calls) == 3
    assert all(c == (np.float32, 2, (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 0.1), 10,
                     cv2.KMEANS_PP_CENTERS) for c in calls)
    assert np.array_equal(first, cluster_cameras(centers, 4, seed=7))


def test_cluster_errors():
    with pytest.raises(ScrbenchError, match="cannot split"):
        cluster_cameras(np.zeros((2, 3)), 3)
    assert np.bincount(cluster_cameras(np.zeros((6, 3)), 2)).tolist() == [3, 3]


def _frame(i: int, x: float) -> Frame:
    T = np.eye(4)
    T[0, 3] = x
    return Frame(id=f"f{i}", image=Path(f"{i}.png"), K=np.eye(3), cam_to_world=T)


class FakeMethod(Method):
    """Records its sub-scene; localizes with an inlier count equal to the mean x of its frames."""

    def __init__(self):
        super().__init__("fake", {})

    def map(self, scene, workdir, seed=0):
        workdir.mkdir(parents=True)
        path = workdir / "head.bin"
        path.write_bytes(b"x" * (10 * len(scene.mapping)))
        return Model([path], {"mean_x": float(scene.mapping_centers()[:, 0].mean()), "backbone": "fake"})

    def localize(self, model, frames):
        score = model.meta["mean_x"]
        return [Estimate(f.id, None if score < 0 else np.eye(4) * score, int(abs(score)), 1.0) for f in frames]


def test_ensemble_maps_each_cluster_and_keeps_most_inliers(tmp_path):
    mapping = tuple(_frame(i, x) for i, x in enumerate([-50, -51, -49, 10, 11, 12, 30, 31]))
    scene = Scene("s", "test", mapping, (_frame(100, 0), _frame(101, 1)))
    ens = EnsembleMethod("fake-x3", FakeMethod(), n_heads=3)
    model = ens.map(scene, tmp_path)
    assert len(model.files) == 3 and model.size_bytes() == 80  # sizes sum over heads
    assert sorted(h["frames"] for h in model.meta["heads"]) == [2, 3, 3]
    assert model.meta["backbone"] == "fake"
    estimates = ens.localize(model, scene.queries)
    # head means: -50 (fails), 11 (11 inliers), 30.5 (30 inliers) -> the 30.5 head wins
    assert [e.inliers for e in estimates] == [30, 30]
    assert all(e.seconds == 3.0 for e in estimates)  # every head ran on every query
