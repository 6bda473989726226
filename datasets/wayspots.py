"""Niantic Wayspots, as released, and its conversion to this project's ACE layout.

The release (one ``wayspots.tar.gz``, unpacked by ACE's setup as is) already holds every scene in
the DSAC*/ACE folder layout, ``wayspots_<scene>/{train,test}/{rgb,poses,calibration}/``, with
camera-to-world 4x4 poses and calibration files of either one focal length (principal point at
the image centre) or a full 3x3 K. ACE pairs the three folders by sorted file order, which lets
their file names differ in modality suffixes (``x.color.jpg``, ``x.pose.txt``,
``x.calibration.txt``). This project pairs files by stem, so the conversion re-writes each scene
with one stem per frame (``prepare_ace_folder``, usable for any such DSAC*-style folder), resized
to 480 px height as ACE loads it.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Any

from scrbench.datasets.ace_layout import (
    IMAGE_EXTENSIONS,
    SPLITS,
    PlannedFrame,
    PrepareReport,
    image_size,
    prepare_from,
    read_calibration_file,
    read_pose_file,
)
from scrbench.datasets.images import load_rgb
from scrbench.errors import DataError

SCENES = ("bears", "cubes", "inscription", "lawn", "map", "squarebench", "statue", "tendrils", "therock",
          "wintersign")
FOLDER_PREFIX = "wayspots_"
_MODALITIES = (".color", ".pose", ".calibration", ".depth")


def frame_key(path: Path) -> str:
    """The frame a file belongs to: its name less the extension and a modality suffix."""
    stem = Path(path).stem
    for suffix in _MODALITIES:
        if stem.endswith(suffix):
            return stem[: -len(suffix)]
    return stem


def _files(folder: Path, images: bool) -> list[Path]:
    if not folder.is_dir():
        raise DataError(folder, "folder not found")
    files = [p for p in sorted(folder.iterdir()) if p.is_file() and not p.name.startswith(".")]
    if images:
        files = [p for p in files if p.suffix.lower() in IMAGE_EXTENSIONS]
    if not files:
        raise DataError(folder, "no files")
    return files


def pair_split(split_dir: Path) -> tuple[list[tuple[str, Path, Path, Path]], str]:
    """(key, image, pose, calibration) per frame of one split, and how they were paired.

    By frame key when the three folders name the same frames; otherwise, when their counts agree,
    by sorted order (ACE's rule); anything else is an error.
    """
    rgb = _files(split_dir / "rgb", images=True)
    poses = _files(split_dir / "poses", images=False)
    calibrations = _files(split_dir / "calibration", images=False)
    by_key = [{frame_key(p): p for p in files} for files in (rgb, poses, calibrations)]
    if all(len(keys) == len(files) for keys, files in zip(by_key, (rgb, poses, calibrations), strict=True)) and (
        by_key[0].keys() == by_key[1].keys() == by_key[2].keys()
    ):
        return [(key, by_key[0][key], by_key[1][key], by_key[2][key]) for key in sorted(by_key[0])], "file name"
    if len(rgb) == len(poses) == len(calibrations):
        return [(frame_key(image), image, pose, calib) for image, pose, calib in
                zip(rgb, poses, calibrations, strict=True)], "sorted order"
    raise DataError(split_dir, f"{len(rgb)} images, {len(poses)} poses and {len(calibrations)} calibrations "
                               "name different frames")


def plan_ace_folder(root: Path) -> tuple[list[PlannedFrame], dict[str, str]]:
    """The frames of a DSAC*/ACE-style scene folder and, per split, how its files were paired."""
    root = Path(root)
    frames: list[PlannedFrame] = []
    pairing: dict[str, str] = {}
    for split in SPLITS:
        entries, pairing[split] = pair_split(root / split)
        keys = [key for key, *_ in entries]
        if len(set(keys)) != len(keys):
            dup = next(k for k in keys if keys.count(k) > 1)
            raise DataError(root / split / "rgb", f"two images of frame {dup!r}")
        for key, image, pose, calibration in entries:
            frames.append(PlannedFrame(
                split=split,
                stem=key,
                K=read_calibration_file(calibration, image),
                cam_to_world=read_pose_file(pose),
                size=image_size(image),
                load=partial(load_rgb, image),
                copy_source=image,
                source_name=f"{split}/rgb/{image.name}",
            ))
    return frames, pairing


def scene_name(folder: Path) -> str:
    """``wayspots_bears`` -> ``bears``."""
    return Path(folder).resolve().name.removeprefix(FOLDER_PREFIX)


def prepare_wayspots(
    raw_scene: Path, out: Path, height: int = 480, name: str | None = None, progress: bool = True
) -> PrepareReport:
    """Convert a released Wayspots scene folder to the ACE layout at ``height`` px."""
    def plan(raw: Path) -> tuple[list[PlannedFrame], dict[str, int], dict[str, Any]]:
        frames, pairing = plan_ace_folder(raw)
        return frames, {}, {"paired_by": pairing}

    return prepare_from(raw_scene, out, dataset="wayspots", plan=plan, height=height, progress=progress,
                        name=name or scene_name(Path(raw_scene)),
                        gt_source="Niantic Wayspots release (poses as shipped)")
