"""Indoor6, raw (as downloaded), and its conversion to the ACE layout.

A raw scene holds ``images/image-NNNNNN.color.jpg`` with ``image-NNNNNN.pose.txt`` (3x4
world-to-camera, metres) and ``image-NNNNNN.intrinsics.txt`` (``W H f cx cy ...``; further fields,
e.g. the original file name, are ignored) and the split lists ``<scene>_train.txt``,
``<scene>_val.txt``, ``<scene>_test.txt``, one image per line (``image-000001.color.jpg``, the stem
``image-000001``, or a bare index are all accepted).

Split choice: mapping = train, queries = test, as the ACE / EGFS evaluations do; the validation
list is left out unless ``include_val`` is set (then it joins the mapping split).
"""

from __future__ import annotations

import re
from functools import partial
from pathlib import Path

import numpy as np

from scrbench.datasets.ace_layout import (
    PlannedFrame,
    PrepareReport,
    image_size,
    prepare_from,
    read_numbers,
    read_text_lines,
)
from scrbench.datasets.images import load_rgb
from scrbench.datasets.listed import listed_path
from scrbench.datasets.poses import invert_pose, validate_pose
from scrbench.datasets.scene import validate_intrinsics
from scrbench.errors import DataError

COLOR_SUFFIX = ".color.jpg"
_INDEX = re.compile(r"^\d+$")


def is_indoor6_raw(path: Path) -> bool:
    path = Path(path)
    return (path / "images").is_dir() and any(path.glob("*_test.txt"))


def split_list_path(raw_scene: Path, split: str) -> Path:
    """``<scene>_<split>.txt``; when the folder was renamed, the one ``*_<split>.txt`` it holds."""
    raw_scene = Path(raw_scene)
    named = raw_scene / f"{raw_scene.resolve().name}_{split}.txt"
    if named.is_file():
        return named
    candidates = sorted(raw_scene.glob(f"*_{split}.txt"))
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        raise DataError(named, "split list not found")
    raise DataError(raw_scene, f"several {split} lists: {', '.join(c.name for c in candidates)}")


def image_name(entry: str) -> str:
    """Normalise one split-list entry to the colour image's file name."""
    name = Path(entry.replace("\\", "/")).name
    if name.endswith(COLOR_SUFFIX):
        return name
    if _INDEX.match(name):
        return f"image-{int(name):06d}{COLOR_SUFFIX}"
    for suffix in (".jpg", ".color"):
        name = name.removesuffix(suffix)
    return name + COLOR_SUFFIX


def read_split_list(path: Path) -> list[str]:
    """Colour image names listed in a split file (first field of each non-empty, non-# line)."""
    lines = read_text_lines(path)
    names = []
    for line_no, line in enumerate(lines, start=1):
        if line.strip() and not line.startswith("#"):
            names.append(image_name(line.split()[0]))
            # the list lies in the raw scene, beside images/
            listed_path(Path(path).parent, f"images/{names[-1]}", f"{path}:{line_no}")
    if not names:
        raise DataError(path, "no images listed")
    return names


def read_indoor6_pose(path: Path) -> np.ndarray:
    """Camera-to-world 4x4 from a 3x4 (or 4x4) world-to-camera file."""
    values = read_numbers(path)
    if len(values) not in (12, 16):
        raise DataError(path, f"pose must hold 12 numbers (a 3x4 matrix), got {len(values)}")
    world_to_cam = np.eye(4)
    world_to_cam[:3] = np.array(values[:12]).reshape(3, 4)
    if len(values) == 16:
        world_to_cam[3] = values[12:]
    return invert_pose(validate_pose(world_to_cam, path))


def read_indoor6_intrinsics(path: Path) -> tuple[np.ndarray, tuple[int, int]]:
    """K and the (width, height) it refers to, from ``W H f cx cy ...``."""
    try:
        fields = Path(path).read_text().split()
    except FileNotFoundError:
        raise DataError(path, "file not found") from None
    if not fields:
        raise DataError(path, "empty file")
    if len(fields) < 5:
        raise DataError(path, f"intrinsics must start with 'W H f cx cy', got {len(fields)} fields")
    try:
        width, height, f, cx, cy = (float(v) for v in fields[:5])
    except ValueError:
        raise DataError(path, f"non-numeric value in 'W H f cx cy': {' '.join(fields[:5])!r}") from None
    if not (width > 0 and height > 0 and width == int(width) and height == int(height)):
        raise DataError(path, f"image size must be positive integers, got {fields[0]} x {fields[1]}")
    K = validate_intrinsics(np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]]), path)
    return K, (int(width), int(height))


def plan_indoor6(raw_scene: Path, include_val: bool = False) -> list[PlannedFrame]:
    raw_scene = Path(raw_scene)
    images_dir = raw_scene / "images"
    if not images_dir.is_dir():
        raise DataError(images_dir, "folder not found")
    lists = {"train": ["train", "val"] if include_val else ["train"], "test": ["test"]}
    frames: list[PlannedFrame] = []
    seen: dict[str, Path] = {}
    for split, sources in lists.items():
        for source in sources:
            list_path = split_list_path(raw_scene, source)
            for name in read_split_list(list_path):
                stem = name.removesuffix(COLOR_SUFFIX)
                if stem in seen:
                    raise DataError(list_path, f"image {name!r} is also listed in {seen[stem].name}")
                seen[stem] = list_path
                image = images_dir / name
                if not image.is_file():
                    raise DataError(image, f"file not found (listed in {list_path.name})")
                cam_to_world = read_indoor6_pose(images_dir / f"{stem}.pose.txt")
                K, size = read_indoor6_intrinsics(images_dir / f"{stem}.intrinsics.txt")
                actual = image_size(image)
                if actual != size:
                    raise DataError(
                        images_dir / f"{stem}.intrinsics.txt",
                        f"intrinsics are for {size[0]}x{size[1]} but the image is {actual[0]}x{actual[1]}",
                    )
                frames.append(
                    PlannedFrame(split, stem, K, cam_to_world, size, partial(load_rgb, image), image,
                                 source_name=f"images/{name}")
                )
    return frames


def prepare_indoor6(
    raw_scene: Path, out: Path, height: int = 480, include_val: bool = False, progress: bool = True
) -> PrepareReport:
    """Convert a raw Indoor6 scene to the ACE layout at ``height`` px (K scaled with the image).

    Mapping = the train list (plus val when ``include_val``), queries = the test list.
    """
    return prepare_from(raw_scene, out, dataset="indoor6", plan=lambda raw: (plan_indoor6(raw, include_val), {}),
                        height=height, progress=progress, gt_source="SfM (COLMAP pseudo ground truth of Indoor6)",
                        mapping_lists=["train", "val"] if include_val else ["train"])
