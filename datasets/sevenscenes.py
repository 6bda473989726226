"""Microsoft 7-Scenes, raw (as downloaded and unpacked), and its conversion to the ACE layout.

A raw scene (e.g. ``chess/``) holds ``TrainSplit.txt`` and ``TestSplit.txt`` naming sequences
(``sequence1`` -> folder ``seq-01``) and one folder per sequence with ``frame-NNNNNN.color.png``
(640x480 RGB), ``frame-NNNNNN.depth.png`` (16-bit millimetres from the depth sensor, 65535 =
no reading) and ``frame-NNNNNN.pose.txt`` (4x4 camera-to-world, metres). The release ships each
sequence as ``seq-NN.zip`` inside the scene's zip; ``scrbench download 7scenes`` unpacks them.

The conversion follows ACE's setup: frames named ``seq-NN-frame-NNNNNN``, one focal length of
525 px with the principal point at the image centre, no resizing at the default 480 px height.
Pose variants (``PoseVariant``):

- ``original``: the poses as shipped (they track the depth sensor);
- ``calibrated``: registered to the RGB sensor with the published depth-to-RGB extrinsics (the
  variant ACE's setup calls "calibrated");
- ``pgt``: pseudo ground truth from SfM, read from user-supplied files in the format of the
  "Limits of Pseudo Ground Truth" release (see ``read_pgt_poses``); frames without a pgt pose are
  dropped and counted. A focal length given in the file replaces the 525 px default.

Depth maps are kept on request (``depth=True``), converted to the ACE layout's convention (0 = no
depth). They stay in the depth sensor's view as 7-Scenes ships them (not re-projected into the RGB
camera).
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from enum import Enum
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from scrbench.datasets.ace_layout import (
    PlannedFrame,
    PrepareReport,
    image_size,
    prepare_from,
    read_pose_file,
    read_text_lines,
)
from scrbench.datasets.images import DEPTH_SCALE, load_depth, load_rgb
from scrbench.datasets.listed import listed_path
from scrbench.datasets.poses import invert_pose, validate_pose
from scrbench.errors import DataError

SPLIT_FILES = {"train": "TrainSplit.txt", "test": "TestSplit.txt"}
SCENES = ("chess", "fire", "heads", "office", "pumpkin", "redkitchen", "stairs")
#: ACE's focal length for the 640x480 RGB images (principal point at the centre).
FOCAL_LENGTH = 525.0
#: 7-Scenes writes this depth value where the sensor had no reading.
INVALID_DEPTH = 65535
#: Depth-sensor-to-RGB-sensor transform of the Kinect (published calibration, as ACE's setup uses it).
DEPTH_TO_RGB = np.array([
    [9.9996518012567637e-01, 2.6765126468950343e-03, -7.9041012313000904e-03, -2.5558943178152542e-02],
    [-2.7409311281316700e-03, 9.9996302803027592e-01, -8.1504520778013286e-03, 1.0109636268061706e-04],
    [7.8819942130445332e-03, 8.1718328771890631e-03, 9.9993554558014031e-01, 2.0318321729487039e-03],
    [0.0, 0.0, 0.0, 1.0],
])
COLOR_SUFFIX = ".color.png"
_SEQUENCE = re.compile(r"^sequence(\d+)$", re.IGNORECASE)


class PoseVariant(str, Enum):
    ORIGINAL = "original"
    CALIBRATED = "calibrated"
    PGT = "pgt"


def is_7scenes_raw(path: Path) -> bool:
    return all((Path(path) / name).is_file() for name in SPLIT_FILES.values())


def read_split_file(path: Path) -> list[str]:
    """Sequence folder names (``seq-01``, ...) listed in ``TrainSplit.txt`` / ``TestSplit.txt``."""
    sequences = []
    for line_no, line in enumerate(read_text_lines(path), start=1):
        text = line.strip()
        if not text:
            continue
        match = _SEQUENCE.match(text)
        if match is None:
            raise DataError(f"{path}:{line_no}", f"expected 'sequenceN', got {text!r}")
        sequences.append(f"seq-{int(match.group(1)):02d}")
        listed_path(Path(path).parent, sequences[-1], f"{path}:{line_no}")  # a link out is refused
    if not sequences:
        raise DataError(path, "no sequences listed")
    return sequences


def _base_name(name: str) -> str:
    """``seq-01/frame-000000.color.png`` -> ``seq-01/frame-000000`` (the pgt files' key)."""
    name = name.replace("\\", "/")
    folder, _, file = name.rpartition("/")
    stem = file.split(".")[0]
    return f"{folder}/{stem}" if folder else stem


def read_pgt_poses(paths: Iterable[Path]) -> dict[str, tuple[np.ndarray, float | None]]:
    """``seq-NN/frame-NNNNNN`` -> (camera-to-world 4x4, focal or None) from pseudo-ground-truth files.

    Each line: ``IMAGE QW QX QY QZ TX TY TZ [F]``, a world-to-camera rotation quaternion (w first)
    and translation, and optionally the focal length in pixels. Several files (train and test)
    merge; a frame listed twice is an error.
    """
    poses: dict[str, tuple[np.ndarray, float | None]] = {}
    origin: dict[str, str] = {}
    for path in paths:
        count = 0
        for line_no, line in enumerate(read_text_lines(path), start=1):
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
            qw, qx, qy, qz = values[:4]
            if np.linalg.norm(values[:4]) < 1e-6:
                raise DataError(where, "quaternion has zero length")
            world_to_cam = np.eye(4)
            world_to_cam[:3, :3] = Rotation.from_quat([qx, qy, qz, qw]).as_matrix()
            world_to_cam[:3, 3] = values[4:7]
            focal = float(values[7]) if len(values) == 8 else None
            if focal is not None and focal <= 0:
                raise DataError(where, f"focal length must be positive, got {focal:g}")
            key = _base_name(fields[0])
            if key in poses:
                raise DataError(where, f"frame {key!r} already listed in {origin[key]}")
            poses[key] = (validate_pose(invert_pose(world_to_cam), where), focal)
            origin[key] = where
            count += 1
        if count == 0:
            raise DataError(path, "no poses listed")
    return poses


def load_7scenes_depth(path: Path) -> np.ndarray:
    """A 7-Scenes depth PNG as float32 metres with 0 where the sensor had no reading."""
    depth = load_depth(path)
    # The same conversion as load_depth's, so the comparison is exact.
    invalid = np.array([INVALID_DEPTH], dtype=np.uint16).astype(np.float32) / DEPTH_SCALE
    depth[depth == invalid[0]] = 0.0
    return depth


def _sequence_frames(raw_scene: Path, sequence: str) -> list[Path]:
    folder = raw_scene / sequence
    if not folder.is_dir():
        if (raw_scene / f"{sequence}.zip").is_file():
            raise DataError(folder, f"sequence not unpacked (found {sequence}.zip; unzip it here, or use "
                                    "`scrbench download 7scenes --archive` on the scene's zip)")
        raise DataError(folder, "sequence folder not found")
    images = sorted(folder.glob(f"frame-*{COLOR_SUFFIX}"))
    if not images:
        raise DataError(folder, f"no frame-*{COLOR_SUFFIX} images")
    return images


def plan_7scenes(
    raw_scene: Path,
    variant: PoseVariant = PoseVariant.ORIGINAL,
    pgt_files: Iterable[Path] = (),
    depth: bool = False,
) -> tuple[list[PlannedFrame], dict[str, int]]:
    """The frames to write (at the raw images' resolution) and the counts of dropped frames."""
    raw_scene = Path(raw_scene)
    variant = PoseVariant(variant)
    pgt_files = list(pgt_files)
    if variant is PoseVariant.PGT and not pgt_files:
        raise DataError(raw_scene, "the pgt pose variant needs the pseudo-ground-truth pose files")
    pgt = read_pgt_poses(pgt_files) if variant is PoseVariant.PGT else {}
    frames: list[PlannedFrame] = []
    dropped = {"no pseudo-ground-truth pose": 0}
    seen: dict[str, str] = {}
    for split, filename in SPLIT_FILES.items():
        for sequence in read_split_file(raw_scene / filename):
            if sequence in seen:
                raise DataError(raw_scene / filename, f"{sequence} is also listed in {seen[sequence]}")
            seen[sequence] = filename
            for image in _sequence_frames(raw_scene, sequence):
                frame_name = image.name.removesuffix(COLOR_SUFFIX)
                focal = FOCAL_LENGTH
                if variant is PoseVariant.PGT:
                    entry = pgt.get(f"{sequence}/{frame_name}")
                    if entry is None:
                        dropped["no pseudo-ground-truth pose"] += 1
                        continue
                    cam_to_world, pgt_focal = entry
                    focal = pgt_focal or FOCAL_LENGTH
                else:
                    cam_to_world = read_pose_file(image.with_name(f"{frame_name}.pose.txt"))
                    if variant is PoseVariant.CALIBRATED:
                        cam_to_world = validate_pose(cam_to_world @ invert_pose(DEPTH_TO_RGB), image)
                width, height = image_size(image)
                K = np.array([[focal, 0.0, width / 2.0], [0.0, focal, height / 2.0], [0.0, 0.0, 1.0]])
                depth_path = image.with_name(f"{frame_name}.depth.png")
                if depth and not depth_path.is_file():
                    raise DataError(depth_path, "file not found (depth maps were asked for)")
                frames.append(PlannedFrame(
                    split=split,
                    stem=f"{sequence}-{frame_name}",
                    K=K,
                    cam_to_world=cam_to_world,
                    size=(width, height),
                    load=lambda image=image: load_rgb(image),
                    copy_source=image,
                    load_depth=(lambda path=depth_path: load_7scenes_depth(path)) if depth else None,
                    source_name=f"{sequence}/{image.name}",
                ))
    return frames, dropped


_GT_SOURCES = {
    PoseVariant.ORIGINAL: "KinectFusion (7-Scenes poses as shipped, depth sensor)",
    PoseVariant.CALIBRATED: "KinectFusion (7-Scenes poses registered to the RGB sensor)",
    PoseVariant.PGT: "SfM pseudo ground truth (user-supplied pose files)",
}


def prepare_7scenes(
    raw_scene: Path,
    out: Path,
    height: int = 480,
    variant: PoseVariant | str = PoseVariant.ORIGINAL,
    pgt_files: Iterable[Path] = (),
    depth: bool = False,
    progress: bool = True,
) -> PrepareReport:
    """Convert a raw 7-Scenes scene to the ACE layout (see the module docstring for the variants)."""
    variant = PoseVariant(variant)
    pgt_files = [Path(p) for p in pgt_files]
    extra = {"pose_files": [str(p.resolve()) for p in pgt_files]} if pgt_files else {}
    return prepare_from(raw_scene, out, dataset="7scenes", gt_source=_GT_SOURCES[variant],
                        plan=lambda raw: plan_7scenes(raw, variant, pgt_files, depth), height=height,
                        progress=progress, pose_variant=variant.value, **extra)
