"""The ACE layout: the on-disk scene format every reader converts to and every method reads.

    <scene>/scene.json                      optional metadata (see ``read_scene_metadata``)
    <scene>/{train,test}/rgb/<stem>.png     images (png, jpg or jpeg)
    <scene>/{train,test}/poses/<stem>.txt   4x4 camera-to-world, metres, OpenCV camera axes
    <scene>/{train,test}/calibration/<stem>.txt   one number (focal, principal point at the image
                                                  centre) or a 3x3 K
    <scene>/{train,test}/depth/<stem>.png   optional, 16-bit millimetres (datasets.images)
    <scene>/{train,test}/labels/<stem>.png  optional, uint8 ``datasets.labels.Label`` values

Files pair by stem. ``train`` is the mapping split and ``test`` the query split. Names that start
with a dot are ignored: that is where the writer keeps its temporary files, so an interrupted
``scrbench prepare`` never leaves a half-written frame that the reader would take for a real one.

Reading is split in two so that ``scrbench check`` can list every problem of a scene at once:
``scan_ace_scene`` collects problems (skipping the frames they concern) and ``read_ace_scene``
raises the first one.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, UnidentifiedImageError

from scrbench.datasets.frame_names import (
    SOURCE_NAMES_FILE,
    derive_source_name,
    format_source_names,
    parse_source_names,
)
from scrbench.datasets.images import depth_millimetres
from scrbench.datasets.poses import PgtEntry, match_pgt, validate_pose
from scrbench.datasets.scene import Frame, Scene, validate_intrinsics
from scrbench.errors import DataError, ScrbenchError
from scrbench.files import atomic_write_bytes, os_cause, read_regular_text
from scrbench.names import check_label
from scrbench.progress import progress_bar

#: A pose, calibration or metadata file is a few hundred bytes; anything far larger is not one.
MAX_TEXT_BYTES = 1 << 20

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg")
SPLITS = {"train": "mapping", "test": "query"}
#: The split folders by role (``SPLITS`` read the other way).
MAPPING_SPLIT, QUERY_SPLIT = "train", "test"
#: Each split's folder of images.
IMAGE_FOLDER = "rgb"
METADATA_FILE = "scene.json"
#: Defaults for a scene without ``scene.json`` (or keys it leaves out).
DEFAULT_METADATA: dict[str, Any] = {"dataset": "ace", "metric": True, "gt_source": "unknown"}


# --------------------------------------------------------------------------------------------- reading


def read_text_lines(path: Path) -> list[str]:
    """The lines of a small text file, or a DataError naming the file (missing, unreadable, binary,
    not a regular file: a FIFO would block the reader)."""
    return read_regular_text(path, MAX_TEXT_BYTES).splitlines()


def read_numbers(path: Path) -> list[float]:
    """All whitespace-separated numbers of a small text file; a DataError for anything else."""
    values: list[float] = []
    for line_no, line in enumerate(read_text_lines(path), start=1):
        for token in line.split():
            try:
                values.append(float(token))
            except ValueError:
                raise DataError(path, f"non-numeric value {token!r} on line {line_no}") from None
    if not values:
        raise DataError(path, "empty file")
    return values


def read_pose_file(path: Path) -> np.ndarray:
    """A validated 4x4 camera-to-world matrix."""
    values = read_numbers(path)
    if len(values) != 16:
        raise DataError(path, f"pose must hold 16 numbers (a 4x4 matrix), got {len(values)}")
    return validate_pose(np.array(values).reshape(4, 4), path)


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) from the image header, without decoding the pixels.

    A JPEG's EXIF orientation that turns the image by 90 degrees swaps the two, as OpenCV's
    decoder applies it (so this agrees with ``datasets.images``).
    """
    try:
        fh = open(path, "rb")  # noqa: SIM115 (closed below; its own error is told apart from PIL's)
    except FileNotFoundError:
        raise DataError(path, "file not found") from None
    except OSError as exc:
        raise DataError(path, f"cannot read file ({os_cause(exc)})") from None
    try:
        with fh, Image.open(fh) as im:
            width, height = im.size
            # JPEG keeps EXIF in its header; elsewhere it may sit after the pixels: not read.
            if im.format == "JPEG" and im.getexif().get(0x0112) in (5, 6, 7, 8):
                return height, width
            return width, height
    except FileNotFoundError:
        raise DataError(path, "file not found") from None
    except (UnidentifiedImageError, OSError, ValueError):
        if Path(path).is_file() and Path(path).stat().st_size == 0:
            raise DataError(path, "empty file") from None
        raise DataError(path, "cannot read image header (corrupt or unsupported format)") from None


def read_calibration_file(path: Path, image: Path) -> np.ndarray:
    """A validated 3x3 K. A single focal length puts the principal point at ``image``'s centre."""
    values = read_numbers(path)
    if len(values) == 1:
        focal = values[0]
        if not np.isfinite(focal):
            raise DataError(path, "calibration has NaN or infinite values")
        if focal <= 0:
            raise DataError(path, f"focal length must be positive, got {focal:g}")
        width, height = image_size(image)
        K = np.array([[focal, 0.0, width / 2.0], [0.0, focal, height / 2.0], [0.0, 0.0, 1.0]])
    elif len(values) == 9:
        K = np.array(values).reshape(3, 3)
    else:
        raise DataError(path, f"calibration must hold 1 number (focal) or 9 (a 3x3 K), got {len(values)}")
    return validate_intrinsics(K, path)


def read_scene_metadata(root: Path) -> dict[str, Any]:
    """``scene.json`` merged over the defaults, with its types checked.

    Keys: ``name`` (str, default: the folder name), ``dataset`` (str, default "ace"), ``metric``
    (bool: poses in metres, default True), ``gt_source`` (str, default "unknown"); any other key is
    kept as is (e.g. ``source``, ``prepared_by``, ``height``, ``dropped``). ``incomplete: true`` is
    written by ``scrbench prepare`` while it runs; such a scene is refused.
    """
    root = Path(root)
    meta: dict[str, Any] = {"name": root.resolve().name, **DEFAULT_METADATA}
    path = root / METADATA_FILE
    if not path.exists() and not path.is_symlink():
        return _checked_name(meta, root)
    text = read_regular_text(path, MAX_TEXT_BYTES)
    try:
        loaded = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataError(path, f"invalid JSON ({exc})") from None
    if not isinstance(loaded, dict):
        raise DataError(path, "must hold a JSON object")
    for key, kind in (("name", str), ("dataset", str), ("gt_source", str), ("metric", bool)):
        if key in loaded and not isinstance(loaded[key], kind):
            raise DataError(path, f"{key!r} must be a {kind.__name__}, got {loaded[key]!r}")
    if loaded.get("incomplete"):
        raise DataError(path, "scene preparation did not finish; rerun the `scrbench prepare` command")
    meta.update(loaded)
    return _checked_name(meta, path)


def _checked_name(meta: dict[str, Any], where: Path) -> dict[str, Any]:
    """``meta`` once its scene name is one a result can be filed under (``scrbench.names``)."""
    try:
        check_label("scene", meta["name"])
    except ScrbenchError as exc:
        raise DataError(where, f"{exc} (set another 'name' in scene.json)") from None
    return meta


def _list_files(folder: Path, extensions: Iterable[str] | None, problems: list[DataError]) -> dict[str, Path]:
    """stem -> file, ignoring dot files; two files with one stem is a problem (e.g. a.png, a.jpg)."""
    found: dict[str, Path] = {}
    for path in sorted(folder.iterdir()):
        if path.name.startswith(".") or not path.is_file():
            continue
        if extensions is not None and path.suffix.lower() not in extensions:
            problems.append(
                DataError(path, f"unexpected file type (expected {', '.join(sorted(extensions))})")
            )
            continue
        if path.stem in found:
            problems.append(
                DataError(path, f"duplicate frame {path.stem!r} (also {found[path.stem].name})")
            )
            continue
        found[path.stem] = path
    return found


def _source_names(split_dir: Path, problems: list[DataError]) -> tuple[dict[str, str], bool]:
    """stem -> source name of a split from its ``source_names.txt`` (True: recorded), else {} and False
    (``_scan_split`` then derives them where the dataset's naming allows)."""
    path = split_dir / SOURCE_NAMES_FILE
    if not path.exists():
        return {}, False
    try:
        # a name line is short; the record of a large split is a few hundred kB
        return parse_source_names(path, read_regular_text(path, 64 * MAX_TEXT_BYTES).splitlines()), True
    except DataError as exc:
        problems.append(exc)
        return {}, False


def _scan_split(split_dir: Path, problems: list[DataError], dataset: str = "ace") -> list[Frame]:
    """Frames of one split; each bad frame adds a problem and is left out. Their source names come
    from the split's ``source_names.txt``, or are derived from the stems (``datasets.frame_names``)."""
    folders = {name: split_dir / name for name in ("rgb", "poses", "calibration", "depth", "labels")}
    for name in ("rgb", "poses", "calibration"):
        if not folders[name].is_dir():
            problems.append(DataError(folders[name], "folder not found"))
    if not all(folders[name].is_dir() for name in ("rgb", "poses", "calibration")):
        return []
    images = _list_files(folders["rgb"], IMAGE_EXTENSIONS, problems)
    poses = _list_files(folders["poses"], None, problems)
    calibrations = _list_files(folders["calibration"], None, problems)
    optional = {
        name: _list_files(folders[name], (".png",), problems)
        for name in ("depth", "labels")
        if folders[name].is_dir()
    }
    if not images and not poses:
        problems.append(DataError(folders["rgb"], "no images (the split is empty)"))
        return []
    source_names, recorded = _source_names(split_dir, problems)

    # One problem per incomplete frame, naming the first folder that lacks it.
    parts = {"rgb": images, "poses": poses, "calibration": calibrations, **optional}
    frames = []
    for stem in sorted(set().union(*parts.values())):
        missing = [name for name, files in parts.items() if stem not in files]
        if missing:
            present = [f"{name}/{files[stem].name}" for name, files in parts.items() if stem in files]
            also = f"also missing in {', '.join(missing[1:])}; " if len(missing) > 1 else ""
            problems.append(DataError(folders[missing[0]], f"no file for frame {stem!r} "
                                                           f"({also}found {', '.join(present)})"))
            continue
        image = images[stem]
        try:
            cam_to_world = read_pose_file(poses[stem])
        except DataError as exc:
            problems.append(exc)
            cam_to_world = None
        try:
            K = read_calibration_file(calibrations[stem], image)
        except DataError as exc:
            problems.append(exc)
            continue
        if cam_to_world is None:
            continue
        extra = {"depth": optional.get("depth", {}).get(stem), "labels": optional.get("labels", {}).get(stem)}
        source = source_names.get(stem) if recorded else derive_source_name(dataset, stem)
        frames.append(Frame(id=stem, image=image, K=K, cam_to_world=cam_to_world, source_name=source, **extra))
    return frames


def scan_ace_scene(root: Path, name: str | None = None) -> tuple[Scene | None, list[DataError]]:
    """Read a scene in the ACE layout and collect every problem found instead of stopping at one.

    Returns the scene built from the good frames (None when that is impossible, e.g. an empty
    split) and the problems, each naming its file.
    """
    root = Path(root)
    problems: list[DataError] = []
    if not root.is_dir():
        return None, [DataError(root, "scene folder not found")]
    try:
        meta = read_scene_metadata(root)
    except DataError as exc:
        return None, [exc]
    splits: dict[str, list[Frame]] = {}
    for split in SPLITS:
        split_dir = root / split
        if not split_dir.is_dir():
            problems.append(DataError(split_dir, "folder not found"))
            splits[split] = []
            continue
        splits[split] = _scan_split(split_dir, problems, meta["dataset"])
    if not splits["train"] or not splits["test"]:
        return None, problems
    metadata = {k: v for k, v in meta.items() if k not in ("name", "dataset")}
    try:
        scene = Scene(
            name=name or meta["name"],
            dataset=meta["dataset"],
            mapping=tuple(splits["train"]),
            queries=tuple(splits["test"]),
            metadata=metadata,
            root=root,
        )
    except DataError as exc:
        return None, [*problems, exc]
    return scene, problems


def read_ace_scene(root: Path, name: str | None = None) -> Scene:
    """Read and validate a scene in the ACE layout; the first problem raises a DataError.

    ``Scene.metadata`` holds every ``scene.json`` key except ``name`` and ``dataset`` (which become
    ``Scene.name`` / ``Scene.dataset``); at least ``metric`` and ``gt_source``. ``name`` overrides
    the scene's name.
    """
    scene, problems = scan_ace_scene(root, name)
    if problems:
        raise problems[0]
    assert scene is not None
    return scene


def is_ace_layout(path: Path) -> bool:
    """Whether ``path`` looks like an ACE-layout scene (both split folders with an ``rgb`` folder)."""
    path = Path(path)
    return all((path / split / "rgb").is_dir() for split in SPLITS)


# --------------------------------------------------------------------------------------------- writing


def format_matrix(M: np.ndarray) -> str:
    """Rows of shortest round-trip floats: exact on reading back, still readable."""
    return "".join(" ".join(repr(float(v)) for v in row) + "\n" for row in np.atleast_2d(M))


def _encode(image: np.ndarray, ext: str, source: Path) -> bytes:
    # lazy: loads cv2 ~0.4 s (cold); not every user of this module needs it
    import cv2  # here, where images are written: reading a scene's text files (`scrbench score`) needs none

    params = [cv2.IMWRITE_JPEG_QUALITY, 95] if ext in (".jpg", ".jpeg") else []
    ok, buf = cv2.imencode(ext, image, params)
    if not ok:
        raise DataError(source, f"cannot encode image as {ext}")
    return buf.tobytes()


def write_ace_frame(
    root: Path,
    split: str,
    stem: str,
    image: np.ndarray | Path,
    K: np.ndarray,
    cam_to_world: np.ndarray,
    depth: np.ndarray | None = None,
    labels: np.ndarray | None = None,
    *,
    image_ext: str = ".png",
) -> Path:
    """Write one frame of the ACE layout and return its image path.

    ``image`` is an HxWx3 uint8 RGB or HxW uint8 gray array (encoded as ``image_ext``), or the path
    of an image file that is copied unchanged (its own extension is kept). ``depth`` is in metres
    (stored as 16-bit millimetres, 0 = none), ``labels`` uint8. K is always stored as a full 3x3
    matrix. Pose and K are validated first, so bad data is never written. Each file is written
    atomically; the pose file goes last, so a frame with a pose file is complete.
    """
    if split not in SPLITS:
        raise ValueError(f"split must be one of {sorted(SPLITS)}, got {split!r}")
    root = Path(root) / split
    where = root / "rgb" / stem
    cam_to_world = validate_pose(cam_to_world, where)
    K = validate_intrinsics(K, where)
    suffix = image.suffix.lower() if isinstance(image, Path) else image_ext
    image_path = root / "rgb" / f"{stem}{suffix}"
    # The same frame under another extension would be a duplicate stem: drop it.
    for ext in IMAGE_EXTENSIONS:
        if ext != suffix:
            (root / "rgb" / f"{stem}{ext}").unlink(missing_ok=True)
    if isinstance(image, Path):
        atomic_write_bytes(image_path, image.read_bytes())
    else:
        array = image if image.ndim == 2 else np.ascontiguousarray(image[..., ::-1])  # RGB -> BGR, as OpenCV encodes
        atomic_write_bytes(image_path, _encode(array, image_ext, image_path))
    if depth is not None:
        depth_path = root / "depth" / f"{stem}.png"
        atomic_write_bytes(depth_path, _encode(depth_millimetres(depth), ".png", depth_path))
    if labels is not None:
        labels_path = root / "labels" / f"{stem}.png"
        atomic_write_bytes(labels_path, _encode(np.asarray(labels, dtype=np.uint8), ".png", labels_path))
    atomic_write_bytes(root / "calibration" / f"{stem}.txt", format_matrix(K).encode())
    atomic_write_bytes(root / "poses" / f"{stem}.txt", format_matrix(cam_to_world).encode())
    return image_path


def remove_ace_frame(root: Path, split: str, stem: str) -> None:
    """Delete every file of one frame (used by prepare to drop frames no longer in a split)."""
    for folder in ("poses", "calibration", "rgb", "depth", "labels"):
        directory = Path(root) / split / folder
        if not directory.is_dir():
            continue
        for path in directory.glob(f"{stem}.*"):
            if path.stem == stem:
                path.unlink()


def write_scene_metadata(root: Path, meta: dict[str, Any]) -> None:
    """Write ``scene.json`` atomically (keys: see ``read_scene_metadata``)."""
    for key, kind in (("name", str), ("dataset", str), ("gt_source", str), ("metric", bool)):
        if key in meta and not isinstance(meta[key], kind):
            raise ValueError(f"scene metadata {key!r} must be a {kind.__name__}, got {meta[key]!r}")
    text = json.dumps(meta, indent=2, sort_keys=True, default=str) + "\n"
    atomic_write_bytes(Path(root) / METADATA_FILE, text.encode())


def frame_is_current(
    root: Path, split: str, stem: str, K: np.ndarray, cam_to_world: np.ndarray, size: tuple[int, int]
) -> bool:
    """Whether a frame already on disk holds these values (pose, K, image size): prepare skips it.

    Cheap by design (no pixel decoding), so a resumed prepare of thousands of frames starts fast.
    """
    root = Path(root) / split
    pose_path, calib_path = root / "poses" / f"{stem}.txt", root / "calibration" / f"{stem}.txt"
    images = frame_images(root.parent, split, stem)
    if len(images) != 1 or not pose_path.is_file() or not calib_path.is_file():
        return False
    try:
        pose = read_pose_file(pose_path)
        calib = read_calibration_file(calib_path, images[0])
        if image_size(images[0]) != tuple(size):
            return False
    except DataError:
        return False
    return bool(np.allclose(pose, cam_to_world, rtol=0, atol=1e-9) and np.allclose(calib, K, rtol=1e-12))


def frame_images(root: str | Path, split: str, stem: str) -> list[Path]:
    """The image files of frame ``stem`` in ``split`` of an ACE-layout folder (one for a sound scene),
    in ``IMAGE_EXTENSIONS`` order: the one place outside the reader that knows where a frame's image is
    (the report's thumbnails use it)."""
    folder = Path(root) / split / IMAGE_FOLDER
    return [p for p in (folder / f"{stem}{ext}" for ext in IMAGE_EXTENSIONS) if p.is_file()]


def existing_stems(root: Path, split: str) -> set[str]:
    """Stems of the frames (complete or not) present in a split of an ACE-layout folder."""
    stems: set[str] = set()
    for folder in ("rgb", "poses", "calibration", "depth", "labels"):
        directory = Path(root) / split / folder
        if directory.is_dir():
            stems |= {p.stem for p in directory.iterdir() if p.is_file() and not p.name.startswith(".")}
    return stems


# --------------------------------------------------------------------------------------------- preparing


@dataclass
class PlannedFrame:
    """One frame a prepare step will write: where it comes from and its calibrated pose.

    ``K`` and ``size`` (width, height) describe the image ``load()`` returns, before resizing.
    ``load`` returns HxWx3 RGB uint8; when ``copy_source`` is set and no resizing is needed, the
    source file is copied as is (no re-encoding). ``load_depth``, when set, returns the frame's
    depth map as HxW metres (0 = none) at ``size``: it is resized with the image (nearest
    neighbour, so no depth is invented at edges) and stored in ``depth/``. ``source_name`` is the
    image's path relative to the raw scene folder, as the dataset names it (recorded in
    ``<split>/source_names.txt``, so pose files made elsewhere match by it: ``datasets.frame_names``).
    """

    split: str
    stem: str
    K: np.ndarray
    cam_to_world: np.ndarray
    size: tuple[int, int]
    load: Callable[[], np.ndarray]
    copy_source: Path | None = None
    load_depth: Callable[[], np.ndarray] | None = None
    source_name: str | None = None


#: The reason ``apply_pgt`` gives for the frames it leaves out.
NO_PGT_POSE = "no pseudo-ground-truth pose"


#: scene.json key: the pseudo-ground-truth lines that name frames the raw scene does not hold
#: (``{"count": N, "first": [names]}``), written by ``apply_pgt``'s callers and shown by ``PrepareReport``.
POSES_NOT_HELD = "poses_not_held"
#: How many of those names scene.json and the report show.
NOT_HELD_SHOWN = 5


def apply_pgt(frames: list[PlannedFrame], entries: list[PgtEntry],
              ) -> tuple[list[PlannedFrame], dict[str, int], dict[str, Any]]:
    """Planned frames with the poses (and focal lengths, when given) of pseudo-ground-truth lines, as
    7-Scenes and 12-Scenes prepare them from the "Limits of Pseudo Ground Truth" release: each line
    finds its frame by the one frame-name rule (``datasets.frame_names``); frames no line names are
    dropped and counted; lines that name no frame of the raw scene are left out (a release file lists
    every sequence) and counted for scene.json (``POSES_NOT_HELD``, the third value), unless no line
    names any, which means the wrong files."""
    matched, unheld = match_pgt(frames, entries)
    if entries and not matched:
        raise DataError(entries[0].where, f"no line of the pseudo-ground-truth file(s) names a frame of this scene "
                                          f"(first line: {entries[0].name!r})")
    out = []
    for frame in frames:
        entry = matched.get(frame.stem)
        if entry is None:
            continue
        K = frame.K.copy()
        if entry.focal is not None:  # the release's focal is for the image as stored (raw resolution)
            K[0, 0] = K[1, 1] = entry.focal
        out.append(dataclasses.replace(frame, cam_to_world=entry.cam_to_world, K=K))
    found = ({POSES_NOT_HELD: {"count": len(unheld), "first": [e.name for e in unheld[:NOT_HELD_SHOWN]]}}
             if unheld else {})
    return out, {NO_PGT_POSE: len(frames) - len(out)}, found


@dataclass
class PrepareReport:
    """What a prepare step did; ``dropped`` counts source frames left out, by reason."""

    out: Path
    written: int = 0
    skipped: int = 0
    removed: int = 0
    frames: dict[str, int] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)
    #: lines to show after the counts (pose lines naming frames the raw scene does not hold)
    notes: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        splits = ", ".join(f"{n} {split}" for split, n in self.frames.items())
        out = [f"{self.out}: {splits} frames ({self.written} written, {self.skipped} already done)"]
        if self.removed:
            out.append(f"removed {self.removed} stale frames")
        out += [f"dropped {n} frames: {reason}" for reason, n in self.dropped.items() if n]
        return out + self.notes


def resized_size(size: tuple[int, int], height: int | None) -> tuple[int, int]:
    """Output (width, height) for a target height; the width rounds up (1920x1080 -> 854x480)."""
    width, src_height = size
    if height is None or height == src_height:
        return width, src_height
    return math.ceil(width * height / src_height - 1e-9), height


def resized_intrinsics(K: np.ndarray, size: tuple[int, int], new_size: tuple[int, int]) -> np.ndarray:
    """K for an image resized from ``size`` to ``new_size``.

    The focal lengths scale by the height ratio (as ACE's setup does, so 480 px height gives the
    published focal lengths); the principal point scales per axis, so a centred one stays centred
    (pixel-centre-at-0.5 convention, as COLMAP and ACE use).
    """
    sx, sy = new_size[0] / size[0], new_size[1] / size[1]
    out = np.array(K, dtype=np.float64)
    out[0, 0] *= sy
    out[1, 1] *= sy
    out[0, 1] *= sy
    out[0, 2] *= sx
    out[1, 2] *= sy
    return out


def _check_output_folder(out: Path, dataset: str) -> None:
    """Refuse to write into a folder that holds something else than a scene this tool prepared."""
    if not out.exists():
        return
    if not out.is_dir():
        raise DataError(out, "output exists and is not a folder")
    meta_path = out / METADATA_FILE
    if not meta_path.exists():
        if any(p for p in out.iterdir() if not p.name.startswith(".")):
            raise DataError(out, "output folder is not empty and holds no scene.json; choose a new folder")
        return
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DataError(meta_path, f"invalid JSON ({exc})") from None
    if not isinstance(meta, dict) or "prepared_by" not in meta:
        raise DataError(out, "output folder holds a scene not from `scrbench prepare`; choose a new folder")
    if meta.get("dataset") != dataset:
        raise DataError(out, f"output folder holds a prepared {meta.get('dataset')!r} scene, not {dataset!r}")


def _planned_depth(frame: PlannedFrame, new_size: tuple[int, int]) -> np.ndarray | None:
    """The frame's depth map resized to ``new_size``, or None when none is planned."""
    if frame.load_depth is None:
        return None
    depth: np.ndarray = np.asarray(frame.load_depth(), dtype=np.float32)
    if depth.shape != (frame.size[1], frame.size[0]):
        raise DataError(frame.copy_source or frame.stem,
                        f"depth is {depth.shape[1]}x{depth.shape[0]}, image is {frame.size[0]}x{frame.size[1]}")
    if new_size != tuple(frame.size):
        # lazy: loads cv2 ~0.4 s (cold); not every user of this module needs it
        import cv2

        depth = cv2.resize(depth, new_size, interpolation=cv2.INTER_NEAREST)
    return depth


def _prepare_frame(out: Path, frame: PlannedFrame, height: int | None) -> bool:
    """Write one planned frame unless it is already on disk; whether it was written."""
    new_size = resized_size(frame.size, height)
    K = resized_intrinsics(frame.K, frame.size, new_size)
    depth_path = Path(out) / frame.split / "depth" / f"{frame.stem}.png"
    if frame.load_depth is None:
        depth_path.unlink(missing_ok=True)  # left by an earlier run that kept depth
    if frame_is_current(out, frame.split, frame.stem, K, frame.cam_to_world, new_size) and (
        frame.load_depth is None or depth_path.is_file()
    ):
        return False
    source = frame.copy_source
    ext = ".jpg" if source is not None and source.suffix.lower() in (".jpg", ".jpeg") else ".png"
    if new_size == tuple(frame.size) and source is not None:
        image: np.ndarray | Path = source
    else:
        image = frame.load()
        if (image.shape[1], image.shape[0]) != tuple(frame.size):
            raise DataError(
                source or frame.stem,
                f"image is {image.shape[1]}x{image.shape[0]}, expected {frame.size[0]}x{frame.size[1]}",
            )
        if new_size != tuple(frame.size):
            # lazy: loads cv2 ~0.4 s (cold); not every user of this module needs it
            import cv2

            image = cv2.resize(image, new_size, interpolation=cv2.INTER_AREA)
    depth = _planned_depth(frame, new_size)
    write_ace_frame(out, frame.split, frame.stem, image, K, frame.cam_to_world, depth=depth, image_ext=ext)
    return True


def write_prepared_scene(
    out: Path,
    meta: dict[str, Any],
    frames: list[PlannedFrame],
    height: int | None,
    dropped: dict[str, int] | None = None,
    progress: bool = True,
    workers: int | None = None,
) -> PrepareReport:
    """Write planned frames in the ACE layout, resized to ``height`` (None keeps the size).

    Idempotent and resumable: ``scene.json`` is marked ``incomplete`` until the end (the reader
    refuses such a scene), frames already on disk with the same pose, K and size are skipped, and
    frames of an earlier run that are no longer planned for a split are removed.
    """
    out = Path(out)
    _check_output_folder(out, meta["dataset"])
    report = PrepareReport(out=out, dropped=dict(dropped or {}))
    not_held = meta.get(POSES_NOT_HELD)
    if not_held:
        report.notes.append(f"{not_held['count']} poses name frames this scene does not hold (first: "
                            f"{', '.join(not_held['first'])}); left out, never matched to another frame")
    for split in SPLITS:
        report.frames[split] = sum(f.split == split for f in frames)
        if report.frames[split] == 0:
            raise DataError(out, f"no frames for the {split} split")
    out.mkdir(parents=True, exist_ok=True)
    meta = {**meta, "height": height, "dropped": report.dropped}
    write_scene_metadata(out, {**meta, "incomplete": True})
    for split in SPLITS:
        wanted = {f.stem for f in frames if f.split == split}
        for stem in sorted(existing_stems(out, split) - wanted):
            remove_ace_frame(out, split, stem)
            report.removed += 1
    workers = workers or min(4, os.cpu_count() or 1)
    with ThreadPoolExecutor(max_workers=workers) as pool:  # OpenCV's codecs release the GIL
        futures = [pool.submit(_prepare_frame, out, frame, height) for frame in frames]
        try:
            for future in progress_bar(futures, desc=f"prepare {out.name}", unit="frame", disable=not progress):
                written = future.result()
                report.written += written
                report.skipped += not written
        except BaseException:
            for future in futures:  # stop at the first error (or Ctrl-C), not after all frames
                future.cancel()
            raise
    for split in SPLITS:  # a depth folder emptied by a rerun without depth would make every frame lack one
        depth_dir = out / split / "depth"
        if depth_dir.is_dir() and not any(depth_dir.iterdir()):
            depth_dir.rmdir()
        names = {f.stem: f.source_name for f in frames if f.split == split and f.source_name}
        names_path = out / split / SOURCE_NAMES_FILE
        if names:
            atomic_write_bytes(names_path, format_source_names(names).encode("utf-8"))
        else:
            names_path.unlink(missing_ok=True)
    write_scene_metadata(out, meta)
    return report


def prepare_from(raw_scene: Path, out: Path, *, dataset: str, gt_source: str,
                 plan: Callable[[Path], tuple[Any, ...]], height: int | None, name: str | None = None,
                 progress: bool = True, **metadata: Any) -> PrepareReport:
    """What every ``scrbench prepare <dataset>`` does around its dataset's own ``plan``: check the raw
    folder, plan its frames, record where the scene came from, and write it with
    ``write_prepared_scene``. ``plan(raw_scene)`` returns the frames, the counts of frames dropped by
    reason, and optionally metadata it found; that and ``metadata`` join ``scene.json``."""
    raw_scene = Path(raw_scene)
    if not raw_scene.is_dir():
        raise DataError(raw_scene, "raw scene folder not found")
    frames, dropped, *found = plan(raw_scene)
    meta = {"name": name or raw_scene.resolve().name, "dataset": dataset, "metric": True, "gt_source": gt_source,
            "source": str(raw_scene.resolve()), "prepared_by": f"scrbench prepare {dataset}", **metadata,
            **(found[0] if found else {})}
    return write_prepared_scene(out, meta, frames, height, dropped, progress=progress)
