"""Any COLMAP model (text or binary) as a scene, through pycolmap.

A COLMAP model has no train/test split, so one is always given explicitly (``ColmapSplit``): a list
of query image names (optionally also a list of mapping images), or every n-th image (sorted by
name) as a query. Pinhole cameras (PINHOLE, SIMPLE_PINHOLE) are used directly. Distorted perspective
models (SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV, fisheye models, ...) are undistorted by
``prepare_colmap`` with pycolmap's undistortion (which also gives the pinhole K of the undistorted
image); ``read_colmap_scene``, which writes nothing, refuses them and says to run the prepare step.
Poses come out camera-to-world (the inverse of COLMAP's cam_from_world); images the model has no
pose for are left out and counted.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from scrbench.datasets.ace_layout import PlannedFrame, PrepareReport, read_text_lines, write_prepared_scene
from scrbench.datasets.images import load_rgb
from scrbench.datasets.listed import listed_path
from scrbench.datasets.poses import invert_pose, validate_pose
from scrbench.datasets.scene import Frame, Scene, validate_intrinsics
from scrbench.errors import DataError, ScrbenchError

PINHOLE_MODELS = ("PINHOLE", "SIMPLE_PINHOLE")
MODEL_FILES = ("cameras", "images", "points3D")


@dataclass(frozen=True)
class ColmapSplit:
    """How to split a COLMAP model: ``test_list`` (+ optional ``train_list``) or ``test_every``.

    With ``test_every = n``, image i (0-based, images sorted by name) is a query when i % n == 0.
    With only a test list, every other posed image maps.
    """

    test_list: Path | None = None
    train_list: Path | None = None
    test_every: int | None = None

    def __post_init__(self) -> None:
        if (self.test_list is None) == (self.test_every is None):
            raise ScrbenchError("give exactly one split rule: a test list or test-every N")
        if self.train_list is not None and self.test_list is None:
            raise ScrbenchError("a train list needs a test list too")
        if self.test_every is not None and self.test_every < 2:
            raise ScrbenchError(f"test-every must be at least 2, got {self.test_every}")


def is_colmap_model(path: Path) -> bool:
    path = Path(path)
    return any(all((path / f"{name}{ext}").is_file() for name in MODEL_FILES) for ext in (".bin", ".txt"))


def read_reconstruction(model_dir: Path):  # -> pycolmap.Reconstruction
    # lazy: loads pycolmap ~0.6 s (cold); not every user of this module needs it
    import pycolmap

    model_dir = Path(model_dir)
    if not is_colmap_model(model_dir):
        raise DataError(model_dir, "not a COLMAP model (needs cameras, images, points3D as .bin or .txt)")
    try:
        return pycolmap.Reconstruction(str(model_dir))
    except Exception as exc:  # pycolmap raises plain RuntimeError/ValueError with C++ messages
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else exc.__class__.__name__
        raise DataError(model_dir, f"cannot read COLMAP model ({message})") from None


def _read_list(path: Path) -> list[str]:
    lines = read_text_lines(path)
    names = [line.split()[0] for line in lines if line.strip() and not line.startswith("#")]
    if not names:
        raise DataError(path, "no images listed")
    return names


def assign_splits(names: list[str], split: ColmapSplit) -> dict[str, str]:
    """Image name -> "train" / "test" (names left out of both lists are not in the dict)."""
    names = sorted(names)
    if split.test_every is not None:
        return {name: "test" if i % split.test_every == 0 else "train" for i, name in enumerate(names)}
    assert split.test_list is not None
    known = set(names)
    by_base: dict[str, list[str]] = {}
    for name in names:
        by_base.setdefault(Path(name).name, []).append(name)

    def resolve(entry: str, list_path: Path) -> str:
        if entry in known:
            return entry
        matches = by_base.get(Path(entry).name, [])
        if len(matches) == 1:
            return matches[0]
        if not matches:
            raise DataError(list_path, f"image {entry!r} is not in the model (or has no pose)")
        raise DataError(list_path, f"image {entry!r} is ambiguous: {', '.join(matches)}")

    out = {resolve(e, split.test_list): "test" for e in _read_list(split.test_list)}
    if split.train_list is None:
        for name in names:
            out.setdefault(name, "train")
        return out
    for entry in _read_list(split.train_list):
        name = resolve(entry, split.train_list)
        if out.get(name) == "test":
            raise DataError(split.train_list, f"image {entry!r} is also in the test list")
        out[name] = "train"
    return out


def frame_stem(name: str) -> str:
    """File stem for an image name (sub-folders joined with '_')."""
    return str(Path(name).with_suffix("")).replace("\\", "/").replace("/", "_")


@dataclass(frozen=True)
class _ColmapImage:
    name: str
    split: str
    cam_to_world: np.ndarray
    camera: Any  # pycolmap.Camera (pycolmap ships no type information)


def _posed_images(model_dir: Path, split: ColmapSplit) -> tuple[list[_ColmapImage], int]:
    rec = read_reconstruction(model_dir)
    posed = {im.name: im for im in rec.images.values() if im.has_pose}
    unposed = rec.num_images() - len(posed)
    if not posed:
        raise DataError(model_dir, "the model has no posed images")
    splits = assign_splits(list(posed), split)
    out = []
    for name in sorted(splits):
        image = posed[name]
        world_to_cam = np.eye(4)
        world_to_cam[:3] = image.cam_from_world().matrix()
        cam_to_world = invert_pose(validate_pose(world_to_cam, f"{model_dir} (image {name!r})"))
        out.append(_ColmapImage(name, splits[name], cam_to_world, rec.cameras[image.camera_id]))
    counts = Counter(frame_stem(im.name) for im in out)
    if max(counts.values()) > 1:
        dup = next(stem for stem, n in counts.items() if n > 1)
        raise DataError(model_dir, f"two images map to the frame name {dup!r}")
    return out, unposed


def default_scene_name(model_dir: Path) -> str:
    """The model folder's name, skipping COLMAP's usual ``sparse/0`` sub-folders."""
    path = Path(model_dir).resolve()
    while (path.name == "sparse" or path.name.isdigit()) and path.parent != path:
        path = path.parent
    return path.name


def _model_name(camera) -> str:
    return camera.model.name


def read_colmap_scene(
    model_dir: Path, images_dir: Path, split: ColmapSplit, name: str | None = None, metric: bool = False
) -> Scene:
    """A scene straight from a COLMAP model with pinhole cameras (images used where they are).

    ``metric`` says whether the model is in metres (SfM models usually are not).
    """
    model_dir, images_dir = Path(model_dir), Path(images_dir)
    images, unposed = _posed_images(model_dir, split)
    frames: dict[str, list[Frame]] = {"train": [], "test": []}
    for im in images:
        if _model_name(im.camera) not in PINHOLE_MODELS:
            raise DataError(
                model_dir,
                f"camera {im.camera.camera_id} uses the distorted model {_model_name(im.camera)}; "
                "undistort it with `scrbench prepare colmap` first",
            )
        path = listed_path(images_dir, im.name, f"{model_dir} (images)")
        if not path.is_file():
            raise DataError(path, "file not found")
        K = validate_intrinsics(im.camera.calibration_matrix(), f"{model_dir} (camera {im.camera.camera_id})")
        frames[im.split].append(Frame(frame_stem(im.name), path, K, im.cam_to_world, source_name=im.name))
    return Scene(
        name=name or default_scene_name(model_dir),
        dataset="colmap",
        mapping=tuple(frames["train"]),
        queries=tuple(frames["test"]),
        metadata={"metric": metric, "gt_source": "SfM (COLMAP)", "unposed_images": unposed},
        root=model_dir,
    )


def _loader(path: Path, camera, undistorted):
    """Load (and undistort when the camera is distorted) one image as RGB."""

    def load() -> np.ndarray:
        image = load_rgb(path)
        if undistorted is None:
            return image
        # lazy: loads pycolmap ~0.6 s (cold); not every user of this module needs it
        import pycolmap

        if (image.shape[1], image.shape[0]) != (camera.width, camera.height):
            raise DataError(
                path, f"image is {image.shape[1]}x{image.shape[0]}, camera says {camera.width}x{camera.height}"
            )
        bitmap = pycolmap.Bitmap.from_array(np.ascontiguousarray(image))
        out, _ = pycolmap.undistort_image(pycolmap.UndistortCameraOptions(), bitmap, camera)
        return np.asarray(out.to_array())

    return load


def plan_colmap(model_dir: Path, images_dir: Path, split: ColmapSplit) -> tuple[list[PlannedFrame], int]:
    # lazy: loads pycolmap ~0.6 s (cold); not every user of this module needs it
    import pycolmap

    model_dir, images_dir = Path(model_dir), Path(images_dir)
    images, unposed = _posed_images(model_dir, split)
    frames = []
    for im in images:
        path = listed_path(images_dir, im.name, f"{model_dir} (images)")
        if not path.is_file():
            raise DataError(path, "file not found")
        camera, undistorted = im.camera, None
        source = f"{model_dir} (camera {camera.camera_id})"
        if _model_name(camera) not in PINHOLE_MODELS:
            if not camera.is_perspective():
                raise DataError(model_dir, f"camera {camera.camera_id} uses the non-perspective model "
                                f"{_model_name(camera)}, which cannot be undistorted to a pinhole image")
            undistorted = pycolmap.undistort_camera(pycolmap.UndistortCameraOptions(), camera)
        target = undistorted or camera
        K = validate_intrinsics(target.calibration_matrix(), source)
        frames.append(
            PlannedFrame(
                split=im.split,
                stem=frame_stem(im.name),
                K=K,
                cam_to_world=im.cam_to_world,
                size=(int(target.width), int(target.height)),
                load=_loader(path, camera, undistorted),
                copy_source=path if undistorted is None else None,
                source_name=im.name,
            )
        )
    return frames, unposed


def prepare_colmap(
    model_dir: Path,
    images_dir: Path,
    out: Path,
    split: ColmapSplit,
    height: int | None = None,
    name: str | None = None,
    metric: bool = False,
    progress: bool = True,
) -> PrepareReport:
    """Write a COLMAP model's posed images in the ACE layout (undistorted, resized to ``height``).

    ``height=None`` keeps the (undistorted) size. ``metric`` records whether the model is in metres.
    """
    frames, unposed = plan_colmap(model_dir, images_dir, split)
    split_rule = (
        {"test_every": split.test_every}
        if split.test_every is not None
        else {"test_list": str(split.test_list), "train_list": split.train_list and str(split.train_list)}
    )
    meta = {
        "name": name or Path(out).resolve().name,
        "dataset": "colmap",
        "metric": metric,
        "gt_source": "SfM (COLMAP)",
        "source": str(Path(model_dir).resolve()),
        "images": str(Path(images_dir).resolve()),
        "split_rule": split_rule,
        "prepared_by": "scrbench prepare colmap",
    }
    return write_prepared_scene(out, meta, frames, height, {"no pose in the model": unposed}, progress=progress)
