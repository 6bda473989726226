"""Reference rows: two training-free answers that say what a localization score is worth.

``retrieval`` answers each query with the pose of the mapping image that looks most like it (a
pooled descriptor of the frozen XFeat backbone, no learning); ``nearest-camera`` answers with the
mapping pose whose camera centre is nearest the query's *true* centre, an oracle that any method
answering with a mapping pose can at best reach. A scene where retrieval already scores as well as
SCR, or where the oracle's error is below SCR's, cannot show what SCR adds; on real data SCR is an
order of magnitude below both.

They are references, never methods: their family is ``REFERENCE_FAMILY`` (``methods.catalog``), which
the tables and the report read to mark their rows and keep them out of every ranking. They go through
the runner, scorer and store like any method; their mapping is one pass over the mapping images and
their model is what they store (descriptors and poses, a few kB).

**The oracle reads the ground truth, openly.** A method's ``localize`` gets the query frames and must
not use their poses. ``nearest-camera`` declares ``reads_query_truth = True``; the runner then calls
its ``localize_with_truth`` with the queries' true camera-to-world poses as an argument of their own,
and its plain ``localize`` refuses to run. So the only code that reads a query's pose is the one that
says so, and every run of it records ``reads_query_truth`` in its model's metadata.
"""

from __future__ import annotations

import io
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, cast

import numpy as np

from scrbench.datasets.scene import Frame, Scene, stack_poses
from scrbench.errors import ScrbenchError
from scrbench.files import atomic_write_bytes
from scrbench.methods.base import Estimate, Method, Model
from scrbench.methods.catalog import REFERENCE_FAMILY
from scrbench.methods.profiles import Profile
from scrbench.methods.registry import register_method

#: The file a reference model keeps (descriptors and poses of the mapping frames).
MODEL_FILE = "reference.npz"


@dataclass(frozen=True)
class RetrievalConfig:
    """The global descriptor of ``retrieval``: XFeat's dense descriptors (the ``xfeat`` backbone, whose
    weights ship with scrbench, frozen) of the grayscale image at ``height`` pixels, averaged over a
    ``grid`` of ``columns x rows`` cells of the image, concatenated and L2-normalised. Two descriptors'
    dot product is their cosine similarity; the pooled features are what the image shows where,
    coarsely, and XFeat's instance normalisation makes them blind to a global gain.

    *Why this descriptor:* it is the simplest that works on the generated scenes (docs/methods.md has
    the measurement). A normalised 32 x 24 grayscale thumbnail, simpler still, picked views of the
    room that face elsewhere (median rotation error 88 deg against 13.5 deg) and was further off in
    the street (8.8 m against 6.7 m); a trained global descriptor (NetVLAD and the like) needs weights
    that cannot be downloaded here."""

    backbone: str = "xfeat"
    height: int = 240
    grid: tuple[int, int] = (4, 3)

    def __post_init__(self) -> None:
        if self.height < 32 or min(self.grid) < 1:
            raise ScrbenchError(f"retrieval descriptor: height must be >= 32 px and the grid at least 1x1, "
                                f"got {self.height} px and {self.grid}")


@dataclass(frozen=True)
class NearestCameraConfig:
    """``nearest-camera`` has nothing to choose: the mapping camera whose centre is nearest the
    query's true centre (ties: the smaller rotation error, then the earlier frame)."""

    distance: str = "camera centre, metres"


class ReferenceMethod(Method):
    """A reference row's method: no training, no device, a model of what it stores."""

    family: ClassVar[str] = REFERENCE_FAMILY
    #: What the tables' footnote says the row is.
    kind: ClassVar[str] = ""

    def _save(self, workdir: Path, **arrays: np.ndarray) -> Path:
        path = Path(workdir) / MODEL_FILE
        buffer = io.BytesIO()
        np.savez(buffer, **cast("dict[str, Any]", arrays))  # numpy's stubs type **kwds as its own keywords
        atomic_write_bytes(path, buffer.getvalue())  # a model file is whole or absent (scrbench.files)
        return path

    @staticmethod
    def _load(model: Model) -> dict[str, np.ndarray]:
        with np.load(model.files[0]) as data:
            return {k: data[k] for k in data.files}

    def _meta(self) -> dict[str, Any]:
        return {"device": "cpu", "reference": self.kind, "reads_query_truth": self.reads_query_truth}


def pooled_descriptor(features: Any, grid: tuple[int, int]) -> np.ndarray:
    """A dense feature map (C x h x w tensor) averaged over ``grid`` (columns, rows) cells, flattened
    and L2-normalised (float32); a map of zeros stays zeros, which matches nothing better than anything."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    pooled = torch.nn.functional.adaptive_avg_pool2d(features, (grid[1], grid[0])).flatten().double().numpy()
    norm = float(np.linalg.norm(pooled))
    return (pooled / norm if norm > 1e-12 else pooled).astype(np.float32)


class RetrievalMethod(ReferenceMethod):
    """The pose of the mapping image with the most similar global descriptor (``RetrievalConfig``)."""

    kind = "retrieval: pose of the most similar mapping image (pooled XFeat descriptor, no training)"

    def __init__(self, name: str, config: Any, device: str | None = None):
        super().__init__(name, config, device)
        self._backbone: Any = None

    def _describe(self, frames: Sequence[Frame]) -> np.ndarray:
        # lazy: loads torch ~6 s (cold); not every user of this module needs it
        import torch

        from scrbench.methods.common.backbones import create_backbone
        from scrbench.methods.common.images import load_frame_image

        cfg: RetrievalConfig = self.config
        if self._backbone is None:
            self._backbone = create_backbone(cfg.backbone, device="cpu")
        out = []
        with torch.no_grad():
            for frame in frames:
                image, _ = load_frame_image(frame, cfg.height)
                features = self._backbone(torch.from_numpy(image).float()[None, None] / 255.0)[0]
                out.append(pooled_descriptor(features, cfg.grid))
        return np.stack(out)

    def map(self, scene: Scene, workdir: Path, seed: int = 0) -> Model:
        path = self._save(workdir, descriptors=self._describe(scene.mapping), cam_to_world=stack_poses(scene.mapping))
        return Model([path], {**self._meta(), "backbone": self.config.backbone}, seed)

    def localize(self, model: Model, frames: Sequence[Frame]) -> list[Estimate]:
        stored = self._load(model)
        out = []
        for frame in frames:
            t0 = time.perf_counter()
            scores = stored["descriptors"] @ self._describe([frame])[0]
            best = int(np.argmax(scores))
            out.append(Estimate(frame.id, stored["cam_to_world"][best].copy(), 0, time.perf_counter() - t0))
        return out


def nearest_index(centres: np.ndarray, rotations: np.ndarray, truth: np.ndarray) -> int:
    """The mapping frame nearest ``truth`` (a camera-to-world 4x4): least centre distance, then least
    rotation angle (a trace is enough to order angles), then the first."""
    distance = np.linalg.norm(centres - truth[:3, 3], axis=1)
    trace = np.einsum("nij,ij->n", rotations, truth[:3, :3])  # trace(R_i^T R): larger is a smaller angle
    order = np.lexsort((-trace, np.round(distance, 9)))
    return int(order[0])


class NearestCameraMethod(ReferenceMethod):
    """The oracle: the mapping pose nearest the query's true pose (module docstring: how it gets it)."""

    kind = "nearest-camera: oracle, the mapping pose nearest the true query pose (reads the ground truth)"
    reads_query_truth: ClassVar[bool] = True

    def map(self, scene: Scene, workdir: Path, seed: int = 0) -> Model:
        path = self._save(workdir, cam_to_world=stack_poses(scene.mapping))
        return Model([path], self._meta(), seed)

    def localize(self, model: Model, frames: Sequence[Frame]) -> list[Estimate]:
        raise ScrbenchError(f"method {self.name!r} is an oracle: it needs the queries' true poses, which the "
                            "runner hands to localize_with_truth; plain localize does not read them")

    def localize_with_truth(self, model: Model, frames: Sequence[Frame], truth: np.ndarray) -> list[Estimate]:
        """One estimate per frame: the stored mapping pose nearest ``truth[i]`` (N x 4 x 4
        camera-to-world, the queries' ground truth, in the frames' order)."""
        truth = np.asarray(truth, dtype=np.float64)
        if truth.shape != (len(frames), 4, 4):
            raise ScrbenchError(f"method {self.name!r}: {len(frames)} queries but true poses of shape {truth.shape}")
        poses = self._load(model)["cam_to_world"]
        centres, rotations = poses[:, :3, 3], poses[:, :3, :3]
        out = []
        for frame, pose in zip(frames, truth, strict=True):
            t0 = time.perf_counter()
            best = nearest_index(centres, rotations, pose)
            out.append(Estimate(frame.id, poses[best].copy(), 0, time.perf_counter() - t0))
        return out


def _retrieval(profile: Profile, device: str | None = None) -> Method:
    return RetrievalMethod("retrieval", RetrievalConfig(), device)


def _nearest_camera(profile: Profile, device: str | None = None) -> Method:
    return NearestCameraMethod("nearest-camera", NearestCameraConfig(), device)


register_method("retrieval", _retrieval)
register_method("nearest-camera", _nearest_camera)

__all__ = ["NearestCameraMethod", "ReferenceMethod", "RetrievalConfig", "RetrievalMethod", "nearest_index",
           "pooled_descriptor"]
