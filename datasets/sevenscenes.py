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
- ``pgt``: pseudo ground truth read from files in the format of the "Limits of Pseudo Ground
  Truth" release (``datasets.poses.read_pgt_lines``; its SfM poses, or its D-SLAM ones in the same
  format), each line finding its frame by the one frame-name rule; frames without a pose are
  dropped and counted. A focal length given in the file replaces the 525 px default.

Depth maps are kept on request (``depth=True``), converted to the ACE layout's convention (0 = no
depth). With the shipped poses (which track the depth sensor) they stay in the depth sensor's view
as 7-Scenes ships them; with RGB-camera poses (``calibrated``, ``pgt``) they are registered to the
RGB camera with the published calibration (``register_depth_to_rgb``), as DCRE needs them
(``depth_registered`` in scene.json).
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from enum import Enum
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from scrbench.datasets.ace_layout import (
    PlannedFrame,
    PrepareReport,
    apply_pgt,
    image_size,
    prepare_from,
    read_pose_file,
    read_text_lines,
)
from scrbench.datasets.images import DEPTH_SCALE, load_depth, load_rgb
from scrbench.datasets.listed import listed_path
from scrbench.datasets.poses import (
    GT_DSLAM,
    gt_slug,
    invert_pose,
    pgt_source,
    read_pgt_lines,
    validate_pose,
)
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
#: Focal length of the Kinect's depth sensor (principal point at the depth map's centre), as the
#: "Limits of Pseudo Ground Truth" release registers 7-Scenes' depth to the RGB camera with it.
DEPTH_FOCAL_LENGTH = 585.0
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


def load_7scenes_depth(path: Path) -> np.ndarray:
    """A 7-Scenes depth PNG as float32 metres with 0 where the sensor had no reading."""
    depth = load_depth(path)
    # The same conversion as load_depth's, so the comparison is exact.
    invalid = np.array([INVALID_DEPTH], dtype=np.uint16).astype(np.float32) / DEPTH_SCALE
    depth[depth == invalid[0]] = 0.0
    return depth


def register_depth_to_rgb(depth_m: np.ndarray, rgb_size: tuple[int, int]) -> np.ndarray:
    """A depth map of the depth sensor re-rendered in the RGB camera, as DCRE needs it: every valid
    depth pixel is back-projected with the depth sensor's intrinsics (``DEPTH_FOCAL_LENGTH``, centred),
    moved into the RGB camera by the published ``DEPTH_TO_RGB`` and projected with ACE's RGB
    intrinsics (``FOCAL_LENGTH``, centred); where several points land in one pixel the nearest wins,
    pixels no point reaches have no depth (0). Returns HxW metres at ``rgb_size`` (width, height)."""
    depth = np.asarray(depth_m, dtype=np.float64)
    h, w = depth.shape
    width, height = rgb_size
    rows, cols = np.nonzero(depth > 0)
    z = depth[rows, cols]
    # back-project at pixel centres with the depth sensor's intrinsics
    points = np.stack([(cols + 0.5 - w / 2.0) / DEPTH_FOCAL_LENGTH * z,
                       (rows + 0.5 - h / 2.0) / DEPTH_FOCAL_LENGTH * z, z])
    # depth sensor -> RGB camera coordinates
    rgb = DEPTH_TO_RGB[:3, :3] @ points + DEPTH_TO_RGB[:3, 3:4]
    front = rgb[2] > 1e-6
    rgb = rgb[:, front]
    # project into the RGB image; the pixel a point falls in
    u = np.floor(FOCAL_LENGTH * rgb[0] / rgb[2] + width / 2.0).astype(np.int64)
    v = np.floor(FOCAL_LENGTH * rgb[1] / rgb[2] + height / 2.0).astype(np.int64)
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    out = np.full(height * width, np.inf)
    np.minimum.at(out, v[inside] * width + u[inside], rgb[2, inside])  # z-buffer: the nearest point
    out[~np.isfinite(out)] = 0.0
    return out.reshape(height, width).astype(np.float32)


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


def _depth_loader(path: Path, rgb_size: tuple[int, int], registered: bool):
    """What ``PlannedFrame.load_depth`` calls: the depth map as shipped, or registered to the RGB camera."""
    if registered:
        return lambda: register_depth_to_rgb(load_7scenes_depth(path), rgb_size)
    return lambda: load_7scenes_depth(path)


def plan_7scenes(
    raw_scene: Path,
    variant: PoseVariant = PoseVariant.ORIGINAL,
    pgt_files: Iterable[Path] = (),
    depth: bool = False,
) -> tuple[list[PlannedFrame], dict[str, int], dict[str, Any]]:
    """The frames to write (at the raw images' resolution), the counts of dropped frames, and what
    scene.json records of the pose lines (``apply_pgt``)."""
    raw_scene = Path(raw_scene)
    variant = PoseVariant(variant)
    pgt_files = list(pgt_files)
    if variant is PoseVariant.PGT and not pgt_files:
        raise DataError(raw_scene, "the pgt pose variant needs the pseudo-ground-truth pose files")
    pgt_entries = read_pgt_lines(pgt_files) if variant is PoseVariant.PGT else []
    registered = variant is not PoseVariant.ORIGINAL  # RGB-camera poses: depth goes into the RGB camera too
    frames: list[PlannedFrame] = []
    seen: dict[str, str] = {}
    for split, filename in SPLIT_FILES.items():
        for sequence in read_split_file(raw_scene / filename):
            if sequence in seen:
                raise DataError(raw_scene / filename, f"{sequence} is also listed in {seen[sequence]}")
            seen[sequence] = filename
            for image in _sequence_frames(raw_scene, sequence):
                frame_name = image.name.removesuffix(COLOR_SUFFIX)
                cam_to_world = np.eye(4)
                if variant is not PoseVariant.PGT:
                    cam_to_world = read_pose_file(image.with_name(f"{frame_name}.pose.txt"))
                    if variant is PoseVariant.CALIBRATED:
                        cam_to_world = validate_pose(cam_to_world @ invert_pose(DEPTH_TO_RGB), image)
                width, height = image_size(image)
                K = np.array([[FOCAL_LENGTH, 0.0, width / 2.0], [0.0, FOCAL_LENGTH, height / 2.0], [0.0, 0.0, 1.0]])
                depth_path = image.with_name(f"{frame_name}.depth.png")
                if depth and not depth_path.is_file():
                    raise DataError(depth_path, "file not found (depth maps were asked for)")
                frames.append(PlannedFrame(
                    split=split,
                    stem=f"{sequence}-{frame_name}",
                    K=K,
                    cam_to_world=cam_to_world,
                    size=(width, height),
                    load=partial(load_rgb, image),
                    copy_source=image,
                    load_depth=_depth_loader(depth_path, (width, height), registered) if depth else None,
                    source_name=f"{sequence}/{image.name}",
                ))
    dropped: dict[str, int] = {}
    found: dict[str, Any] = {}
    if variant is PoseVariant.PGT:
        frames, dropped, found = apply_pgt(frames, pgt_entries)
    return frames, dropped, found


_GT_SOURCES = {
    PoseVariant.ORIGINAL: GT_DSLAM,  # KinectFusion, tracking the depth sensor
    PoseVariant.CALIBRATED: f"{GT_DSLAM}, RGB-registered",
}


def prepare_7scenes(
    raw_scene: Path,
    out: Path,
    height: int = 480,
    variant: PoseVariant | str = PoseVariant.ORIGINAL,
    pgt_files: Iterable[Path] = (),
    depth: bool = False,
    progress: bool = True,
    name: str | None = None,
    gt_source: str | None = None,
) -> PrepareReport:
    """Convert a raw 7-Scenes scene to the ACE layout (see the module docstring for the variants).

    ``gt_source`` (scene.json) says which ground truth the poses are: D-SLAM for the shipped poses,
    and for pose files ``gt_source`` or what their release folder says (``pgt_source``).
    Under pose files the scene is named ``<scene>-<gt>`` (``chess-sfm``) unless ``name`` is given, so
    that one suite holds the scene under both ground truths; ``dataset_scene`` keeps ``chess``."""
    variant = PoseVariant(variant)
    pgt_files = [Path(p) for p in pgt_files]
    extra = {"pose_files": [str(p.resolve()) for p in pgt_files]} if pgt_files else {}
    source = pgt_source(pgt_files, gt_source) if variant is PoseVariant.PGT else gt_source or _GT_SOURCES[variant]
    base = Path(raw_scene).resolve().name
    if name is None and variant is PoseVariant.PGT:
        name = f"{base}-{gt_slug(source)}"
    return prepare_from(raw_scene, out, dataset="7scenes", gt_source=source, name=name,
                        plan=lambda raw: plan_7scenes(raw, variant, pgt_files, depth), height=height,
                        progress=progress, pose_variant=variant.value, dataset_scene=base,
                        depth_registered=bool(depth and variant is not PoseVariant.ORIGINAL), **extra)
