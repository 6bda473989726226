"""ACE (Brachmann et al., CVPR 2023): a frozen backbone, one scene-specific head trained on a buffer
of augmented features with the reprojection loss, and PnP-RANSAC at query time (docs/methods.md)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from scrbench.datasets.scene import Scene
from scrbench.methods.ace.config import FAMILY
from scrbench.methods.base import Model
from scrbench.methods.common.buffer import fill_buffer
from scrbench.methods.common.convergence import training_budget
from scrbench.methods.common.scr_method import ScrConfig, ScrMethod
from scrbench.methods.common.trainer import HeadTrainer
from scrbench.methods.device import describe_device
from scrbench.seeds import derive_seed


@dataclass(frozen=True)
class AceConfig(ScrConfig):
    """ACE reads the common profile and its own fields (``ace.epochs``, methods/ace/config.py)."""

    PROFILE_FAMILIES: ClassVar[tuple[str, ...]] = (FAMILY,)


class AceMethod(ScrMethod):
    """One buffer fill, one training run of ``trainer_class`` (a subclass may train differently: the
    README's plugin weights the buffer's rows by their reprojection error)."""

    family: ClassVar[str] = FAMILY
    config: AceConfig
    trainer_class: ClassVar[type[HeadTrainer]] = HeadTrainer

    def map(self, scene: Scene, workdir: Path, seed: int = 0, progress: bool = True) -> Model:
        workdir = Path(workdir)
        workdir.mkdir(parents=True, exist_ok=True)
        device = self.device
        t0 = time.perf_counter()
        backbone = self.backbone()
        buffer = fill_buffer(scene.mapping, backbone, self.profile, device, derive_seed(seed, "fill", 0),
                             progress=progress)
        t1 = time.perf_counter()
        head = self.new_head(scene.mapping, seed)
        epochs = self.profile.of(FAMILY).epochs
        trainer = self.trainer_class(head, self.profile, epochs, len(buffer), device, derive_seed(seed, "train"))
        stats = trainer.train_epochs(buffer, epochs, progress=progress)
        path = self.save_head(head, workdir)
        meta = {
            "backbone": backbone.name,
            "device": describe_device(device),
            "train": stats,
            "buffer": {"features": len(buffer), "views": buffer.num_views,
                       "bytes_per_feature": buffer.bytes_per_feature(), "seconds": t1 - t0},
            "mapping_frames": len(scene.mapping),
            "clamp_probes": trainer.clamp_probes,
            "budget": training_budget(FAMILY, epochs, trainer, len(scene.mapping), buffer.num_views).as_dict(),
        }
        return Model(files=[path], meta=meta, seed=seed)
