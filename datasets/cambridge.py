"""Cambridge Landmarks, raw (as downloaded), and its conversion to the ACE layout.

A raw scene holds ``dataset_train.txt`` / ``dataset_test.txt`` (3 header lines, then
``seqN/frameNNNNN.png X Y Z W P Q R``: the camera centre and the world-to-camera rotation as a
quaternion, w first), ``reconstruction.nvm`` (the VisualSFM model: its camera list gives each
image's focal length in pixels) and the images. The conversion follows ACE's setup: camera-to-world
rotation R(q)^T with the centre as translation, images resized to 480 px height, the focal scaled
with the height, the principal point at the image centre, and frames with an absurd translation
(a coordinate beyond 10 km) or absent from the nvm dropped.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from scrbench.datasets.ace_layout import PlannedFrame, PrepareReport, image_size, prepare_from, read_text_lines
from scrbench.datasets.images import load_rgb
from scrbench.datasets.listed import listed_path
from scrbench.datasets.poses import quaternion_to_matrix, validate_pose
from scrbench.errors import DataError

SPLIT_FILES = {"train": "dataset_train.txt", "test": "dataset_test.txt"}
NVM_FILE = "reconstruction.nvm"
HEADER_LINES = 3
#: ACE drops frames whose camera centre has a coordinate beyond this (metres): broken SfM poses.
MAX_TRANSLATION = 10000.0


@dataclass(frozen=True)
class CambridgeEntry:
    """One line of a split file: image path (relative to the scene), centre, quaternion (w, x, y, z)."""

    image: str
    center: np.ndarray
    quaternion_wxyz: np.ndarray
    source: str


def is_cambridge_raw(path: Path) -> bool:
    return all((Path(path) / name).is_file() for name in (*SPLIT_FILES.values(), NVM_FILE))


def read_split_file(path: Path) -> list[CambridgeEntry]:
    """Parse ``dataset_train.txt`` / ``dataset_test.txt``."""
    lines = read_text_lines(path)
    entries = []
    for line_no, line in enumerate(lines[HEADER_LINES:], start=HEADER_LINES + 1):
        fields = line.split()
        if not fields:
            continue
        where = f"{path}:{line_no}"
        if len(fields) != 8:
            raise DataError(where, f"expected 'IMAGE X Y Z W P Q R' (8 fields), got {len(fields)}")
        try:
            values = np.array([float(v) for v in fields[1:]])
        except ValueError:
            bad = next(v for v in fields[1:] if not _is_float(v))
            raise DataError(where, f"non-numeric value {bad!r}") from None
        if not np.all(np.isfinite(values)):
            raise DataError(where, "pose has NaN or infinite values")
        if np.linalg.norm(values[3:]) < 1e-6:
            raise DataError(where, "quaternion has zero length")
        entries.append(CambridgeEntry(fields[0], values[:3], values[3:], where))
    if not entries:
        raise DataError(path, "no frames listed")
    return entries


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_nvm_focals(path: Path) -> dict[str, float]:
    """Image path without extension -> focal length (px) from the camera list of an NVM_V3 file."""
    lines = read_text_lines(path)
    if not lines or not lines[0].startswith("NVM_V3"):
        raise DataError(path, "not an NVM_V3 file (first line must be 'NVM_V3')")
    index = 1
    while index < len(lines) and not lines[index].strip():
        index += 1
    try:
        count = int(lines[index].split()[0])
    except (IndexError, ValueError):
        raise DataError(f"{path}:{index + 1}", "expected the camera count") from None
    focals: dict[str, float] = {}
    for line_no in range(index + 2, index + 2 + count):
        fields = lines[line_no - 1].split() if line_no - 1 < len(lines) else []
        if len(fields) < 2:
            raise DataError(f"{path}:{line_no}", f"expected a camera line ({count} cameras announced)")
        try:
            focal = float(fields[1])
        except ValueError:
            raise DataError(f"{path}:{line_no}", f"non-numeric focal length {fields[1]!r}") from None
        if not np.isfinite(focal) or focal <= 0:
            raise DataError(f"{path}:{line_no}", f"focal length must be positive, got {fields[1]}")
        listed_path(Path(path).parent, fields[0], f"{path}:{line_no}")
        focals[str(Path(fields[0]).with_suffix("")).replace("\\", "/")] = focal
    return focals


def cambridge_cam_to_world(center: np.ndarray, quaternion_wxyz: np.ndarray) -> np.ndarray:
    """Camera-to-world 4x4 from a camera centre and a world-to-camera quaternion (w first)."""
    w, x, y, z = quaternion_wxyz
    T = np.eye(4)
    T[:3, :3] = quaternion_to_matrix(np.array([w, x, y, z])).T
    T[:3, 3] = center
    return T


def plan_cambridge(raw_scene: Path) -> tuple[list[PlannedFrame], dict[str, int]]:
    """The frames to write (at the raw images' resolution) and the counts of dropped frames."""
    raw_scene = Path(raw_scene)
    focals = read_nvm_focals(raw_scene / NVM_FILE)
    frames: list[PlannedFrame] = []
    dropped = {"absurd translation (|t| > 10000)": 0, "absent from reconstruction.nvm": 0}
    for split, filename in SPLIT_FILES.items():
        for entry in read_split_file(raw_scene / filename):
            key = str(Path(entry.image).with_suffix(""))
            if np.abs(entry.center).max() > MAX_TRANSLATION:
                dropped["absurd translation (|t| > 10000)"] += 1
                continue
            if key not in focals:
                dropped["absent from reconstruction.nvm"] += 1
                continue
            cam_to_world = validate_pose(cambridge_cam_to_world(entry.center, entry.quaternion_wxyz), entry.source)
            image = listed_path(raw_scene, entry.image, entry.source)
            width, height = image_size(image)
            focal = focals[key]
            K = np.array([[focal, 0.0, width / 2.0], [0.0, focal, height / 2.0], [0.0, 0.0, 1.0]])
            frames.append(
                PlannedFrame(
                    split=split,
                    stem=key.replace("/", "_"),
                    K=K,
                    cam_to_world=cam_to_world,
                    size=(width, height),
                    load=partial(load_rgb, image),
                    copy_source=image,
                    source_name=entry.image,
                )
            )
    counts = Counter(f.stem for f in frames)
    if counts and max(counts.values()) > 1:
        dup = next(stem for stem, n in counts.items() if n > 1)
        raise DataError(raw_scene, f"frame {dup!r} is listed twice")
    return frames, dropped


def prepare_cambridge(raw_scene: Path, out: Path, height: int = 480, progress: bool = True) -> PrepareReport:
    """Convert a raw Cambridge Landmarks scene to the ACE layout at ``height`` px.

    The nvm focal length is in pixels of the images as stored (1920x1080 in the release), so it is
    scaled by ``height`` / the stored image height. Idempotent and resumable (see
    ``write_prepared_scene``).
    """
    return prepare_from(raw_scene, out, dataset="cambridge", plan=plan_cambridge, height=height, progress=progress,
                        gt_source="SfM (VisualSFM reconstruction of Cambridge Landmarks)")
