"""Rigid transforms: the one place that checks, inverts and builds 4x4 poses.

Conventions (docs/poses.md): a pose is a 4x4 rigid transform in metres; a frame's pose is
camera-to-world with OpenCV camera axes (x right, y down, z forward); quaternions are (w, x, y, z).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from scrbench.errors import DataError

#: Largest allowed |R^T R - I| entry and |det R - 1|. Pose files store 6-9 decimals; 1e-4 accepts
#: them and rejects matrices that are not rotations (scaled, sheared, reflected).
ROTATION_TOLERANCE = 1e-4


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
    finite = np.isfinite(T).all(axis=(1, 2))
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
    w, x, y, z = np.asarray(q_wxyz, dtype=np.float64)
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def quaternions_to_matrices(q_wxyz: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices of (N, 4) quaternions given w first, in one call (a pose file of
    thousands of lines converts in milliseconds instead of seconds)."""
    q = np.asarray(q_wxyz, dtype=np.float64).reshape(-1, 4)
    if not len(q):
        return np.zeros((0, 3, 3))
    return Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
