"""Ensembles of single-head methods over position clusters of the mapping cameras (ACE's "quad").

The cameras are split by repeated 2-means on the largest cluster, so clusters stay of similar size
even in elongated scenes; each cluster is a sub-scene that a full single-head mapping run trains on
(with the cluster's own mean). At query time every head localizes every query and the estimate with
the most inliers wins. The model's files are all heads' files, so size sums by construction; the
runner times ``map`` as a whole, so mapping time sums too.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import cv2
import numpy as np

from scrbench.datasets.scene import Frame, Scene
from scrbench.errors import ScrbenchError
from scrbench.files import atomic_write_text
from scrbench.methods.base import Estimate, Method, Model
from scrbench.methods.regime import RegimeFigures, TrainingBudget, combine, combine_budgets
from scrbench.seeds import derive_seed

#: ACE's call (dataset.py, ``_cluster``): at most 100 iterations or a centre shift below 0.1 (m),
#: the best of 10 k-means++ attempts, on float32 camera centres.
KMEANS_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 0.1)
KMEANS_ATTEMPTS = 10


def _two_means(points: np.ndarray, seed: int) -> np.ndarray:
    """2-means labels of ``points`` as ACE calls OpenCV's k-means. ACE leaves OpenCV's global RNG in its
    default state (deterministic per process, the same split for every seed); scrbench seeds it from
    the job's seed instead, so the seeds of a suite also vary the split (docs/methods.md)."""
    cv2.setRNGSeed(int(seed) & 0x7FFFFFFF)  # OpenCV takes a C int
    _, labels, _ = cv2.kmeans(points.astype(np.float32), 2, None, KMEANS_CRITERIA, KMEANS_ATTEMPTS,
                              cv2.KMEANS_PP_CENTERS)
    return labels.ravel()


def cluster_cameras(centers: np.ndarray, n_clusters: int, seed: int = 0) -> np.ndarray:
    """Labels (N,) in 0..n_clusters-1, 0 the largest cluster; split the largest until there are enough."""
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    n = len(centers)
    if n_clusters < 1:
        raise ScrbenchError(f"number of clusters must be >= 1, got {n_clusters}")
    if n < n_clusters:
        raise ScrbenchError(f"cannot split {n} mapping cameras into {n_clusters} clusters")
    labels = np.zeros(n, dtype=np.int64)
    for k in range(1, n_clusters):
        sizes = np.bincount(labels, minlength=k)
        largest = int(np.argmax(sizes))
        members = np.flatnonzero(labels == largest)
        if len(np.unique(centers[members], axis=0)) < 2:
            split = np.arange(len(members)) % 2  # identical positions: split the list itself
        else:
            split = _two_means(centers[members], seed + k)
        labels[members[split == 1]] = k
    order = np.argsort(-np.bincount(labels, minlength=n_clusters), kind="stable")
    rename = np.empty(n_clusters, dtype=np.int64)
    rename[order] = np.arange(n_clusters)
    return rename[labels]


class EnsembleMethod(Method):
    """``n_heads`` mappings of one single-head method, one per camera cluster (ACE's "quad", EGFS dual).

    Every random stream comes from the job's seed: the clustering (k-means++ draws) and each head's
    own seed, derived from it, so two seeds give two ensembles and one seed gives one."""

    family: ClassVar[str] = "ensemble"

    def __init__(self, name: str, member: Method, n_heads: int):
        if int(n_heads) < 2:
            raise ScrbenchError(f"an ensemble needs at least 2 heads, got {n_heads}")
        super().__init__(name, {"n_heads": int(n_heads)}, member.device_name)
        self.member = member
        self.n_heads = int(n_heads)

    def identity(self) -> dict:
        return {"family": self.family, "n_heads": self.n_heads, "member": self.member.identity()}

    def check(self) -> None:
        self.member.check()

    def use_cache(self, cache) -> None:
        self.member.use_cache(cache)

    def provenance(self) -> dict:
        return self.member.provenance()

    def map(self, scene: Scene, workdir: Path, seed: int = 0) -> Model:
        workdir = Path(workdir)
        labels = cluster_cameras(scene.mapping_centers(), self.n_heads, derive_seed(seed, "clusters"))
        files: list[Path] = []
        members: list[dict[str, Any]] = []
        start = time.perf_counter()
        for k in range(self.n_heads):
            frames = tuple(f for f, label in zip(scene.mapping, labels, strict=True) if label == k)
            sub = Scene(name=f"{scene.name}#cluster{k}", dataset=scene.dataset, mapping=frames,
                        queries=scene.queries, metadata=scene.metadata, root=scene.root)
            model = self.member.map(sub, workdir / f"head{k}", seed=derive_seed(seed, "head", k))
            files.extend(model.files)
            members.append({"files": [str(f) for f in model.files], "meta": model.meta, "seed": model.seed,
                            "frames": len(frames)})
        meta: dict[str, Any] = {"heads": members, "n_heads": self.n_heads, "clusters": labels.tolist(),
                "seconds": time.perf_counter() - start}
        for key in ("backbone", "device"):
            if members and key in members[0]["meta"]:
                meta[key] = members[0]["meta"][key]
        atomic_write_text(workdir / "ensemble.json", json.dumps(meta, indent=1, default=str))
        return Model(files=files, meta=meta, seed=seed)

    def _members(self, model: Model, scene: Scene | None = None) -> list[tuple[Model, Scene | None]]:
        """Each head's model and (given ``scene``) its cluster's sub-scene, as ``map`` made them."""
        labels = model.meta.get("clusters") or []
        out: list[tuple[Model, Scene | None]] = []
        for k, member in enumerate(model.meta["heads"]):
            sub_model = Model(files=[Path(f) for f in member["files"]], meta=member["meta"], seed=member["seed"])
            sub = None
            if scene is not None:
                frames = tuple(f for f, label in zip(scene.mapping, labels, strict=True) if label == k)
                sub = Scene(name=f"{scene.name}#cluster{k}", dataset=scene.dataset, mapping=frames,
                            queries=scene.queries, metadata=scene.metadata, root=scene.root)
            out.append((sub_model, sub))
        return out

    def mapping_regime(self, model: Model, scene: Scene) -> RegimeFigures | None:
        """Every head's figures on its own cluster's images, combined as the worst of them
        (``regime.combine``): an ensemble is in regime only when every head is. None when the member
        method cannot measure its heads."""
        heads = [self.member.mapping_regime(m, sub) for m, sub in self._members(model, scene) if sub is not None]
        if not heads or any(h is None for h in heads):
            return None
        return combine([h for h in heads if h is not None])

    def training_budget(self, model: Model) -> TrainingBudget | None:
        """The heads' budgets (``regime.combine_budgets``: heads counted, per-head figures averaged)."""
        heads = [self.member.training_budget(m) for m, _ in self._members(model)]
        if not heads or any(h is None for h in heads):
            return None
        return combine_budgets([h for h in heads if h is not None])

    def localize(self, model: Model, frames: Sequence[Frame]) -> list[Estimate]:
        """Every head localizes every query; per query the estimate with the most inliers wins, and
        its time is the sum over the heads (each ran on it)."""
        best: list[Estimate] | None = None
        for member in model.meta["heads"]:
            sub = Model(files=[Path(f) for f in member["files"]], meta=member["meta"], seed=member["seed"])
            estimates = self.member.localize(sub, frames)
            if best is None:
                best = estimates
                continue
            for i, est in enumerate(estimates):
                seconds = best[i].seconds + est.seconds
                if not est.failed and (best[i].failed or est.inliers > best[i].inliers):
                    best[i] = est
                best[i].seconds = seconds
        return best or []
