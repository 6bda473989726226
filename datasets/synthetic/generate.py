"""Write a synthetic scene to disk in the ACE layout plus depth and labels.

    <out>/{train,test}/rgb/<stem>.png          8-bit RGB
    <out>/{train,test}/poses/<stem>.txt        4x4 camera-to-world, metres, OpenCV camera axes
    <out>/{train,test}/calibration/<stem>.txt  3x3 K
    <out>/{train,test}/depth/<stem>.png        16-bit z-depth in mm along the optical axis, 0 = none (sky)
    <out>/{train,test}/labels/<stem>.png       uint8 datasets.labels.Label per pixel
    <out>/scene.json                           name, dataset, kind, seed, generator version, config, ...

Generation is deterministic in (kind, seed, config, generator version) and idempotent: a complete
scene made from the same inputs is reused. It is written to a temporary folder beside ``out`` and
renamed into place at the end, so an interrupted run never leaves a half-written scene.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from scrbench.datasets.ace_layout import write_ace_frame, write_scene_metadata
from scrbench.datasets.labels import LABEL_NAMES
from scrbench.datasets.synthetic.config import GENERATOR_VERSION, KINDS, SyntheticConfig
from scrbench.datasets.synthetic.render import MAX_DEPTH_M, intrinsics, render_view
from scrbench.datasets.synthetic.scenes import BUILDERS, SceneModel
from scrbench.datasets.synthetic.trajectories import TRAJECTORIES, Shot
from scrbench.errors import DataError, ScrbenchError
from scrbench.progress import progress_bar

SUBFOLDERS = ("rgb", "poses", "calibration", "depth", "labels")
_KIND_CODE = {"outdoor": 0, "indoor": 1}


def stem(index: int) -> str:
    return f"frame_{index:06d}"


def build(kind: str, seed: int, cfg: SyntheticConfig) -> tuple[SceneModel, list[Shot], list[Shot]]:
    """The scene model and its mapping and query shots; separate streams per purpose so that, e.g.,
    changing the frame count leaves the scene's layout and textures unchanged."""
    if kind not in KINDS:
        raise ScrbenchError(f"unknown synthetic scene kind {kind!r} (choose from {', '.join(KINDS)})")
    code = _KIND_CODE[kind]
    model = BUILDERS[kind](np.random.default_rng([seed, code, 0]), cfg)
    mapping, queries = TRAJECTORIES[kind](np.random.default_rng([seed, code, 1]), cfg)
    return model, mapping, queries


#: Fields a generated scene's name spells out when they differ from the default (the frame counts,
#: the image size, the focal length): what a user changes most (``scrbench synth --frames``, a spec's
#: ``n_mapping=24``); every other changed field goes into a short fingerprint of the changes.
_SPELLED = ("n_mapping", "n_query", "width", "height", "focal")


def _number(value: float | int) -> str:
    """A number as a name part: ``24``, ``250.5`` -> ``250p5`` (no dot in a name)."""
    text = f"{value:g}" if isinstance(value, float) else str(int(value))
    return text.replace(".", "p").replace("-", "m")


def synthetic_scene_name(kind: str, seed: int = 0, config: SyntheticConfig | None = None) -> str:
    """The scene's name (what the store records), which identifies its content: ``synthetic_<kind>``
    for seed 0 and the default configuration (the scenes of the demo), ``_seed<N>`` for another seed,
    and, for another configuration, its changes: ``_n<mapping>x<query>`` for other frame counts,
    ``_<width>x<height>px`` for another image size, ``_f<focal>`` for another focal length, and
    ``_c<8 hex>`` (a hash of the changes) for any other field. So a 24+12-frame room
    (``synthetic_indoor_n24x12``) never shares a row of the tables with the 60+20-frame one."""
    name = f"synthetic_{kind}" if int(seed) == 0 else f"synthetic_{kind}_seed{int(seed)}"
    if config is None:
        return name
    default = SyntheticConfig()
    changed = {f.name: getattr(config, f.name) for f in dataclasses.fields(SyntheticConfig)
               if getattr(config, f.name) != getattr(default, f.name)}
    if "n_mapping" in changed or "n_query" in changed:
        name += f"_n{config.n_mapping}x{config.n_query}"
    if "width" in changed or "height" in changed:
        name += f"_{config.width}x{config.height}px"
    if "focal" in changed:
        name += f"_f{_number(config.focal_px)}"
    rest = {k: v for k, v in changed.items() if k not in _SPELLED}
    if rest:
        values = config.to_json()
        text = json.dumps({k: values[k] for k in rest}, sort_keys=True)
        name += f"_c{hashlib.sha256(text.encode()).hexdigest()[:8]}"
    return name


def expected_metadata(kind: str, seed: int, cfg: SyntheticConfig) -> dict[str, Any]:
    return {"name": synthetic_scene_name(kind, seed, cfg), "dataset": "synthetic", "metric": True,
            "gt_source": "synthetic", "kind": kind, "seed": int(seed), "generator_version": GENERATOR_VERSION,
            "config": cfg.to_json()}


def is_complete(out: Path, kind: str, seed: int, cfg: SyntheticConfig) -> bool:
    """True when ``out`` holds every file of the scene that (kind, seed, cfg) would generate."""
    try:
        meta = json.loads((out / "scene.json").read_text())
    except (OSError, ValueError):
        return False
    want = expected_metadata(kind, seed, cfg)
    if any(meta.get(k) != v for k, v in want.items()) or meta.get("incomplete"):
        return False
    for split, n in (("train", cfg.n_mapping), ("test", cfg.n_query)):
        for sub in SUBFOLDERS:
            folder = out / split / sub
            if not folder.is_dir() or sum(1 for _ in folder.iterdir()) != n:
                return False
    return True


def generate_scene(kind: str, out: Path, seed: int = 0, config: SyntheticConfig | None = None,
                   progress: bool = True) -> Path:
    """Generate the ``kind`` ("outdoor" or "indoor") scene into ``out`` and return ``out``.

    Reuses ``out`` when it already holds the complete scene of the same kind, seed, config and
    generator version. Replaces an older synthetic scene there; refuses to touch a folder that
    holds anything else.
    """
    cfg = config or SyntheticConfig()
    out = Path(out)
    if kind not in KINDS:
        raise ScrbenchError(f"unknown synthetic scene kind {kind!r} (choose from {', '.join(KINDS)})")
    if is_complete(out, kind, seed, cfg):
        return out
    if out.exists():
        if not out.is_dir():
            raise DataError(out, "exists and is not a folder")
        if any(out.iterdir()) and not _is_synthetic(out):
            raise DataError(out, "folder is not empty and holds no synthetic scene; refusing to overwrite it")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        _write(tmp, kind, seed, cfg, progress)
        if is_complete(out, kind, seed, cfg):  # another process finished the same scene meanwhile
            shutil.rmtree(tmp)
            return out
        old = None
        if out.exists():
            old = out.with_name(f".{out.name}.old-{os.getpid()}")
            os.rename(out, old)
        os.rename(tmp, out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _is_synthetic(out: Path) -> bool:
    try:
        return json.loads((out / "scene.json").read_text()).get("dataset") == "synthetic"
    except (OSError, ValueError, AttributeError):
        return False


def _write(root: Path, kind: str, seed: int, cfg: SyntheticConfig, progress: bool) -> None:
    """Render every frame into ``root`` with the one ACE-layout writer; ``scene.json`` says
    ``incomplete`` until the last frame is written (the reader refuses such a scene)."""
    model, mapping, queries = build(kind, seed, cfg)
    K = intrinsics(cfg)
    code = _KIND_CODE[kind]
    jobs = [("train", "mapping", i, shot) for i, shot in enumerate(mapping)]
    jobs += [("test", "query", len(mapping) + j, shot) for j, shot in enumerate(queries)]
    meta = expected_metadata(kind, seed, cfg)
    write_scene_metadata(root, {**meta, "incomplete": True})
    for split, light, index, shot in progress_bar(jobs, desc=f"synth {kind}", unit="frame", disable=not progress,
                                                  leave=False):
        rng = np.random.default_rng([seed, code, 2, index])
        view = render_view(model, K, shot.cam_to_world, cfg.width, cfg.height, shot.time, light, rng, cfg)
        write_ace_frame(root, split, stem(index), view.rgb, K, shot.cam_to_world, depth=view.depth,
                        labels=view.labels)
    meta.update({
        "frames": {"train": len(mapping), "test": len(queries)},
        "image_size": [cfg.width, cfg.height],
        "conventions": {
            "world": "metres, z up, ground at z = 0",
            "pose": "camera-to-world 4x4, OpenCV camera axes (x right, y down, z forward)",
            "pixel": "pixel (row i, col j) is the ray through image point (j + 0.5, i + 0.5)",
            "depth": f"16-bit PNG, millimetres of z-depth along the optical axis, 0 = none (sky, > {MAX_DEPTH_M} m)",
            "labels": {str(k): v for k, v in LABEL_NAMES.items()},
        },
        "lighting": {split: light.to_json() for split, light in model.lighting.items()},
        "frame_times_s": {"train": "i * frame_interval_s (i = 0, 1, ...)",
                          "test": "(n_mapping + 600 + 3 j) * frame_interval_s (j = 0, 1, ...)"},
        "layout": model.info,
    })
    write_scene_metadata(root, meta)
