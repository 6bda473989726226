"""The reference rows' methods (``methods.reference``): ``retrieval`` answers with the pose of the most
similar mapping image, ``nearest-camera`` (an oracle) with the mapping pose nearest the true one, and
only the oracle is handed the queries' true poses, by the runner, through an argument of their own."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from scrbench.benchmark.execution.runner import plan_jobs, run_job
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.suites import Suite
from scrbench.datasets import synthetic
from scrbench.datasets.loader import load_scene
from scrbench.datasets.scene import Scene, stack_poses
from scrbench.errors import ScrbenchError
from scrbench.methods.catalog import REFERENCE_FAMILY, REFERENCE_METHODS, is_reference
from scrbench.methods.reference import nearest_index, pooled_descriptor
from scrbench.methods.registry import create_method

CFG = synthetic.SyntheticConfig(width=96, height=72, n_mapping=10, n_query=4)


@pytest.fixture(scope="module")
def scene_root(tmp_path_factory):
    return synthetic.generate_scene("indoor", tmp_path_factory.mktemp("ref") / "indoor", seed=0, config=CFG,
                                    progress=False)


def test_the_references_are_built_in_and_marked_by_their_family():
    assert REFERENCE_METHODS == ("retrieval", "nearest-camera")
    for name in REFERENCE_METHODS:
        method = create_method(name, "quick")
        assert method.family == REFERENCE_FAMILY and is_reference(name, method.family)
    assert create_method("nearest-camera", "quick").reads_query_truth
    assert not create_method("retrieval", "quick").reads_query_truth
    assert not create_method("ace", "quick").reads_query_truth
    assert not is_reference("ace", "ace") and not is_reference("retrieval", "external")  # an imported file


def test_pooled_descriptor_averages_cells_and_is_unit_length():
    import torch

    features = torch.zeros(2, 6, 8)
    features[0, :, :4] = 1.0  # the left half's first channel
    features[1, :, 4:] = 3.0  # the right half's second channel
    d = pooled_descriptor(features, (2, 1))
    assert d.shape == (4,) and abs(float(np.linalg.norm(d)) - 1) < 1e-6
    np.testing.assert_allclose(d, np.array([1.0, 0.0, 0.0, 3.0]) / np.sqrt(10), rtol=1e-6)
    assert not pooled_descriptor(torch.zeros(2, 6, 8), (4, 3)).any()  # nothing: matches nothing


def test_retrieval_answers_with_the_pose_of_the_image_it_was_shown(scene_root, tmp_path):
    """Queries that are mapping images (darkened, under another id) get exactly those images' poses."""
    scene = load_scene(scene_root)
    picked = [scene.mapping[i] for i in (7, 2, 4)]
    queries = []
    for i, frame in enumerate(picked):
        path = tmp_path / f"q{i}.png"
        image = cv2.imread(str(frame.image))
        cv2.imwrite(str(path), (image * 0.75).astype(np.uint8))
        # a pose the method must not read: far from every mapping pose
        wrong = frame.cam_to_world.copy()
        wrong[:3, 3] += 100.0
        queries.append(dataclasses.replace(frame, id=f"q{i}", image=path, cam_to_world=wrong))
    probe = Scene(scene.name, scene.dataset, scene.mapping, tuple(queries), scene.metadata, scene.root)
    method = create_method("retrieval", "quick")
    model = method.map(probe, tmp_path / "model")
    estimates = method.localize(model, probe.queries)
    assert [e.frame_id for e in estimates] == ["q0", "q1", "q2"]
    for est, frame in zip(estimates, picked, strict=True):
        np.testing.assert_array_equal(est.cam_to_world, frame.cam_to_world)
    assert model.size_bytes() > 0 and model.meta["reads_query_truth"] is False and model.meta["backbone"] == "xfeat"


def test_nearest_camera_reads_the_truth_only_as_its_own_argument(scene_root, tmp_path):
    scene = load_scene(scene_root)
    method = create_method("nearest-camera", "quick")
    model = method.map(scene, tmp_path / "model")
    with pytest.raises(ScrbenchError, match="oracle"):
        method.localize(model, scene.queries)
    truth = stack_poses(scene.queries)
    with pytest.raises(ScrbenchError, match="true poses of shape"):
        method.localize_with_truth(model, scene.queries, truth[:2])
    estimates = method.localize_with_truth(model, scene.queries, truth)
    centres = scene.mapping_centers()
    for est, pose in zip(estimates, truth, strict=True):
        distances = np.linalg.norm(centres - pose[:3, 3], axis=1)
        got = np.linalg.norm(est.cam_to_world[:3, 3] - pose[:3, 3])
        assert got == pytest.approx(distances.min())  # the least translation error of any mapping pose
    assert model.meta["reads_query_truth"] is True


def test_nearest_index_breaks_a_distance_tie_by_rotation():
    centres = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 3.0, 0]])
    turned = cv2.Rodrigues(np.array([0.0, 0.0, 0.5]))[0]
    rotations = np.stack([turned, np.eye(3), np.eye(3)])
    truth = np.eye(4)
    assert nearest_index(centres, rotations, truth) == 1
    rotations = np.stack([np.eye(3), np.eye(3), np.eye(3)])
    assert nearest_index(centres, rotations, truth) == 0  # a full tie: the first


def test_both_go_through_the_runner_and_the_oracle_bounds_retrieval(scene_root, tmp_path):
    """Run as jobs: stored with family ``reference``, scored like any run; the oracle's translation
    error is the least of any mapping pose, so no query of retrieval does better."""
    suite = Suite(name="refs", methods=REFERENCE_METHODS, scenes=(str(scene_root),), seeds=(0,))
    jobs = plan_jobs(suite, tmp_path / "db.sqlite", tmp_path / "out", device="cpu")
    results = {job.method: run_job(job) for job in jobs}
    assert {m: r.status for m, r in results.items()} == {"retrieval": "done", "nearest-camera": "done"}
    with ResultStore(tmp_path / "db.sqlite") as store:
        runs = store.runs().set_index("method")
        assert set(runs["family"]) == {REFERENCE_FAMILY}
        errors = {m: store.queries(int(runs.loc[m, "run_id"]))["t_err_m"].to_numpy() for m in REFERENCE_METHODS}
    assert (errors["nearest-camera"] <= errors["retrieval"] + 1e-9).all()
    assert results["nearest-camera"].median_t_cm <= results["retrieval"].median_t_cm
    assert results["nearest-camera"].median_t_cm > 50.0  # the scene's queries walk 0.5-1.5 m off the mapping path
