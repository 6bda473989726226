"""How much of an image EGFS's first masks keep, per prompt proportion tau: the measurement behind the
choice of how SAM combines prompts (docs/methods.md, "How the prompts become a mask").

The first mask round of every tau follows the same head (round 1 trains on whole images and does not
read tau), so one round-1 head per scene and seed is trained and every tau's masks are grown from
it: the coverages differ only by tau. Run as

    python -m scrbench.benchmark.perf.mask_coverage synthetic:outdoor synthetic:indoor --profile quick

It prints one JSON document: per scene and tau the kept share of cells per mapping image (mean,
standard deviation, min, max) of the expander's masks and of the masks after confidence refinement,
and the prompts per image.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import torch

from scrbench.benchmark.execution.scenes import resolve_scene
from scrbench.datasets.loader import load_scene
from scrbench.datasets.scene import Scene
from scrbench.methods.common.buffer import fill_buffer
from scrbench.methods.common.images import load_frame_image
from scrbench.methods.common.trainer import HeadTrainer, head_ace_loss
from scrbench.methods.egfs import EgfsMethod, create_egfs
from scrbench.methods.egfs.confidence import egfs_loss
from scrbench.methods.profiles import Profile, get_profile
from scrbench.seeds import derive_seed

TAUS = (0.05, 0.10, 0.15, 0.20)


def round_one_head(method: EgfsMethod, scene: Scene, images: Sequence[Any], seed: int) -> torch.nn.Module:
    """The head after EGFS's first round, drawn exactly as ``EgfsMethod.map`` draws it (the same
    seeds, the schedule of all rounds, whole images), without the later rounds."""
    cfg, device = method.config, method.device
    backbone = method.backbone()  # built first, as map does: building it draws from torch's global stream
    head = method.new_head(scene.mapping, seed)
    loss = partial(egfs_loss, alpha=cfg.loss_alpha) if cfg.confidence else head_ace_loss
    budget = int(method.profile.buffer_size)
    trainer = HeadTrainer(head, method.profile, cfg.total_epochs, budget, device, derive_seed(seed, "train"),
                          loss_fn=loss)
    buffer = fill_buffer(scene.mapping, backbone, method.profile, device, derive_seed(seed, "fill", 0),
                         progress=False, images=images)
    trainer.train_epochs(buffer, cfg.rounds()[0], progress=False)
    return head


def measure(scene_specs: Sequence[str | Scene], profile: Profile, taus: Sequence[float] = TAUS, seed: int = 0,
            expander_options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Per scene and tau: the first mask round's coverage (``EgfsMethod.mask_round``'s ``coverage``)."""
    options = dict(expander_options or {})
    out: dict[str, Any] = {"profile": profile.name, "expander": profile.mask_expander, "expander_options": options,
                           "seed": seed, "scenes": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for spec in scene_specs:
            scene = spec if isinstance(spec, Scene) else load_scene(resolve_scene(spec, None, Path(tmp) / "scenes"))
            images = [load_frame_image(f, profile.image_height) for f in scene.mapping]
            head = round_one_head(create_egfs(profile, expander_options=options), scene, images, seed)
            rows = {}
            for tau in taus:
                method = create_egfs(profile, prompt_fraction=tau, expander_options=options)
                _, info = method.mask_round(scene.mapping, images, head)
                rows[f"{tau:g}"] = {**info["coverage"], "prompts_per_image": info["prompts_per_image"]}
            out["scenes"][scene.name] = rows
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenes", nargs="+", help="scene specs (synthetic:outdoor, a folder, ...)")
    parser.add_argument("--profile", default="quick")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--taus", default=",".join(f"{t:g}" for t in TAUS))
    args = parser.parse_args(argv)
    result = measure(args.scenes, get_profile(args.profile), [float(t) for t in args.taus.split(",")], args.seed)
    json.dump(result, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
