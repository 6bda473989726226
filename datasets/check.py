"""What ``scrbench check`` does: read a scene, decode every file, collect every problem, summarise.

Three levels, each finding more than the one before:

- reading (``datasets.ace_layout``) validates the file layout, poses and calibrations;
- inspecting (``inspect_frame``) reads file headers and tails, no pixels: truncated JPEGs and PNGs,
  images whose header cannot be read, a principal point outside the image, depth or label maps of
  the wrong size or bit depth;
- decoding (``decode_frame``) decodes every pixel: corrupt image data, unknown label values.

``scrbench check`` does all three. ``scrbench run`` does the first two before it starts a job
(``preflight_scene``): they cost a header read per file, where decoding every image of a large
scene would cost minutes before the first job; what only decoding finds makes the job that meets
it fail with one line naming the file. So a scene that ``check`` refuses for any reason but its
pixels never starts a job. Problems are collected, not raised, so one check lists all of them.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, UnidentifiedImageError

from scrbench.datasets.ace_layout import image_size
from scrbench.datasets.images import PNG_END, PNG_SIGNATURE, TRUNCATED_PNG, load_depth, load_gray, load_labels
from scrbench.datasets.labels import LABEL_NAMES
from scrbench.datasets.loader import scan_scene
from scrbench.datasets.scene import Frame, Scene
from scrbench.errors import DataError
from scrbench.files import os_cause
from scrbench.progress import progress_bar


@dataclass
class CheckResult:
    path: Path
    scene: Scene | None
    problems: list[DataError] = field(default_factory=list)
    summary: dict[str, Any] | None = None

    @property
    def ok(self) -> bool:
        return not self.problems


def _ends(path: Path, n: int = 64) -> tuple[bytes, bytes]:
    """The first 8 and the last ``n`` bytes of a file."""
    with open(path, "rb") as fh:
        head = fh.read(8)
        fh.seek(0, os.SEEK_END)
        fh.seek(max(0, fh.tell() - n))
        return head, fh.read()


def truncation(path: Path) -> DataError | None:
    """A JPEG without its end-of-image marker or a PNG without its end chunk (read from the file's
    ends only). libjpeg decodes a truncated file into a partly grey image with only a warning."""
    if path.suffix.lower() not in (".jpg", ".jpeg", ".png"):
        return None
    try:
        head, tail = _ends(path)
    except OSError as exc:
        return DataError(path, f"cannot read file ({os_cause(exc)})")
    if head.startswith(PNG_SIGNATURE) and PNG_END not in tail:
        return DataError(path, TRUNCATED_PNG)
    if head.startswith(b"\xff\xd8") and not tail.rstrip(b"\x00\r\n ").endswith(b"\xff\xd9"):
        return DataError(path, "truncated JPEG (no end-of-image marker)")
    return None


def _principal_point(frame: Frame, width: int, height: int) -> list[DataError]:
    cx, cy = frame.K[0, 2], frame.K[1, 2]
    if 0 <= cx <= width and 0 <= cy <= height:
        return []
    calibration = frame.image.parent.parent / "calibration" / f"{frame.id}.txt"  # ACE layout
    return [DataError(calibration if calibration.is_file() else frame.image,
                      f"principal point ({cx:g}, {cy:g}) lies outside the {width}x{height} image")]


#: PIL modes of the maps a frame may carry: depth is single-channel 16-bit, labels single-channel 8-bit.
_MAP_MODES = {"depth": ("I;16", "I;16B", "I;16L", "I"), "labels": ("L", "P")}


def inspect_frame(frame: Frame) -> tuple[tuple[int, int] | None, list[DataError]]:
    """What a frame's file headers and tails say, without decoding pixels (see the module docstring):
    (width, height) of the image and the problems."""
    problem = truncation(frame.image)
    if problem is not None:
        return None, [problem]
    try:
        width, height = image_size(frame.image)
    except DataError as exc:
        return None, [exc]
    problems = _principal_point(frame, width, height)
    for kind, path in (("depth", frame.depth), ("labels", frame.labels)):
        if path is not None and (problem := inspect_map(kind, path, (width, height))) is not None:
            problems.append(problem)
    return (width, height), problems


def inspect_map(kind: str, path: Path, size: tuple[int, int]) -> DataError | None:
    """What the header and tail of a frame's ``kind`` map ("depth" or "labels") say against its image's
    (width, height): truncated, unreadable, another size or the wrong bit depth (None: sound). Shared by
    ``check``, ``run``'s preflight and ``score --dcre``, so each refuses the same maps."""
    problem = truncation(path)
    if problem is not None:
        return problem
    try:
        with open(path, "rb") as fh, Image.open(fh) as im:
            found, mode = im.size, im.mode
    except (UnidentifiedImageError, OSError, ValueError):
        return DataError(path, "cannot read image header (corrupt or unsupported format)")
    width, height = size
    if found != (width, height):
        return DataError(path, f"{kind} is {found[0]}x{found[1]}, image is {width}x{height}")
    if mode not in _MAP_MODES[kind]:
        what = "a single-channel 16-bit PNG" if kind == "depth" else "a single-channel image"
        return DataError(path, f"{kind} must be {what}, got image mode {mode}")
    return None


def preflight_scene(path: Path, workers: int | None = None) -> Scene:
    """The scene at ``path`` after reading and inspecting every frame (what ``scrbench run`` checks
    before it starts a job); the first problem raises its DataError."""
    scene, problems = scan_scene(Path(path))
    if problems:
        raise problems[0]
    assert scene is not None
    with ThreadPoolExecutor(max_workers=workers or min(4, os.cpu_count() or 1)) as pool:
        for _, frame_problems in pool.map(inspect_frame, scene.frames):
            if frame_problems:
                raise frame_problems[0]
    return scene


def decode_frame(frame: Frame) -> tuple[tuple[int, int] | None, list[DataError]]:
    """Decode a frame's image, depth and labels; (width, height) of the image and the problems."""
    problem = truncation(frame.image)
    if problem is not None:
        return None, [problem]
    try:
        image = load_gray(frame.image, verify=True)
    except DataError as exc:
        return None, [exc]
    height, width = image.shape[:2]
    problems = _principal_point(frame, width, height)
    for kind, path, loader in (("depth", frame.depth, load_depth), ("labels", frame.labels, load_labels)):
        if path is None:
            continue
        try:
            data = loader(path, verify=True)
        except DataError as exc:
            problems.append(exc)
            continue
        if data.shape != (height, width):
            problems.append(DataError(path, f"{kind} is {data.shape[1]}x{data.shape[0]}, "
                                            f"image is {width}x{height}"))
        elif kind == "labels":
            unknown = sorted(set(np.unique(data).tolist()) - set(LABEL_NAMES))
            if unknown:
                problems.append(DataError(path, f"unknown label values {unknown} (known: "
                                                f"{sorted(LABEL_NAMES)})"))
    return (width, height), problems


def summarize(scene: Scene, sizes: dict[str, tuple[int, int]]) -> dict[str, Any]:
    """A JSON-ready summary: frames, resolutions, focal range, depth/labels per split; extent."""
    splits: dict[str, Any] = {}
    for split, frames in (("mapping", scene.mapping), ("query", scene.queries)):
        resolutions: dict[str, int] = {}
        for f in frames:
            w, h = sizes[f"{split}/{f.id}"]
            resolutions[f"{w}x{h}"] = resolutions.get(f"{w}x{h}", 0) + 1
        fx = np.array([f.K[0, 0] for f in frames])
        fy = np.array([f.K[1, 1] for f in frames])
        splits[split] = {
            "frames": len(frames),
            "resolutions": dict(sorted(resolutions.items(), key=lambda kv: -kv[1])),
            "fx": [float(fx.min()), float(fx.max())],
            "fy": [float(fy.min()), float(fy.max())],
            "depth": sum(f.depth is not None for f in frames),
            "labels": sum(f.labels is not None for f in frames),
        }
    centers = np.stack([f.center for f in scene.frames])
    lo, hi = centers.min(axis=0), centers.max(axis=0)
    return {
        "path": str(scene.root) if scene.root is not None else None,
        "name": scene.name,
        "dataset": scene.dataset,
        "metadata": scene.metadata,
        "splits": splits,
        "camera_extent": {"min": lo.tolist(), "max": hi.tolist(), "size": (hi - lo).tolist()},
    }


def check_scene(path: Path, progress: bool = True, workers: int | None = None) -> CheckResult:
    """Read the scene at ``path``, decode every file (threads: the decoders release the GIL)."""
    path = Path(path)
    scene, problems = scan_scene(path)
    result = CheckResult(path=path, scene=scene, problems=list(problems))
    if scene is None:
        return result
    # Frames with reading problems are already left out; decode the others to find the rest.
    keyed = [(f"mapping/{f.id}", f) for f in scene.mapping] + [(f"query/{f.id}", f) for f in scene.queries]
    sizes: dict[str, tuple[int, int]] = {}
    workers = workers or min(4, os.cpu_count() or 1)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        decoded = pool.map(decode_frame, [f for _, f in keyed])
        bar = progress_bar(decoded, total=len(keyed), desc=f"check {scene.name}", unit="frame",
                           disable=not progress)
        for (key, _), (size, frame_problems) in zip(keyed, bar, strict=True):
            result.problems.extend(frame_problems)
            if size is not None:
                sizes[key] = size
    if not result.problems:
        result.summary = summarize(scene, sizes)
    return result


def _range(values: list[float], unit: str) -> str:
    lo, hi = values
    return f"{lo:.2f} {unit}" if np.isclose(lo, hi) else f"{lo:.2f}..{hi:.2f} {unit}"


def format_summary(summary: dict[str, Any]) -> list[str]:
    """Human-readable lines of a ``summarize`` result."""
    meta = dict(summary["metadata"])
    metric = bool(meta.pop("metric", True))
    unit = "m" if metric else "units"
    lines = [f"scene {summary['name']} (dataset {summary['dataset']}, "
             f"{'metric' if metric else 'not metric'}, ground truth: {meta.pop('gt_source', 'unknown')})"]
    if summary.get("path"):
        lines.append(f"  path        {summary['path']}")
    splits = summary["splits"]
    lines.append("  frames      " + ", ".join(f"{s['frames']} {name}" for name, s in splits.items()))
    for name, s in splits.items():
        res = ", ".join(f"{r} ({n})" for r, n in s["resolutions"].items())
        lines.append(f"  {name:<11} resolution {res}; fx {_range(s['fx'], 'px')}, fy {_range(s['fy'], 'px')}")
    extent = summary["camera_extent"]
    box = ", ".join(f"{axis} {lo:.2f}..{hi:.2f}" for axis, lo, hi in zip("xyz", extent["min"], extent["max"],
                                                                          strict=True))
    size = " x ".join(f"{v:.2f}" for v in extent["size"])
    lines.append(f"  cameras     {box} {unit} (box {size} {unit})")
    extras = []
    for kind in ("depth", "labels"):
        counts = [f"{s[kind]}/{s['frames']} {name}" for name, s in splits.items()]
        extras.append(f"{kind} {', '.join(counts)}" if any(s[kind] for s in splits.values()) else f"{kind} none")
    lines.append(f"  extras      {'; '.join(extras)}")
    if meta:
        lines.append("  metadata    " + ", ".join(f"{k}={_short(v)}" for k, v in sorted(meta.items())))
    return lines


def _short(value: Any) -> str:
    """A metadata value fit for one line (``--json`` has them in full)."""
    if isinstance(value, dict) and (len(value) > 3 or any(isinstance(v, dict | list) for v in value.values())):
        return f"{{{len(value)} keys}}"
    if isinstance(value, list) and len(value) > 4:
        return f"[{len(value)} items]"
    text = str(value)
    return text if len(text) <= 80 else text[:77] + "..."
