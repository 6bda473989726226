"""The job's seed reaches every method, ensembles included, through the runner; the configuration hash
covers exactly what changes results.

Seeds: for ``ace``, ``ace-quad``, ``egfs`` and ``egfs-dual``, jobs run through ``run_job`` (the path
``scrbench run`` takes) on a tiny scene whose mapping cameras stand on a circle, where every split
through the centre is an equally good 2-means clustering: two seeds give different head weights and,
for the ensembles, different camera clusters; the same seed twice gives identical weights and clusters.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from helpers.methods import planar_scene, write_scene
from helpers.profiles import TINY, TINY_FIELDS

from scrbench.benchmark.execution.runner import Job, run_job
from scrbench.methods.registry import create_method

METHODS = ("ace", "ace-quad", "egfs", "egfs-dual")


@pytest.fixture(scope="module")
def ring_scene(tmp_path_factory) -> Path:
    scene = planar_scene(tmp_path_factory.mktemp("frames"), n_mapping=8, n_queries=2, size=(48, 72), ring=True)
    return write_scene(scene, tmp_path_factory.mktemp("ring") / "ring")


def _map(method: str, seed: int, scene: Path, root: Path) -> tuple[list[dict[str, torch.Tensor]], list | None]:
    """Run one job; the head weights of its model files and, for an ensemble, the partition of the
    mapping cameras into its clusters."""
    job = Job(suite="seeds", method=method, scene_spec=str(scene), scene_path=str(scene), scene_name="ring",
              seed=seed, profile="cpu", store=str(root / "db.sqlite"), workdir=str(root), device="cpu",
              profile_overrides=tuple(sorted({**TINY_FIELDS, "buffer_size": 600, "batch_size": 300}.items())))
    result = run_job(job)
    assert result.status == "done", result.error
    (folder,) = (root / "models" / "seeds" / method / "ring").glob(f"seed{seed}-*")
    heads = [torch.load(p, weights_only=True)["state_dict"] for p in sorted(folder.rglob("head.pt"))]
    ensemble = folder / "ensemble.json"
    if not ensemble.is_file():
        return heads, None
    labels = json.loads(ensemble.read_text())["clusters"]  # cluster numbers are by size: compare partitions
    return heads, sorted(sorted(i for i, label in enumerate(labels) if label == k) for k in set(labels))


def _same(a: list[dict[str, torch.Tensor]], b: list[dict[str, torch.Tensor]]) -> bool:
    return len(a) == len(b) and all(x.keys() == y.keys() and all(torch.equal(x[k], y[k]) for k in x)
                                    for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("method", METHODS)
def test_seeds_reach_every_method(method, ring_scene, tmp_path):
    heads0, clusters0 = _map(method, 0, ring_scene, tmp_path / "a")
    again, clusters_again = _map(method, 0, ring_scene, tmp_path / "b")
    heads1, clusters1 = _map(method, 1, ring_scene, tmp_path / "a")
    assert len(heads0) == (1 if method in ("ace", "egfs") else {"ace-quad": 4, "egfs-dual": 2}[method])
    assert _same(heads0, again), "the same seed must give identical head weights"
    assert not _same(heads0, heads1), "two seeds gave identical heads: the seed does not reach the method"
    if clusters0 is not None:
        assert clusters0 == clusters_again
        assert clusters0 != clusters1, "two seeds gave the same camera clusters"


def test_hash_covers_what_changes_results():
    ace, egfs = create_method("ace", TINY), create_method("egfs", TINY)
    # the device is where a method runs, not what it computes
    assert create_method("ace", TINY, device="cpu").config_hash == create_method("ace", TINY, device=None).config_hash
    assert create_method("ace-quad", TINY, device="cpu").config_hash == create_method("ace-quad", TINY).config_hash
    # an EGFS-only field leaves ACE (and its ensembles) alone, and changes EGFS
    other = TINY.replace(egfs_alpha=3.0)
    assert create_method("ace", other).config_hash == ace.config_hash
    assert create_method("ace-quad", other).config_hash == create_method("ace-quad", TINY).config_hash
    assert create_method("egfs", other).config_hash != egfs.config_hash
    # a shared field changes both; the profile's name alone changes neither
    wider = TINY.replace(head_width=64)
    assert create_method("ace", wider).config_hash != ace.config_hash
    assert create_method("egfs", wider).config_hash != egfs.config_hash
    assert create_method("ace", TINY.replace(name="renamed")).config_hash == ace.config_hash
