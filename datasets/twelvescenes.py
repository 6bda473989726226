"""Stanford 12-Scenes, raw (as downloaded and unpacked), and its conversion to the ACE layout.

The release ships one zip per building (``apt1``, ``apt2``, ``office1``, ``office2``); a raw scene
is one room folder in it (e.g. ``apt1/kitchen``) holding ``info.txt`` (``key = value`` lines:
``m_colorWidth``, ``m_colorHeight`` and ``m_calibrationColorIntrinsic``, a row-major 4x4 whose
top-left 3x3 is the colour camera's K), ``split.txt`` (its first line, ``sequence0 [frames=N]
...``, says that the first N frames are the test sequence) and ``data/`` with
``frame-NNNNNN.color.jpg`` and ``frame-NNNNNN.pose.txt`` (4x4 camera-to-world, metres).

The conversion follows ACE's setup: frames in index order, the first N queries and the rest
mapping; one focal length, the mean of fx and fy, with the principal point at the image centre;
images resized to 480 px height with the focal scaled alike. Frames whose pose the capture lost
(the file holds infinities, written as ``-1.#INF`` by the capture software, or NaNs, or is all
zeros) are dropped and counted.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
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
    read_text_lines,
)
from scrbench.datasets.images import load_rgb
from scrbench.datasets.poses import GT_DSLAM, gt_slug, pgt_source, read_pgt_lines, validate_pose
from scrbench.errors import DataError

INFO_FILE = "info.txt"
SPLIT_FILE = "split.txt"
DATA_DIR = "data"
COLOR_SUFFIX = ".color.jpg"
#: Building -> rooms, as the release names them (scene names are ``<building>_<room>``).
BUILDINGS = {
    "apt1": ("kitchen", "living"),
    "apt2": ("bed", "kitchen", "living", "luke"),
    "office1": ("gates362", "gates381", "lounge", "manolis"),
    "office2": ("5a", "5b"),
}
SCENES = tuple(f"{building}_{room}" for building, rooms in BUILDINGS.items() for room in rooms)
_FRAMES = re.compile(r"frames\s*=\s*(\d+)")
LOST_POSE = "pose marked invalid (lost tracking: infinite, NaN or all-zero matrix)"


def is_12scenes_raw(path: Path) -> bool:
    path = Path(path)
    return (path / INFO_FILE).is_file() and (path / SPLIT_FILE).is_file() and (path / DATA_DIR).is_dir()


def read_info(path: Path) -> tuple[tuple[int, int], float]:
    """(colour image width, height) and ACE's focal length (mean of fx and fy) from ``info.txt``."""
    fields: dict[str, str] = {}
    for line in read_text_lines(path):
        key, sep, value = line.partition("=")
        if sep:
            fields[key.strip()] = value.strip()
    for key in ("m_colorWidth", "m_colorHeight", "m_calibrationColorIntrinsic"):
        if key not in fields:
            raise DataError(path, f"no {key} line")
    try:
        width, height = int(fields["m_colorWidth"]), int(fields["m_colorHeight"])
    except ValueError:
        raise DataError(path, f"image size must be integers, got {fields['m_colorWidth']!r} x "
                              f"{fields['m_colorHeight']!r}") from None
    if width <= 0 or height <= 0:
        raise DataError(path, f"image size must be positive, got {width} x {height}")
    try:
        K = [float(v) for v in fields["m_calibrationColorIntrinsic"].split()]
    except ValueError:
        raise DataError(path, "non-numeric value in m_calibrationColorIntrinsic") from None
    if len(K) != 16:
        raise DataError(path, f"m_calibrationColorIntrinsic must hold 16 numbers (a 4x4), got {len(K)}")
    fx, fy = K[0], K[5]
    if not (math.isfinite(fx) and math.isfinite(fy) and fx > 0 and fy > 0):
        raise DataError(path, f"focal lengths must be positive, got fx={fx:g} fy={fy:g}")
    return (width, height), (fx + fy) / 2.0


def read_test_count(path: Path) -> int:
    """N of the first line's ``[frames=N]``: the first N frames are the queries."""
    lines = [line for line in read_text_lines(path) if line.strip()]
    if not lines:
        raise DataError(path, "empty file")
    match = _FRAMES.search(lines[0])
    if match is None:
        raise DataError(f"{path}:1", f"expected 'sequence0 [frames=N] ...', got {lines[0].strip()!r}")
    return int(match.group(1))


def read_12scenes_pose(path: Path) -> np.ndarray | None:
    """Camera-to-world 4x4, or None when the capture marked the pose invalid (lost tracking)."""
    tokens = " ".join(read_text_lines(path)).split()
    if len(tokens) != 16:
        raise DataError(path, f"pose must hold 16 numbers (a 4x4 matrix), got {len(tokens)}")
    values = []
    for token in tokens:
        try:
            values.append(float(token))
        except ValueError:
            # MSVC prints infinities and NaNs as -1.#INF, 1.#QNAN, -1.#IND
            if "#" in token or token.lower().lstrip("+-") in ("inf", "nan", "infinity"):
                return None
            raise DataError(path, f"non-numeric value {token!r}") from None
    T = np.array(values).reshape(4, 4)
    if not np.all(np.isfinite(T)) or not np.any(T):
        return None
    return validate_pose(T, path)


def scene_name(raw_scene: Path) -> str:
    """``apt1/kitchen`` -> ``apt1_kitchen``; a room folder outside a known building keeps its name."""
    raw_scene = Path(raw_scene).resolve()
    if raw_scene.parent.name in BUILDINGS:
        return f"{raw_scene.parent.name}_{raw_scene.name}"
    return raw_scene.name


def plan_12scenes(raw_scene: Path, pgt_files: Sequence[Path] = (),
                  ) -> tuple[list[PlannedFrame], dict[str, int], dict[str, Any]]:
    """The frames to write (at the raw images' resolution), the counts of dropped frames, and what
    scene.json records of the pose lines (``ace_layout.apply_pgt``). With
    ``pgt_files`` (the release's format, e.g. ``pgt/sfm/12scenes/apt1_kitchen_{train,test}.txt``) their
    poses and focal lengths replace the shipped ones (``ace_layout.apply_pgt``); the split stays."""
    raw_scene = Path(raw_scene)
    size, focal = read_info(raw_scene / INFO_FILE)
    n_test = read_test_count(raw_scene / SPLIT_FILE)
    data = raw_scene / DATA_DIR
    images = sorted(data.glob(f"frame-*{COLOR_SUFFIX}"))
    if not images:
        raise DataError(data, f"no frame-*{COLOR_SUFFIX} images")
    if n_test >= len(images):
        raise DataError(raw_scene / SPLIT_FILE, f"{n_test} test frames leave none of the {len(images)} for mapping")
    width, height = size
    K = np.array([[focal, 0.0, width / 2.0], [0.0, focal, height / 2.0], [0.0, 0.0, 1.0]])
    dropped = {LOST_POSE: 0}
    frames: list[PlannedFrame] = []
    sized: set[str] = set()
    for index, image in enumerate(images):
        stem = image.name.removesuffix(COLOR_SUFFIX)
        cam_to_world = read_12scenes_pose(data / f"{stem}.pose.txt")
        if cam_to_world is None:
            dropped[LOST_POSE] += 1
            continue
        split = "test" if index < n_test else "train"
        if split not in sized:  # one header read per split: a capture has one image size
            sized.add(split)
            actual = image_size(image)
            if actual != size:
                raise DataError(image, f"image is {actual[0]}x{actual[1]}, {INFO_FILE} says {width}x{height}")
        frames.append(PlannedFrame(
            split=split,
            stem=stem,
            K=K,
            cam_to_world=cam_to_world,
            size=size,
            load=partial(load_rgb, image),
            copy_source=image,
            source_name=f"{DATA_DIR}/{image.name}",
        ))
    found: dict[str, Any] = {}
    if pgt_files:
        frames, no_pgt, found = apply_pgt(frames, read_pgt_lines(pgt_files))
        dropped.update(no_pgt)
    return frames, dropped, found


def prepare_12scenes(
    raw_scene: Path, out: Path, height: int = 480, name: str | None = None, progress: bool = True,
    pgt_files: Sequence[Path] = (), gt_source: str | None = None,
) -> PrepareReport:
    """Convert a raw 12-Scenes room folder to the ACE layout at ``height`` px: with the poses as shipped
    (``gt_source`` D-SLAM, BundleFusion's), or with pseudo-ground-truth files (``pgt_files``; the scene
    named ``<building>_<room>-<gt>``, e.g. ``apt1_kitchen-sfm``, unless ``name`` is given)."""
    pgt_files = [Path(p) for p in pgt_files]
    base = scene_name(Path(raw_scene))
    source = pgt_source(pgt_files, gt_source) if pgt_files else gt_source or GT_DSLAM
    extra = {"pose_files": [str(p.resolve()) for p in pgt_files]} if pgt_files else {}
    return prepare_from(raw_scene, out, dataset="12scenes", plan=lambda raw: plan_12scenes(raw, pgt_files),
                        height=height, progress=progress,
                        name=name or (f"{base}-{gt_slug(source)}" if pgt_files else base),
                        gt_source=source, dataset_scene=base, **extra)
