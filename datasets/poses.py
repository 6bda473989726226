"""Rigid transforms: the one place that checks, inverts and builds 4x4 poses.

Conventions (docs/poses.md): a pose is a 4x4 rigid transform in metres; a frame's pose is
camera-to-world with OpenCV camera axes (x right, y down, z forward); quaternions are (w, x, y, z).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from scrbench.datasets.frame_names import FrameIndex
from scrbench.errors import DataError
from scrbench.files import read_regular_text

#: Largest allowed |R^T R - I| entry and |det R - 1|. Pose files store 6-9 decimals; 1e-4 accepts
#: them and rejects matrices that are not rotations (scaled, sheared, reflected).
ROTATION_TOLERANCE = 1e-4
#: Largest pseudo-ground-truth file read (``read_pgt_lines``).
MAX_PGT_BYTES = 64 << 20


def validate_rotation(R: np.ndarray, source: str | Path | None) -> None:
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        raise DataError(source, f"rotation must be 3x3, got shape {R.shape}")
    if not np.all(np.isfinite(R)):
        raise DataError(source, "rotation has NaN or infinite values")
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > ROTATION_TOLERANCE:
        raise DataError(source, f"rotation is not orthonormal (max |R^T R - I| = {err:.2g})")
    det = np.linalg.det(R)
    if abs(det - 1.0) > ROTATION_TOLERANCE:
        raise DataError(source, f"rotation has determinant {det:.4g}, expected +1 (left-handed?)")


def validate_pose(T: np.ndarray, source: str | Path | None) -> np.ndarray:
    """Check a 4x4 rigid transform and return it as float64."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise DataError(source, f"pose must be 4x4, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise DataError(source, "pose has NaN or infinite values")
    validate_rotation(T[:3, :3], source)
    if np.abs(T[3] - np.array([0.0, 0.0, 0.0, 1.0])).max() > 1e-6:
        raise DataError(source, f"pose's last row must be 0 0 0 1, got {T[3].tolist()}")
    return T


def rigid_mask(T: np.ndarray) -> np.ndarray:
    """Per pose of an (N, 4, 4) stack: finite, a rotation (orthonormal, det +1, within
    ``ROTATION_TOLERANCE``) and a last row of 0 0 0 1 (vectorised ``validate_pose``, as a mask)."""
    T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
    finite = np.asarray(np.isfinite(T).all(axis=(1, 2)))
    safe = np.where(finite[:, None, None], T, np.eye(4))
    R = safe[:, :3, :3]
    ortho = np.abs(np.einsum("nki,nkj->nij", R, R) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R) if len(R) else np.ones(0)
    last = np.abs(safe[:, 3] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    return finite & (ortho <= ROTATION_TOLERANCE) & (np.abs(det - 1.0) <= ROTATION_TOLERANCE) & (last <= 1e-6)


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform, without a general matrix inverse."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def pose_from(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The 4x4 transform x -> R x + t."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def quaternion_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion given w first (the datasets' and ACE's order)."""
    # lazy: loads scipy ~1.4 s (cold); not every user of this module needs it
    from scipy.spatial.transform import Rotation  # here, not at import: the store's readers load this module

    w, x, y, z = np.asarray(q_wxyz, dtype=np.float64)
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def quaternions_to_matrices(q_wxyz: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices of (N, 4) quaternions given w first, in one call (a pose file of
    thousands of lines converts in milliseconds instead of seconds)."""
    q = np.asarray(q_wxyz, dtype=np.float64).reshape(-1, 4)
    if not len(q):
        return np.zeros((0, 3, 3))
    # lazy: loads scipy ~1.4 s (cold); not every user of this module needs it
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()


# -- pseudo ground truth in the format of the "Limits of Pseudo Ground Truth" release --------------------


@dataclass(frozen=True)
class PgtEntry:
    """One line of a pseudo-ground-truth file: the image's name as written, its camera-to-world
    pose, the focal length in px it gives (None without one) and where the line stands."""

    name: str
    cam_to_world: np.ndarray
    focal: float | None
    where: str


def read_pgt_lines(paths: Iterable[Path]) -> list[PgtEntry]:
    """The lines of pseudo-ground-truth files (``rgb_file qw qx qy qz tx ty tz [f]``: world-to-camera,
    ``p_cam = R(q) p_world + t``, quaternion w first, ``f`` the RGB focal length in px), as the
    release writes them for 7-Scenes and 12-Scenes, train and test files alike. A file without a
    line, a malformed line or a bad pose is a DataError naming the file and line."""
    entries: list[PgtEntry] = []
    for path in paths:
        count = 0
        # a release file holds one line per image: 7,000 lines (redkitchen's train) are about 700 kB
        for line_no, line in enumerate(read_regular_text(Path(path), MAX_PGT_BYTES).splitlines(), start=1):
            fields = line.split()
            if not fields or fields[0].startswith("#"):
                continue
            where = f"{path}:{line_no}"
            if len(fields) not in (8, 9):
                raise DataError(where, f"expected 'IMAGE QW QX QY QZ TX TY TZ [F]' (8 or 9 fields), got {len(fields)}")
            try:
                values = np.array([float(v) for v in fields[1:]])
            except ValueError:
                raise DataError(where, "non-numeric value in the pose") from None
            if not np.all(np.isfinite(values)):
                raise DataError(where, "pose has NaN or infinite values")
            if np.linalg.norm(values[:4]) < 1e-6:
                raise DataError(where, "quaternion has zero length")
            focal = float(values[7]) if len(values) == 8 else None
            if focal is not None and focal <= 0:
                raise DataError(where, f"focal length must be positive, got {focal:g}")
            world_to_cam = pose_from(quaternion_to_matrix(values[:4]), values[4:7])
            entries.append(PgtEntry(fields[0], validate_pose(invert_pose(world_to_cam), where), focal, where))
            count += 1
        if count == 0:
            raise DataError(path, "no poses listed")
    return entries


def match_pgt(frames: Sequence, entries: Sequence[PgtEntry]) -> tuple[dict[str, PgtEntry], list[PgtEntry]]:
    """stem -> its pseudo-ground-truth entry, for planned frames (``ace_layout.PlannedFrame``), by the one
    frame-name rule (``datasets.frame_names``); and the entries that name no frame of the raw scene (a
    release file lists every sequence; the raw folder may hold fewer): never matched to a frame of
    another sequence. A line naming two frames, or a frame named twice, is a DataError naming the line."""

    named = [SimpleNamespace(id=f.stem, image=Path(f.source_name or f.stem), source_name=f.source_name)
             for f in frames]
    index = FrameIndex(named)
    matched: dict[str, PgtEntry] = {}
    unheld: list[PgtEntry] = []
    for entry in entries:
        hit = index.lookup(entry.name)
        if not hit:
            unheld.append(entry)
            continue
        stem = index.find(entry.name, entry.where).id  # raises when the name is ambiguous
        if stem in matched:
            raise DataError(entry.where, f"frame {entry.name!r} already listed in {matched[stem].where}")
        matched[stem] = entry
    return matched, unheld


#: The two pseudo ground truths of 7-Scenes and 12-Scenes (``gt_source`` in scene.json): the poses as the
#: datasets ship them (depth-based SLAM: KinectFusion, BundleFusion) and the release's SfM poses.
GT_DSLAM = "D-SLAM"
GT_SFM = "SfM"
_GT_FOLDERS = {"sfm": GT_SFM, "dslam": GT_DSLAM}


def pgt_source(paths: Sequence[Path], given: str | None = None) -> str:
    """Which pseudo ground truth pose files hold: ``given``, else what their folder says in the
    release's layout (``pgt/sfm/...`` or ``pgt/dslam/...``), else SfM (what such files usually are)."""
    if given:
        return given
    found = {_GT_FOLDERS[part.lower()] for p in paths for part in Path(p).parts if part.lower() in _GT_FOLDERS}
    return found.pop() if len(found) == 1 else GT_SFM


def gt_slug(gt_source: str) -> str:
    """``SfM`` -> ``sfm``, ``D-SLAM`` -> ``dslam``: the suffix of a scene's default name under that ground truth."""
    return "".join(ch for ch in gt_source.lower() if ch.isalnum()) or "gt"
