"""EGFS (Liu et al., ECCV 2024): ACE trained in rounds on error-guided masks, with a confidence head.

Training: ``epochs`` epochs in rounds of ``round_epochs``, one ``HeadTrainer`` (one LR schedule and
one reprojection clamp schedule) across all rounds. Round 1 samples whole images. After every round
but the last, for every mapping image: the reprojection error map under the ground-truth pose, its
``prompt_fraction`` lowest-error cells as prompts, a mask expander grows them into a mask (or, for
the quantile baselines, the mask is r < Q_q(R)), the pixels below that image's median confidence are
dropped, and the buffer is refilled only from the remaining cells. Inference keeps the cells whose
confidence is above the query's median, then the pose solver as ACE.

Every registered variant (egfs, quantile baselines, ablations, prompt proportions, dual) is an
``EgfsConfig``; nothing is a copy of this code. Every round refills the buffer, masks or not.
"""

from __future__ import annotations

import io
import json
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, ClassVar, cast

import cv2
import numpy as np
import torch

from scrbench.core_seconds import timed_phase
from scrbench.datasets.images import load_labels, load_rgb
from scrbench.datasets.scene import Frame, Scene
from scrbench.defaults import SAM_DECODER_ENV, SAM_ENCODER_ENV
from scrbench.errors import ScrbenchError
from scrbench.files import atomic_write_bytes, atomic_write_text
from scrbench.methods.ace.config import FAMILY as ACE_FAMILY
from scrbench.methods.base import Model
from scrbench.methods.common.buffer import fill_buffer
from scrbench.methods.common.convergence import training_budget
from scrbench.methods.common.heads import ACE_HEAD_FORMAT, RegressionHead
from scrbench.methods.common.images import load_frame_image, resize_to_height
from scrbench.methods.common.inference import CoordinateHead, predict_image
from scrbench.methods.common.scr_method import ScrConfig, ScrMethod
from scrbench.methods.common.trainer import HeadTrainer, head_ace_loss
from scrbench.methods.device import describe_device
from scrbench.methods.egfs.confidence import HEAD_FORMAT, ConfidenceHead, egfs_loss
from scrbench.methods.egfs.config import FAMILY
from scrbench.methods.egfs.error_maps import error_map
from scrbench.methods.egfs.expanders import MaskExpander, create_expander
from scrbench.methods.egfs.masks import (
    QUANTILES,
    cells_to_pixels,
    confidence_threshold,
    label_pixel_counts,
    quantile_mask,
    refine_mask,
    select_prompts,
)
from scrbench.progress import progress_bar
from scrbench.seeds import derive_seed

PICTURE_FILE = "egfs_rounds.npz"
MASK_SOURCES = ("expander", "quantile")
#: Model-file keys of an expander's options: their content is hashed (``expander_fingerprint``), the
#: paths are not, so the same SAM files under another name give the same configuration.
PATH_OPTIONS = ("encoder", "decoder", "device")


@dataclass(frozen=True)
class EgfsConfig(ScrConfig):
    """Everything that changes an EGFS model or its estimates. ``None`` fields take the profile's value
    of EGFS's own fields (``egfs.epochs``, ``egfs.round_epochs``, ``egfs.tau``, ``egfs.alpha``,
    methods/egfs/config.py) when resolved."""

    # rounds and masks
    epochs: int | None = None
    round_epochs: int | None = None          # the mask-refresh schedule: a new mask after every round
    masks: bool = True                       # False: whole (freshly augmented) images every round
    mask_source: str = "expander"            # "expander" (error-guided, EGFS) or "quantile" (r < Q_q(R))
    quantile: float = 0.5                    # q of the quantile baselines
    expander: str = "segments"
    expander_options: tuple[tuple[str, Any], ...] = ()
    expander_fingerprint: str = ""           # content hash of the expander's model files (sam-onnx)
    prompt_fraction: float | None = None     # tau: share of an image's cells that become prompts
    # confidence
    confidence: bool = True                  # confidence head + EGFS loss + inference filtering
    refine_masks: bool = True                # drop mask pixels below sigma (needs confidence)
    refine_quantile: float = 0.5             # sigma rule: that image's q-quantile confidence (median)
    inference_quantile: float = 0.5          # keep query cells whose confidence is above this quantile
    alpha: float | None = None
    picture_frame: int | None = None         # mapping frame recorded for the mask picture (None: middle)

    #: EGFS is ACE trained in rounds: its hash covers ACE's fields too (as it did when they were one
    #: flat profile, so cached EGFS runs stay valid), though it trains for its own ``egfs.epochs``.
    PROFILE_FAMILIES: ClassVar[tuple[str, ...]] = (ACE_FAMILY, FAMILY)
    UNHASHED: ClassVar[tuple[str, ...]] = ("encoder_weights", "picture_frame")

    def identity(self) -> dict[str, Any]:
        out = super().identity()
        if self.uses_expander:
            out["expander_options"] = [[k, v] for k, v in self.expander_options if k not in PATH_OPTIONS]
        else:  # an expander that never runs changes nothing (the quantile baselines, no masks)
            for name in ("expander", "expander_options", "expander_fingerprint", "prompt_fraction"):
                out.pop(name, None)
        return out

    @property
    def uses_expander(self) -> bool:
        """Whether masks are grown by the expander (not by the quantile rule, not absent)."""
        return self.masks and self.mask_source == "expander"

    def __post_init__(self) -> None:
        if self.mask_source not in MASK_SOURCES:
            raise ScrbenchError(f"EGFS: unknown mask_source {self.mask_source!r}; known: {', '.join(MASK_SOURCES)}")
        for name in ("quantile", "refine_quantile", "inference_quantile"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ScrbenchError(f"EGFS: {name} must be in [0, 1], got {getattr(self, name)}")
        if self.prompt_fraction is not None and not 0.0 < self.prompt_fraction <= 1.0:
            raise ScrbenchError(f"EGFS: prompt_fraction must be in (0, 1], got {self.prompt_fraction}")

    # Resolved values -------------------------------------------------------------------------------
    @property
    def total_epochs(self) -> int:
        return int(self.epochs if self.epochs is not None else self.profile.of(FAMILY).epochs)

    @property
    def epochs_per_round(self) -> int:
        return max(1, int(self.round_epochs if self.round_epochs is not None else self.profile.of(FAMILY).round_epochs))

    @property
    def tau(self) -> float:
        return float(self.prompt_fraction if self.prompt_fraction is not None else self.profile.of(FAMILY).tau)

    @property
    def loss_alpha(self) -> float:
        return float(self.alpha if self.alpha is not None else self.profile.of(FAMILY).alpha)

    def rounds(self) -> list[int]:
        """Epochs of each round (the last may be shorter)."""
        total, k = self.total_epochs, self.epochs_per_round
        return [min(k, total - start) for start in range(0, total, k)]


@dataclass
class ImageMasks:
    """One mapping image's mask step (cell maps at stride 8, pixel masks at the image's size)."""

    errors: np.ndarray
    prompts: np.ndarray
    expanded: np.ndarray
    refined: np.ndarray
    confidence: np.ndarray | None


def _confidence(head: torch.nn.Module, trunk: torch.Tensor | None) -> torch.Tensor:
    """The confidence branch on a trunk output: ``head`` is a ``ConfidenceHead`` and ``trunk`` is there
    wherever an EGFS method with confidence asks (its prediction keeps the trunk)."""
    return cast(ConfidenceHead, head).confidence(cast(torch.Tensor, trunk))


class EgfsMethod(ScrMethod):
    family: ClassVar[str] = "egfs"
    config: EgfsConfig

    def __init__(self, name: str, config: EgfsConfig, device: str | None = None):
        super().__init__(name, config, device)
        self._expander: MaskExpander | None = None

    # Without confidence (the ablations) the head, its file and its loss are ACE's.
    @property
    def head_class(self) -> type[torch.nn.Module]:  # type: ignore[override]
        return ConfidenceHead if self.config.confidence else RegressionHead

    @property
    def head_format(self) -> str:  # type: ignore[override]
        return HEAD_FORMAT if self.config.confidence else ACE_HEAD_FORMAT

    @property
    def head_name(self) -> str:  # type: ignore[override]
        return "EGFS head" if self.config.confidence else "scrbench head"

    def expander(self) -> MaskExpander:
        if self._expander is None:
            options = dict(self.config.expander_options)
            if self.config.expander == "sam-onnx":
                options.setdefault("device", str(self.device))
            self._expander = create_expander(self.config.expander, **options)
            self._expander.use_cache(self.results_cache)
        return self._expander

    def use_cache(self, cache) -> None:
        super().use_cache(cache)
        if self._expander is not None:
            self._expander.use_cache(cache)

    def check_parts(self) -> None:
        """The expander's files: ``sam-onnx`` without files configured is one line naming both
        variables; with files, both ONNX sessions open and are checked here."""
        cfg = self.config
        if not cfg.uses_expander:
            return
        options = dict(cfg.expander_options)
        if cfg.expander == "sam-onnx" and not (options.get("encoder") and options.get("decoder")):
            raise ScrbenchError(
                f"mask expander 'sam-onnx' (profile {self.profile.name}, method {self.name}) needs the SAM encoder "
                f"and decoder ONNX files: set {SAM_ENCODER_ENV} and {SAM_DECODER_ENV} (README: SAM masks), or "
                "override the expander (--expander segments, or mask_expander = \"segments\" under "
                "[profile_overrides])")
        self.expander()

    def provenance(self) -> dict[str, Any]:
        out = super().provenance()
        cfg = self.config
        out["expander"] = cfg.expander if cfg.uses_expander else None
        chosen = self.profile.overridden("mask_expander") or cfg.expander != self.profile.of(FAMILY).expander
        if cfg.uses_expander and chosen:
            out["overridden"] = [*out["overridden"], "expander"]
        prompts = dict(cfg.expander_options).get("prompts")
        if cfg.uses_expander and prompts is not None:
            out["expander_prompts"] = prompts  # how SAM combines the prompts (docs/methods.md)
        return out

    # -- mapping -----------------------------------------------------------------------------------
    def map(self, scene: Scene, workdir: Path, seed: int = 0, progress: bool = True) -> Model:
        cfg = self.config
        workdir = Path(workdir)
        workdir.mkdir(parents=True, exist_ok=True)
        device = self.device
        backbone = self.backbone()
        frames = scene.mapping
        images = [load_frame_image(f, self.profile.image_height) for f in frames]
        head = self.new_head(frames, seed)
        loss = partial(egfs_loss, alpha=cfg.loss_alpha) if cfg.confidence else head_ace_loss
        budget = int(self.profile.buffer_size)
        trainer = HeadTrainer(head, self.profile, cfg.total_epochs, budget, device, derive_seed(seed, "train"),
                              loss_fn=loss)
        picture = cfg.picture_frame if cfg.picture_frame is not None else len(frames) // 2
        picture = min(max(0, picture), len(frames) - 1)
        record: list[ImageMasks] = []
        rounds_meta: list[dict[str, Any]] = []
        masks: dict[int, np.ndarray] | None = None
        plan = cfg.rounds()
        for r, epochs in enumerate(plan):
            t0 = time.perf_counter()
            # Every round refills the buffer with fresh augmentations, with or without masks, as EGFS's
            # rounds do: the four ablation rows then differ only in masks and confidence, never in
            # how often the buffer is refreshed (docs/methods.md).
            buffer = fill_buffer(frames, backbone, self.profile, device, derive_seed(seed, "fill", r),
                                 masks=masks, progress=progress, images=images)
            t1 = time.perf_counter()
            cpu0 = time.process_time()
            stats = trainer.train_epochs(buffer, epochs, progress=progress)
            # CPU time next to wall time: on shared cores the ratio of CPU times is the steadier one.
            stats["cpu_seconds"] = time.process_time() - cpu0
            info: dict[str, Any] = {"round": r + 1, "epochs": epochs, "buffer_features": len(buffer),
                                    "buffer_views": buffer.num_views,
                                    "buffer_seconds": t1 - t0, "train": stats,
                                    "masks_used": masks is not None}
            if cfg.masks and r < len(plan) - 1:
                masks, info["mask"] = self.mask_round(frames, images, head, picture, record, progress)
            rounds_meta.append(info)
        path = self.save_head(head, workdir)
        meta: dict[str, Any] = {
            "backbone": backbone.name,
            "device": describe_device(device),
            "confidence": cfg.confidence,
            "head_parameters": sum(p.numel() for p in head.parameters()),
            "rounds": rounds_meta,
            "mapping_frames": len(frames),
            "train_seconds": sum(r["train"]["seconds"] for r in rounds_meta),
            "mask_seconds": sum(r.get("mask", {}).get("seconds", 0.0) for r in rounds_meta),
            "buffer_seconds": sum(r["buffer_seconds"] for r in rounds_meta),
            "clamp_probes": trainer.clamp_probes,
            "budget": training_budget(FAMILY, cfg.total_epochs, trainer, len(frames),
                                      [r["buffer_views"] for r in rounds_meta]).as_dict(),
        }
        coverage = mask_coverage(rounds_meta)
        if coverage:
            meta["mask_coverage"] = coverage
        if record:
            meta["picture_record"] = str(save_round_record(workdir / PICTURE_FILE, frames[picture].id,
                                                           _rgb_at(frames[picture], images[picture]),
                                                           backbone.stride, record))
        atomic_write_text(workdir / "egfs.json", json.dumps(meta, indent=1, default=str))
        return Model(files=[path], meta=meta, seed=seed)

    def image_masks(self, frame: Frame, image: np.ndarray, K: np.ndarray, head: torch.nn.Module,
                    timings: dict[str, float] | None = None) -> ImageMasks:
        """The mask step for one mapping image (``image``/``K`` from ``load_frame_image``)."""
        cfg = self.config
        timings = timings if timings is not None else {}
        stride = self.backbone().stride
        t0 = time.perf_counter()
        coords, pixels, trunk = predict_image(self.backbone(), cast(CoordinateHead, head), image, self.device,
                                              with_trunk=cfg.confidence, cache=self.results_cache)
        errors = error_map(coords, pixels, frame.world_to_cam, K, self.profile)
        confidence = None
        if cfg.confidence:
            with torch.no_grad():
                confidence = _confidence(head, trunk).cpu().numpy()
        t1 = time.perf_counter()
        if cfg.mask_source == "quantile":
            prompts = np.zeros((0, 2), np.float32)
            expanded = cells_to_pixels(quantile_mask(errors, cfg.quantile), image.shape, stride)
        else:
            prompts = select_prompts(errors, pixels, cfg.tau, image.shape)
            expanded = self.expander().expand(_rgb_at(frame, (image, K)), prompts)
        t2 = time.perf_counter()
        refined = expanded
        if confidence is not None and cfg.refine_masks:
            refined = refine_mask(expanded, confidence, stride, cfg.refine_quantile)
        t3 = time.perf_counter()
        for key, dt in (("error_maps", t1 - t0), ("expand", t2 - t1), ("refine", t3 - t2)):
            timings[key] = timings.get(key, 0.0) + dt
        return ImageMasks(errors, prompts, expanded, refined, confidence)

    @timed_phase("masks")
    def mask_round(self, frames: Sequence[Frame], images: Sequence[tuple[np.ndarray, np.ndarray]],
                   head: torch.nn.Module, picture: int | None = None, record: list[ImageMasks] | None = None,
                   progress: bool = False) -> tuple[dict[int, np.ndarray] | None, dict[str, Any]]:
        """Masks of every mapping image after a round, and their statistics (timings, kept fractions,
        per-label keep fractions of the EGFS and quantile masks). ``None`` masks: all were empty."""
        start = time.perf_counter()
        cpu_start = time.process_time()
        timings: dict[str, float] = {}
        masks: dict[int, np.ndarray] = {}
        expanded_masks: list[np.ndarray] = []
        counts: dict[str, dict[str, list[int]]] = {}
        prompts = 0
        diagnostics = diagnostics_cpu = 0.0
        stride = self.backbone().stride
        head.eval()
        for i, frame in enumerate(progress_bar(frames, desc="masks", unit="img", disable=not progress, leave=False)):
            image, K = images[i]
            step = self.image_masks(frame, image, K, head, timings)
            masks[i] = step.refined
            expanded_masks.append(step.expanded)
            prompts += len(step.prompts)
            if frame.labels is not None:
                t0, c0 = time.perf_counter(), time.process_time()
                labels = load_labels(frame.labels)
                compared = {"expanded": step.expanded, "refined": step.refined}
                for q in QUANTILES:
                    # both readings of the quantile baselines: the plain mask, and (with a confidence
                    # head) the mask after EGFS's refinement
                    qmask = cells_to_pixels(quantile_mask(step.errors, q), image.shape, stride)
                    compared[f"quantile-q{q}"] = qmask
                    if step.confidence is not None and self.config.refine_masks:
                        compared[f"quantile-conf-q{q}"] = refine_mask(qmask, step.confidence, stride,
                                                                      self.config.refine_quantile)
                for kind, mask in compared.items():
                    for name, (kept, total) in label_pixel_counts(mask, labels).items():
                        acc = counts.setdefault(kind, {}).setdefault(name, [0, 0])
                        acc[0] += kept
                        acc[1] += total
                diagnostics += time.perf_counter() - t0
                diagnostics_cpu += time.process_time() - c0
            if i == picture and record is not None:
                record.append(step)
        kept_share = float(np.mean([m.mean() for m in masks.values()]))
        coverage = {"expanded": cell_coverage(expanded_masks, stride), "refined": cell_coverage(masks.values(), stride)}
        info: dict[str, Any] = {
            "seconds": time.perf_counter() - start - diagnostics,
            "cpu_seconds": time.process_time() - cpu_start - diagnostics_cpu,
            **{f"{k}_seconds": v for k, v in timings.items()},
            "diagnostics_seconds": diagnostics,
            "kept_fraction": kept_share, "coverage": coverage, "prompts_per_image": prompts / max(1, len(frames)),
            "empty_masks": sum(1 for m in masks.values() if not m.any()),
        }
        if counts:
            # Pooled over the mapping images: kept pixels of a class / pixels of that class.
            info["label_keep"] = {kind: {n: k / t for n, (k, t) in per_label.items() if t}
                                  for kind, per_label in counts.items()}
        if not any(m.any() for m in masks.values()):
            info["fallback"] = "every mask was empty: next round samples whole images"
            return None, info
        return masks, info

    # -- localization ------------------------------------------------------------------------------
    @property
    def uses_trunk(self) -> bool:
        return self.config.confidence

    def select_cells(self, head: torch.nn.Module, coords: np.ndarray, pixels: np.ndarray,
                     trunk: torch.Tensor | None) -> tuple[np.ndarray, np.ndarray]:
        """EGFS's inference filtering: the cells whose confidence is above the query's median."""
        coords, pixels = coords.reshape(-1, 3), pixels.reshape(-1, 2)
        if not self.config.confidence or trunk is None:
            return coords, pixels
        with torch.no_grad():
            conf = _confidence(head, trunk).reshape(-1).cpu().numpy()
        keep = conf > confidence_threshold(conf, self.config.inference_quantile)
        return coords[keep], pixels[keep]

    def confidence_map(self, model: Model, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        """(RGB image at the profile's height, (h, w) confidence) of one frame, for pictures."""
        if not self.config.confidence:
            raise ScrbenchError(f"method {self.name!r} has no confidence head")
        head = cast(ConfidenceHead, self.load_model_head(model))
        image, K = load_frame_image(frame, self.profile.image_height)
        _, _, trunk = predict_image(self.backbone(), cast(CoordinateHead, head), image, self.device, with_trunk=True)
        with torch.no_grad():
            conf = _confidence(head, trunk).cpu().numpy()
        return _rgb_at(frame, (image, K)), conf


def cell_coverage(masks: Iterable[np.ndarray], stride: int) -> dict[str, float]:
    """The kept share of cells per image (a cell is kept when the mask holds its centre pixel,
    ``stride * (cell + 0.5)``), as mean, standard deviation, min and max over the images."""
    shares = np.array([m[stride // 2::stride, stride // 2::stride].mean() for m in masks], dtype=np.float64)
    if shares.size == 0:
        return {"mean": float("nan"), "std": float("nan"), "min": float("nan"), "max": float("nan"), "images": 0}
    return {"mean": float(shares.mean()), "std": float(shares.std()), "min": float(shares.min()),
            "max": float(shares.max()), "images": int(shares.size)}


def mask_coverage(rounds: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per mask round: its coverage (the expander's mask, and after confidence refinement); what the
    report shows and docs/methods.md measures against tau."""
    return [{"round": r["round"], **r["mask"]["coverage"]} for r in rounds if "coverage" in r.get("mask", {})]


def _rgb_at(frame: Frame, gray_and_K: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The frame's colour image at the size of its loaded grayscale image (what SAM expects)."""
    gray = gray_and_K[0]
    rgb, _ = resize_to_height(load_rgb(frame.image), frame.K, gray.shape[0])
    if rgb.shape[:2] != gray.shape:
        rgb = cv2.resize(rgb, (gray.shape[1], gray.shape[0]), interpolation=cv2.INTER_AREA)
    return rgb


def save_round_record(path: Path, frame_id: str, image: np.ndarray, stride: int,
                      rounds: Sequence[ImageMasks]) -> Path:
    """One mapping image's mask steps, round by round (what ``pictures.plot_mask_rounds`` draws)."""
    arrays: dict[str, np.ndarray] = {"frame_id": np.array(frame_id), "image": image,
                                     "stride": np.array(stride), "rounds": np.array(len(rounds))}
    for r, step in enumerate(rounds):
        for key in ("errors", "prompts", "expanded", "refined", "confidence"):
            value = getattr(step, key)
            if value is not None:
                arrays[f"r{r}_{key}"] = value
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)  # type: ignore[arg-type]  # arrays by name, not the options
    atomic_write_bytes(path, buffer.getvalue())
    return path


def load_round_record(path: str | Path) -> dict[str, Any]:
    """{frame_id, image, stride, rounds: [ {errors, prompts, expanded, refined, confidence?} ]}."""
    with np.load(path, allow_pickle=False) as data:
        n = int(data["rounds"])
        rounds = [{k: data[f"r{r}_{k}"] for k in ("errors", "prompts", "expanded", "refined", "confidence")
                   if f"r{r}_{k}" in data} for r in range(n)]
        return {"frame_id": str(data["frame_id"]), "image": data["image"], "stride": int(data["stride"]),
                "rounds": rounds}
