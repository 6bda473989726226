"""The method interface: ``map(scene, workdir, seed) -> Model`` and ``localize(model, frames) -> estimates``.

The runner, not the method, times ``map`` (wall clock) and records the device, so every method's
mapping time is measured the same way. A model knows its files, so its size is read off the disk.
The seed and the device are arguments, not configuration: the runner hands the job's seed to
``map`` (the model remembers it for ``localize``), and the device to the factory; neither enters
the configuration hash, which covers exactly what changes results.
"""

from __future__ import annotations

import hashlib
import json
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from scrbench.datasets.poses import rigid_mask
from scrbench.datasets.scene import Frame, Scene
from scrbench.errors import ScrbenchError
from scrbench.jsonsafe import jsonable
from scrbench.methods.regime import RegimeFigures, TrainingBudget
from scrbench.names import shown
from scrbench.version import __version__


@dataclass
class Model:
    """What ``map`` produced: the files that make up the model on disk, plus free-form metadata
    (backbone used, device, training statistics) recorded with the run. ``seed`` is the seed it was
    mapped with; ``localize`` derives its own random streams (RANSAC) from it."""

    files: list[Path]
    meta: dict[str, Any] = field(default_factory=dict)
    seed: int = 0

    def size_bytes(self) -> int:
        return sum(Path(f).stat().st_size for f in self.files)


@dataclass
class Estimate:
    """One localization result: the query's frame id, its camera-to-world pose (None when the query
    could not be localized), the inlier count and the seconds it took. The one record of a pose
    estimate: methods return it, the pose solver returns it (without a frame id), and poses
    imported from files are read into it."""

    frame_id: str = ""
    cam_to_world: np.ndarray | None = None
    inliers: int = 0
    seconds: float = 0.0

    @property
    def failed(self) -> bool:
        return self.cam_to_world is None


def check_estimates(method: str, estimates: Any, frame_ids: Sequence[str]) -> list[Estimate]:
    """``estimates`` as a list, after checking what ``localize`` of ``method`` returned against the
    queries' ``frame_ids``: one ``Estimate`` per query, in order (known ids, each once), a pose that is
    None (not localized) or a finite 4x4 rigid transform, a whole non-negative inlier count and finite,
    non-negative seconds.

    Why at this boundary: a method's bad output is the method's failure. Unchecked, a negative
    ``seconds`` surfaced later as "the results store refused a write" (and stopped the suite), and a
    matrix that is no pose was quietly scored as a failed query. Here the job fails with one line
    naming the method, the frame and the field, and the runner goes on with the other jobs. A method
    that could not localize a query says so with ``cam_to_world=None``."""
    where = f"method {method!r}"
    try:
        items = list(estimates)
    except TypeError:
        raise ScrbenchError(f"{where}: localize returned {type(estimates).__name__}, not a list of estimates") from None
    expected = [str(f) for f in frame_ids]
    seen: set[str] = set()
    known = set(expected)
    for i, e in enumerate(items):
        if not isinstance(e, Estimate):
            raise ScrbenchError(f"{where}: estimate {i} is a {type(e).__name__}, not an Estimate")
        fid = e.frame_id
        if not isinstance(fid, str) or fid not in known:
            raise ScrbenchError(f"{where}: estimate {i} has frame_id {shown(fid)}, which is no query of the scene")
        if fid in seen:
            raise ScrbenchError(f"{where}: two estimates for frame_id {shown(fid)}")
        seen.add(fid)
        at = f"{where}: estimate for frame {shown(fid)}:"
        seconds = e.seconds
        if isinstance(seconds, bool) or not isinstance(seconds, (int, float, np.integer, np.floating)) \
                or not math.isfinite(seconds) or seconds < 0:
            raise ScrbenchError(f"{at} seconds is {shown(seconds)}; it must be a finite number >= 0")
        inliers = e.inliers
        if isinstance(inliers, bool) or not isinstance(inliers, (int, np.integer)) or not 0 <= inliers < 2**31:
            raise ScrbenchError(f"{at} inliers is {shown(inliers)}; it must be a whole number in 0..2^31-1")
        if e.cam_to_world is not None:
            try:
                pose = np.asarray(e.cam_to_world, dtype=np.float64)
            except (TypeError, ValueError):
                raise ScrbenchError(f"{at} cam_to_world is not a numeric 4x4 matrix") from None
            if pose.shape != (4, 4):
                raise ScrbenchError(f"{at} cam_to_world has shape {pose.shape}, not (4, 4)")
            if not np.isfinite(pose).all():
                raise ScrbenchError(f"{at} cam_to_world holds NaN or infinite values "
                                    "(a query that was not localized is cam_to_world=None)")
            if not rigid_mask(pose[None])[0]:
                raise ScrbenchError(f"{at} cam_to_world is not a rigid transform (rotation not orthonormal with "
                                    "determinant +1, or last row not 0 0 0 1)")
    if len(items) != len(expected) or [e.frame_id for e in items] != expected:
        missing = [f for f in expected if f not in seen]
        what = f"no estimate for frame {shown(missing[0])}" if missing else "estimates not in the order of the queries"
        raise ScrbenchError(f"{where}: {len(items)} estimates for {len(expected)} queries ({what})")
    return items


def config_hash(identity: Any, version: str = __version__) -> str:
    """Stable hash of what determines a method's results, and the harness version: the key of
    cached results (another version may compute other numbers, so it never reuses them)."""
    text = json.dumps({"identity": jsonable(identity), "version": version}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass
class CoordinateMap:
    """Dense scene-coordinate predictions of one frame: ``coords`` (h, w, 3) world points for the cells
    whose image positions are ``pixels`` (h, w, 2), in the frame's *original* image pixel coordinates
    (so they pair with ``frame.K`` and the frame's label image whatever resolution the method works at)."""

    coords: np.ndarray
    pixels: np.ndarray


class Method(ABC):
    """A named, configured SCR method.

    ``config`` is a frozen dataclass (or a plain dict) of everything that changes the method's results;
    ``name`` is the registry name the instance was created under (several names can share one class
    with different configurations); ``device`` is where it runs (None: CUDA when present).
    """

    family: ClassVar[str] = "generic"
    #: True only for an oracle (``methods.reference``'s ``nearest-camera``): the runner then calls
    #: ``localize_with_truth(model, frames, truth)`` with the queries' true camera-to-world poses as an
    #: argument of their own, instead of ``localize``. Every other method must not read a query's pose.
    reads_query_truth: ClassVar[bool] = False

    def __init__(self, name: str, config: Any, device: str | None = None):
        self.name = name
        self.config = config
        self.device_name = device

    def identity(self) -> dict[str, Any]:
        """What the configuration hash covers; subclasses leave out what does not change results."""
        return {"family": self.family, "config": jsonable(self.config)}

    @property
    def config_hash(self) -> str:
        return config_hash(self.identity())

    def describe(self) -> dict[str, Any]:
        """The configuration as recorded with a run (the hashed identity, the name and the device)."""
        return {"name": self.name, "device": self.device_name, **self.identity()}

    def use_cache(self, cache: Any) -> None:
        """Before ``map``, the runner offers the suite's cache of per-image results (a
        ``scrbench.methods.common.cache.ResultCache`` under the output folder, or None when caching
        is off). A method may keep it for per-image work that does not depend on its weights (a
        frozen backbone's features); ignoring it, the default, is always correct."""
        return None

    def provenance(self) -> dict[str, Any]:
        """What ran, in words a table can print (keys ``profile``, ``backbone``, ``expander``,
        ``pose_solver``), ``overridden`` (those of them the user chose against the profile) and
        ``profile_overrides`` (every profile field the user set). The runner stores it with every run
        under ``config["provenance"]``, which ``scrbench.benchmark.results.provenance`` reads for the tables
        and the report. A method without these parts says nothing."""
        return {}

    def check(self) -> None:
        """Open what the configuration names (model files) and raise a one-line ScrbenchError if it is
        unusable. The runner calls it once per method while planning, so a bad file stops a suite
        before anything runs or is stored; constructing a method stays cheap (it happens per job)."""
        return None  # nothing to open by default

    @abstractmethod
    def map(self, scene: Scene, workdir: Path, seed: int = 0) -> Model:
        """Train on ``scene.mapping`` with the random streams of ``seed``; write the model's files
        under ``workdir``."""

    @abstractmethod
    def localize(self, model: Model, frames: Sequence[Frame]) -> list[Estimate]:
        """One estimate per frame, in order; failures are estimates with ``cam_to_world=None``."""

    def mapping_regime(self, model: Model, scene: Scene) -> RegimeFigures | None:
        """How far the mapped ``model`` converged on ``scene``'s mapping images (``methods.regime``):
        the runner calls it after ``map`` (outside the timed mapping) and stores the verdict with the
        run. None, the default, says the method cannot measure it: the run's regime is unknown (shown
        as such, never as a pass). An SCR method built on ``ScrMethod`` measures it already."""
        return None

    def training_budget(self, model: Model) -> TrainingBudget | None:
        """What training ``model`` cost (epochs, steps per head, heads, presentations per mapping
        frame; ``methods.regime.TrainingBudget``), stored with the run; None: not reported."""
        return None

    def predict_coordinates(self, model: Model, frame: Frame) -> CoordinateMap:
        """Dense predictions for analyses (semantic error breakdown). Optional: SCR methods provide it."""
        raise NotImplementedError(f"method {self.name!r} does not expose dense scene coordinates")
