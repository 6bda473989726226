"""The scene model every method and the scorer share, and the checks that guard it.

A frame's pose is camera-to-world, 4x4, metres, OpenCV camera axes (x right, y down, z forward;
docs/poses.md). Everything that builds a ``Frame`` goes through ``validate_pose``
(``scrbench.datasets.poses``) and ``validate_intrinsics`` so that a bad file is reported once, at load
time, naming the file, instead of surfacing as NaNs in training.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scrbench.datasets.poses import invert_pose
from scrbench.errors import DataError


def validate_intrinsics(K: np.ndarray, source: str | Path | None) -> np.ndarray:
    """Check a 3x3 pinhole calibration matrix and return it as float64."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise DataError(source, f"calibration must be 3x3, got shape {K.shape}")
    if not np.all(np.isfinite(K)):
        raise DataError(source, "calibration has NaN or infinite values")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise DataError(source, f"focal length must be positive, got fx={K[0, 0]:g} fy={K[1, 1]:g}")
    if np.abs(K[2] - np.array([0.0, 0.0, 1.0])).max() > 1e-9 or K[1, 0] != 0 or K[2, 0] != 0:
        raise DataError(source, f"calibration is not an upper-triangular pinhole K: {K.tolist()}")
    return K


@dataclass(frozen=True, eq=False)
class Frame:
    """One posed image. ``id`` is unique within its scene (the file stem in the ACE layout);
    ``source_name`` is the image's name in the raw dataset (``seq-03/frame-000000.color.png``), what
    pose files made elsewhere call it (``datasets.frame_names``); None where it is not known."""

    id: str
    image: Path
    K: np.ndarray
    cam_to_world: np.ndarray
    depth: Path | None = None
    labels: Path | None = None
    source_name: str | None = None

    @property
    def world_to_cam(self) -> np.ndarray:
        return invert_pose(self.cam_to_world)

    @property
    def center(self) -> np.ndarray:
        return self.cam_to_world[:3, 3]


@dataclass(frozen=True, eq=False)
class Scene:
    """A mapping split and a query split of one place, plus metadata.

    ``metadata`` holds at least ``metric`` (bool: poses are in metres) and ``gt_source`` (where the
    ground-truth poses come from, e.g. "SfM", "KITTI GPS/IMU", "synthetic").
    """

    name: str
    dataset: str
    mapping: tuple[Frame, ...]
    queries: tuple[Frame, ...]
    metadata: dict[str, Any] = field(default_factory=dict)
    root: Path | None = None

    def __post_init__(self) -> None:
        where = self.root if self.root is not None else self.name
        if not self.mapping:
            raise DataError(where, "mapping split is empty")
        if not self.queries:
            raise DataError(where, "query split is empty")
        for split, frames in (("mapping", self.mapping), ("query", self.queries)):
            ids = [f.id for f in frames]
            if len(set(ids)) != len(ids):
                dup = sorted({i for i in ids if ids.count(i) > 1})[0]
                raise DataError(where, f"duplicate frame id {dup!r} in the {split} split")

    @property
    def frames(self) -> tuple[Frame, ...]:
        return self.mapping + self.queries

    def query(self, frame_id: str) -> Frame:
        for f in self.queries:
            if f.id == frame_id:
                return f
        raise KeyError(frame_id)

    def mapping_centers(self) -> np.ndarray:
        return np.stack([f.center for f in self.mapping])


def stack_poses(frames: Sequence[Frame]) -> np.ndarray:
    return np.stack([f.cam_to_world for f in frames])
