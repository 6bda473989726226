"""Map one scene with ACE and report the process's peak RSS: the child of the ``memory`` step.

Run as ``python -m scrbench.benchmark.perf.rss_child --work DIR [--scene PATH] ...``. The peak must
be the mapping's own, so it runs in a fresh process: the parent has held the other steps' tensors,
and Linux folds a parent's RSS at fork into the child's ``ru_maxrss``. The figure is the child's
VmHWM (its address space's peak since exec). The result is one line on stdout, ``RESULT_PREFIX``
followed by a JSON object: ``seconds`` (mapping wall time), ``frames`` (mapping frames), ``scene``
(its name), ``hwm_kib`` (the peak, KiB).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from scrbench.benchmark.perf.fixtures import planar_scene
from scrbench.datasets.loader import load_scene
from scrbench.errors import ScrbenchError
from scrbench.methods.profiles import get_profile
from scrbench.methods.registry import create_method

if TYPE_CHECKING:
    from scrbench.methods.ace.method import AceMethod

RESULT_PREFIX = "rss-child-result: "
#: The generated scene's mapping frames (320x240) when no real scene is given.
PLANAR_FRAMES = 12


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m scrbench.benchmark.perf.rss_child", description=__doc__.split("\n")[0])
    p.add_argument("--work", type=Path, required=True, help="scratch folder (the generated scene and the model)")
    p.add_argument("--scene", type=Path, default=None,
                   help="a scene in the ACE layout (default: a generated planar scene under --work)")
    p.add_argument("--frames", type=int, default=PLANAR_FRAMES, help="mapping frames of the generated scene")
    p.add_argument("--profile", default="quick", help="the mapping profile (quick, cpu, paper)")
    p.add_argument("--epochs", type=int, default=None, help="epochs instead of the profile's")
    p.add_argument("--buffer-size", type=int, default=None, help="buffer features instead of the profile's")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    return p


def peak_rss_kib() -> int:
    """VmHWM of this process (KiB), or ru_maxrss where /proc is not there."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


def map_scene(args: argparse.Namespace) -> dict[str, object]:
    """Map the scene the arguments name; the figures of the result line."""
    if args.scene is not None:  # first: a missing scene fails before torch is imported

        scene = load_scene(args.scene)
    else:
        scene = planar_scene(args.work / "scene", n_mapping=args.frames, n_queries=1, size=(240, 320))
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch


    if args.threads:
        torch.set_num_threads(args.threads)
    profile = get_profile(args.profile)
    changes = {k: v for k, v in (("epochs", args.epochs), ("buffer_size", args.buffer_size)) if v is not None}
    if changes:
        profile = profile.replace(**changes)
    method = cast("AceMethod", create_method("ace", profile, args.device))
    start = time.perf_counter()
    method.map(scene, args.work / "model", progress=False)
    seconds = time.perf_counter() - start
    return {"seconds": seconds, "frames": len(scene.mapping), "scene": scene.name, "hwm_kib": peak_rss_kib()}


def parse_result(stdout: str) -> dict[str, Any]:
    """The result object of a child's stdout (the last result line); a ValueError when there is none."""
    for line in reversed(stdout.splitlines()):
        if line.startswith(RESULT_PREFIX):
            return json.loads(line[len(RESULT_PREFIX):])
    raise ValueError("no result line in the child's output")


def main(argv: list[str] | None = None) -> int:
    """Map, print the result line; a ScrbenchError (a missing or corrupt scene...) is one line on
    stderr and exit status 2, which the parent reports."""

    args = parser().parse_args(argv)
    try:
        args.work.mkdir(parents=True, exist_ok=True)
        result = map_scene(args)
    except ScrbenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(RESULT_PREFIX + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
