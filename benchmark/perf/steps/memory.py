"""Memory: bytes per buffer row, the paper's buffer against a 24 GB GPU, and the peak RSS of mapping
one scene with ACE (in a child process, ``rss_child``)."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from scrbench.benchmark.perf import rss_child
from scrbench.benchmark.perf.steps.base import BenchStep
from scrbench.defaults import KITTI_ENV, kitti_path
from scrbench.errors import ScrbenchError
from scrbench.methods.profiles import get_profile

if TYPE_CHECKING:
    import torch

    from scrbench.benchmark.perf.sizes import BenchSize

#: A 24 GB GPU (the paper profile's buffer must fit one), in bytes.
GPU_24GB = 24e9
#: Per view of the buffer (shared by its rows): world-to-camera 4x4 + K + K^-1 in float32, source int64.
BUFFER_VIEW_BYTES = 4 * (16 + 9 + 9) + 8


def buffer_figures() -> dict[str, float]:
    """Bytes per buffer row as TrainingBuffer stores them, and the paper profile's buffer size."""
    # lazy: loads torch ~6 s, cv2 ~0.4 s (cold); not every user of this module needs it
    from scrbench.methods.common.buffer import bytes_per_feature

    paper = get_profile("paper")
    dim_ace, dim_xfeat = 512, 64
    per_row_ace = bytes_per_feature(dim_ace)
    out: dict[str, float] = {
        "buffer_bytes_per_feature_ace": float(per_row_ace),
        "buffer_bytes_per_feature_xfeat": float(bytes_per_feature(dim_xfeat)),
        "buffer_view_bytes": float(BUFFER_VIEW_BYTES),
    }
    paper_bytes = paper.buffer_size * per_row_ace + (paper.buffer_size / paper.samples_per_image) * BUFFER_VIEW_BYTES
    out["paper_buffer_gib"] = paper_bytes / 2**30
    out["paper_buffer_of_24gb_fraction"] = paper_bytes / GPU_24GB
    return out


def real_scene(size: BenchSize) -> tuple[Path | None, str]:
    """The real sequence the size maps (``kitti``: the one at ``$SCRBENCH_KITTI``), or None and why
    the generated scene is mapped instead."""
    if size.rss_scene != "kitti":
        return None, ""
    path = kitti_path()
    if path is None:
        return None, f"${KITTI_ENV} is not set, so the generated scene was mapped instead"
    if not (path / "train").is_dir():
        return None, f"{path} (${KITTI_ENV}) has no train/ folder, so the generated scene was mapped instead"
    return path, ""


def bench_memory(size: BenchSize, device: torch.device, workdir: Path,
                 notes: dict[str, str] | None = None) -> dict[str, float]:
    """Bytes per buffer row, the paper buffer against a 24 GB GPU, and the peak RSS of mapping one
    scene with ACE in a child process (``rss_profile``; ``planar``: a 12-frame generated 320x240
    scene, ``kitti``: the sequence at ``$SCRBENCH_KITTI``, the generated scene when it is absent)."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    notes = {} if notes is None else notes
    out = buffer_figures()
    cuts = (f", epochs cut to {size.rss_epochs}" if size.rss_epochs else "") + (
        f", buffer cut to {size.rss_buffer:,} features" if size.rss_buffer else "") + (
        f", {size.rss_threads} thread(s)" if size.rss_threads else "")
    if size.rss_scene == "none":
        notes["rss"] = f"not measured ({size.name} size)"
        return out
    scene, fallback = real_scene(size)
    work = workdir / "rss"
    work.mkdir(parents=True, exist_ok=True)
    args = ["--work", str(work), "--profile", size.rss_profile, "--device", str(device),
            "--threads", str(size.rss_threads or torch.get_num_threads())]
    if scene is not None:
        args += ["--scene", str(scene)]
    if size.rss_epochs:
        args += ["--epochs", str(size.rss_epochs)]
    if size.rss_buffer:
        args += ["--buffer-size", str(size.rss_buffer)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    proc = subprocess.run([sys.executable, "-m", rss_child.__name__, *args], capture_output=True, text=True,
                          env={**os.environ, "TQDM_DISABLE": "1"})
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        raise ScrbenchError(f"mapping for the peak-RSS measurement failed: {tail[0]}")
    try:
        result = rss_child.parse_result(proc.stdout)
    except ValueError as exc:
        raise ScrbenchError(f"mapping for the peak-RSS measurement: {exc}") from None
    children_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    out["mapping_peak_rss_mib"] = float(result["hwm_kib"]) / 1024
    # The child's own VmHWM is the figure. ru_maxrss is not: Linux folds the pre-exec RSS, i.e. this
    # (parent) process's RSS at fork, into the child's maxrss, so RUSAGE_CHILDREN reads ~950 MiB here
    # after the other steps for a ~400 MiB mapping. Kept as a bound.
    if children_kib > before:
        out["mapping_children_maxrss_mib"] = children_kib / 1024
    out["mapping_wall_s"] = float(result["seconds"])
    out["mapping_frames"] = float(result["frames"])
    what = (f"{result['scene']} ({scene})" if scene is not None
            else f"the generated planar scene ({int(result['frames'])} mapping frames, 320x240; not a real scene)")
    notes["rss"] = f"ACE, {size.rss_profile} profile{cuts}, {what}" + (f"; {fallback}" if fallback else "")
    notes["rss_scene"] = (f"{result['scene']} ({int(result['frames'])} mapping frames, profile {size.rss_profile}"
                          f"{f', {size.rss_epochs} epochs' if size.rss_epochs else ''})")
    return out


STEP = BenchStep("memory", bench_memory, "bytes per buffer row, the paper buffer against 24 GB, the peak RSS of "
                 "mapping a scene", uses_workdir=True, writes_notes=True)
