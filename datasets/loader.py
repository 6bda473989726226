"""One entry point for reading a scene from disk, whatever it is.

The ACE layout is read directly. A COLMAP model has no split of its own, so it is read only with
an explicit ``ColmapSplit`` (and the images folder); raw Cambridge / Indoor6 / 7-Scenes / 12-Scenes
downloads are recognised and the error says which ``scrbench prepare`` command converts them.
"""

from __future__ import annotations

from pathlib import Path

from scrbench.datasets.ace_layout import is_ace_layout, scan_ace_scene
from scrbench.datasets.cambridge import is_cambridge_raw
from scrbench.datasets.colmap import ColmapSplit, is_colmap_model, read_colmap_scene
from scrbench.datasets.indoor6 import is_indoor6_raw
from scrbench.datasets.scene import Scene
from scrbench.datasets.sevenscenes import is_7scenes_raw
from scrbench.datasets.twelvescenes import is_12scenes_raw
from scrbench.errors import DataError
from scrbench.files import missing_reason


def detect_format(path: Path) -> str:
    """One of "ace", "colmap", "cambridge-raw", "indoor6-raw", "7scenes-raw", "12scenes-raw"; a DataError
    for anything else."""
    path = Path(path)
    if not path.exists():
        raise DataError(path, missing_reason(path))
    if not path.is_dir():
        raise DataError(path, "not a folder (a scene is a folder)")
    if is_ace_layout(path):
        return "ace"
    if is_colmap_model(path):
        return "colmap"
    if is_cambridge_raw(path):
        return "cambridge-raw"
    if is_indoor6_raw(path):
        return "indoor6-raw"
    if is_7scenes_raw(path):
        return "7scenes-raw"
    if is_12scenes_raw(path):
        return "12scenes-raw"
    raise DataError(
        path,
        "unknown scene layout (expected the ACE layout train/{rgb,poses,calibration} + test/..., "
        "a COLMAP model, or a raw Cambridge Landmarks / Indoor6 / 7-Scenes / 12-Scenes scene)",
    )


def _not_prepared(path: Path, kind: str) -> DataError:
    command = {
        "colmap": f"scrbench prepare colmap {path} IMAGES OUT --test-every N",
        "cambridge-raw": f"scrbench prepare cambridge {path} OUT",
        "indoor6-raw": f"scrbench prepare indoor6 {path} OUT",
        "7scenes-raw": f"scrbench prepare 7scenes {path} OUT",
        "12scenes-raw": f"scrbench prepare 12scenes {path} OUT",
    }[kind]
    what = {"colmap": "a COLMAP model with no split", "cambridge-raw": "a raw Cambridge Landmarks scene",
            "indoor6-raw": "a raw Indoor6 scene", "7scenes-raw": "a raw 7-Scenes scene",
            "12scenes-raw": "a raw 12-Scenes scene"}[kind]
    return DataError(path, f"{what}; convert it first: {command}")


def scan_scene(path: Path) -> tuple[Scene | None, list[DataError]]:
    """Like ``load_scene`` but collects every problem inside the scene (for ``scrbench check``).

    A path that is not a readable scene at all (missing, unknown layout, a raw download) raises.
    """
    kind = detect_format(Path(path))
    if kind != "ace":
        raise _not_prepared(Path(path), kind)
    return scan_ace_scene(Path(path))


def load_scene(
    path: str | Path,
    *,
    images: Path | None = None,
    split: ColmapSplit | None = None,
    name: str | None = None,
) -> Scene:
    """Read and validate the scene at ``path``; the first problem raises a DataError.

    ``images`` and ``split`` are for a COLMAP model (pinhole cameras only; distorted ones need
    ``scrbench prepare colmap``). ``name`` overrides the scene's name.
    """
    path = Path(path)
    kind = detect_format(path)
    if kind == "colmap" and split is not None:
        if images is None:
            raise DataError(path, "a COLMAP model needs the folder of its images")
        return read_colmap_scene(path, images, split, name=name)
    if kind != "ace":
        raise _not_prepared(path, kind)
    scene, problems = scan_ace_scene(path, name)
    if problems:
        raise problems[0]
    assert scene is not None
    return scene
