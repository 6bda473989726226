"""What every SCR method here shares: one configuration core, one way to make it, one localization
path and one ensemble wrapping. ACE is this base with one buffer fill and one training run; EGFS adds
only what is its own (the confidence head, masks and rounds).

Localization of a query: the frame at the profile's height through the backbone and the head,
``select_cells`` (all cells for ACE; EGFS keeps the confident half), then the pose solver with a
seed derived from the model's seed and the frame id, so a query's estimate does not depend on which
other queries ran, in which order, or in which process.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, TypeVar, cast

import numpy as np
import torch

from scrbench.datasets.scene import Frame, Scene
from scrbench.defaults import ACE_ENCODER_ENV
from scrbench.errors import DataError, ScrbenchError
from scrbench.fingerprints import file_digest
from scrbench.jsonsafe import jsonable
from scrbench.methods.base import CoordinateMap, Estimate, Method, Model
from scrbench.methods.common.backbones import Backbone, create_backbone, resolve_backbone_name
from scrbench.methods.common.cache import ResultCache
from scrbench.methods.common.convergence import clamp_figures, mapping_residuals
from scrbench.methods.common.ensemble import EnsembleMethod
from scrbench.methods.common.heads import ACE_HEAD_FORMAT, RegressionHead, load_head_file, save_head
from scrbench.methods.common.images import load_frame_image
from scrbench.methods.common.inference import CoordinateHead, coordinate_map, predict_image
from scrbench.methods.common.pixels import pixel_scale, scaled_px
from scrbench.methods.common.pose_solver import DEFAULT_BACKEND, PoseSolver
from scrbench.methods.device import resolve_device
from scrbench.methods.profiles import Profile, get_profile
from scrbench.methods.regime import RegimeFigures, TrainingBudget, regime_frames, residual_figures
from scrbench.seeds import derive_seed

HEAD_FILE = "head.pt"


@dataclass(frozen=True)
class ScrConfig:
    """Everything that changes an SCR model or its estimates, shared by every family.

    ``identity()`` is what the configuration hash covers: the common profile's hashed fields, those
    of the method families the configuration reads (``PROFILE_FAMILIES``, by key) and the fields
    here, less ``UNHASHED`` ones (a weights file's path: its content fingerprint is hashed instead).
    """

    profile: Profile
    backbone: str = "xfeat"                  # resolved: "ace" or "xfeat" (never "auto")
    encoder_weights: str | None = None       # path of ace_encoder_pretrained.pt (ace backbone)
    encoder_fingerprint: str = ""            # content hash of those weights
    pose_backend: str = DEFAULT_BACKEND      # resolved from the profile's ``pose_solver``

    PROFILE_FAMILIES: ClassVar[tuple[str, ...]] = ()
    UNHASHED: ClassVar[tuple[str, ...]] = ("encoder_weights",)

    def identity(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if f.name in self.UNHASHED:
                continue
            value = getattr(self, f.name)
            out[f.name] = value.identity(self.PROFILE_FAMILIES) if f.name == "profile" else jsonable(value)
        scale = pixel_scale(self.profile)
        if scale != 1.0:  # the thresholds in use are the profile's times this (paper: 1, hashes as before)
            out["pixel_scale"] = scale
        return out


C = TypeVar("C", bound=ScrConfig)


def make_config(cls: type[C], profile: str | Profile = "cpu", backbone: str | None = None,
                encoder_weights: str | Path | None = None, pose_backend: str | None = None, **fields: Any) -> C:
    """A ``cls`` configuration with the backbone (``backbone`` or the profile's), the encoder
    environment variable and the pose solver (``pose_backend`` or the profile's ``pose_solver``)
    resolved now, so the configuration (and its hash) says which backbone, which weights and which
    solver the results come from. A missing weights file is not an error here (listing methods must
    work without it), nor an unknown pose solver: ``ScrMethod.check`` says so while a run plans."""
    profile = get_profile(profile)
    weights = encoder_weights or os.environ.get(ACE_ENCODER_ENV) or None
    name = resolve_backbone_name(backbone or profile.backbone, weights)
    ace = bool(weights) and name == "ace"
    fingerprint = file_digest(weights)[:16] if ace and weights and Path(weights).is_file() else ""
    return cls(profile=profile, backbone=name, encoder_weights=str(weights) if ace else None,
               encoder_fingerprint=fingerprint, pose_backend=pose_backend or profile.pose_solver, **fields)


def solver_options(backend: str, profile: Profile) -> dict[str, Any]:
    """The profile's RANSAC fields as the options of ``backend`` (DSAC*'s parameters are ACE's test
    defaults in ``paper``; the OpenCV and pycolmap backends have their own, tuned options)."""
    if backend != "dsac":
        return {}
    return {"hypotheses": profile.ransac_hypotheses, "inlier_alpha": profile.ransac_inlier_alpha,
            "beta_factor": profile.ransac_inlier_beta, "max_reprojection_px": scaled_px(profile, "ransac_max_error_px"),
            "max_refinement_steps": profile.ransac_refine_steps, "max_tries": profile.ransac_max_tries}


def scene_mean(frames: Sequence[Frame]) -> torch.Tensor:
    """The head's offset: the mean of the mapping camera centres (ACE's choice)."""
    return torch.tensor(np.mean([f.center for f in frames], axis=0), dtype=torch.float32)


class ScrMethod(Method):
    """Base of the ACE and EGFS families: a lazily built backbone (building it loads weights, so a
    method that only lists its configuration never pays for it), the head's life cycle, and
    localization."""

    config: ScrConfig
    head_class: ClassVar[type[torch.nn.Module]] = RegressionHead
    head_format: ClassVar[str] = ACE_HEAD_FORMAT
    head_name: ClassVar[str] = "scrbench head"

    def __init__(self, name: str, config: ScrConfig, device: str | None = None):
        super().__init__(name, config, device)
        self._backbone: Backbone | None = None
        self.results_cache: ResultCache | None = None

    def use_cache(self, cache: ResultCache | None) -> None:
        self.results_cache = cache

    def identity(self) -> dict[str, Any]:
        return {"family": self.family, "config": self.config.identity()}

    @property
    def profile(self) -> Profile:
        return self.config.profile

    @property
    def device(self) -> torch.device:
        return resolve_device(self.device_name)

    def check(self) -> None:
        """While a run plans: the ``ace`` backbone without its weights, the family's own files
        (``check_parts``) and an unknown pose solver are one line each, naming the variable to set (no
        silent fallback to another backbone: ``auto`` is the only name that picks one)."""
        if self.config.backbone == "ace" and not self.config.encoder_weights:
            raise ScrbenchError(f"backbone 'ace' (profile {self.profile.name}) needs the ACE encoder weights "
                                f"ace_encoder_pretrained.pt: set {ACE_ENCODER_ENV}, or override the backbone "
                                "(--backbone xfeat, or backbone = \"xfeat\" under [profile_overrides])")
        if self.config.encoder_weights and not Path(self.config.encoder_weights).is_file():
            raise DataError(self.config.encoder_weights, f"ACE encoder weights not found ({ACE_ENCODER_ENV})")
        self.check_parts()
        self.pose_solver()

    def check_parts(self) -> None:
        """A family's own files, checked between the backbone and the pose solver (EGFS: its expander)."""
        return None

    def provenance(self) -> dict[str, Any]:
        """Which backbone and pose solver ran, under which profile, and which of them the user chose
        against the profile (``Method.provenance``); SCR methods without masks expand nothing
        (``expander`` None)."""
        profile = self.profile
        overridden = [field for field, chosen in (
            ("backbone", profile.overridden("backbone")),
            ("pose_solver", profile.overridden("pose_solver") or self.config.pose_backend != profile.pose_solver),
        ) if chosen]
        return {"profile": profile.base_name, "backbone": self.config.backbone, "expander": None,
                "pose_solver": self.config.pose_backend, "overridden": overridden,
                "profile_overrides": list(profile.overrides), "pixel_scale": pixel_scale(profile)}

    def backbone(self) -> Backbone:
        if self._backbone is None:
            self._backbone = create_backbone(self.config.backbone, self.config.encoder_weights, self.device)
        return self._backbone

    # -- the head ----------------------------------------------------------------------------------
    def new_head(self, frames: Sequence[Frame], seed: int = 0) -> torch.nn.Module:
        """A freshly initialised head (its initial weights drawn from ``seed``) offset by the frames'
        mean camera centre."""
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(derive_seed(seed, "head-init"))
            head = self.head_class(self.backbone().feature_dim, self.profile.head_width, self.profile.head_blocks,
                                   scene_mean(frames))
        return head.to(self.device)

    def save_head(self, head: torch.nn.Module, workdir: Path) -> Path:
        return save_head(head, Path(workdir) / HEAD_FILE, self.head_format)

    def load_model_head(self, model: Model) -> torch.nn.Module:
        return load_head_file(model.files[0], self.head_class, self.device, fmt=self.head_format,
                              what=self.head_name)

    # -- localization ------------------------------------------------------------------------------
    def pose_solver(self) -> PoseSolver:
        backend = self.config.pose_backend
        return PoseSolver(backend, scaled_px(self.profile, "inlier_threshold_px"),
                          **solver_options(backend, self.profile))

    @property
    def uses_trunk(self) -> bool:
        """Whether ``select_cells`` needs the head's trunk output (EGFS's confidence branch reads it)."""
        return False

    def select_cells(self, head: torch.nn.Module, coords: np.ndarray, pixels: np.ndarray,
                     trunk: torch.Tensor | None) -> tuple[np.ndarray, np.ndarray]:
        """The correspondences (N, 3) world points and (N, 2) pixels given to the pose solver."""
        return coords.reshape(-1, 3), pixels.reshape(-1, 2)

    def localize(self, model: Model, frames: Sequence[Frame]) -> list[Estimate]:
        head = self.load_model_head(model)
        solver = self.pose_solver()
        return [self.localize_frame(head, solver, frame, derive_seed(model.seed, "localize", frame.id))
                for frame in frames]

    def localize_frame(self, head: torch.nn.Module, solver: PoseSolver, frame: Frame, seed: int = 0) -> Estimate:
        start = time.perf_counter()
        image, K = load_frame_image(frame, self.profile.image_height)
        coords, pixels, trunk = predict_image(self.backbone(), cast(CoordinateHead, head), image, self.device,
                                              with_trunk=self.uses_trunk)
        coords, pixels = self.select_cells(head, coords, pixels, trunk)
        result = solver.solve(pixels, coords, K, seed=seed)
        return Estimate(frame.id, result.cam_to_world, result.inliers, time.perf_counter() - start)

    # -- regime and budget -------------------------------------------------------------------------
    def mapping_regime(self, model: Model, scene: Scene) -> RegimeFigures:
        """The clamp shares the trainer took (``model.meta["clamp_probes"]``) and the residuals of a
        few evenly spaced, un-augmented mapping images under their poses, over every cell (before
        EGFS's confidence selection: the same figure for every method), predicted by the saved head.
        No cache: the figures must not count as cache hits of the run (docs/performance.md)."""
        head = cast(CoordinateHead, self.load_model_head(model))
        backbone = self.backbone()
        l1s, l2s = [], []
        chosen = regime_frames(len(scene.mapping))
        for i in chosen:
            frame = scene.mapping[i]
            image, K = load_frame_image(frame, self.profile.image_height)
            coords, pixels, _ = predict_image(backbone, head, image, self.device)
            l1, l2 = mapping_residuals(coords, pixels, frame.world_to_cam, K, self.profile)
            l1s.append(l1)
            l2s.append(l2)
        threshold = scaled_px(self.profile, "inlier_threshold_px")
        figures: dict[str, Any] = {**clamp_figures(model.meta.get("clamp_probes")),
                                   "inlier_threshold_px": threshold, "mapping_images": len(chosen)}
        if chosen:
            figures.update(residual_figures(np.concatenate(l1s), np.concatenate(l2s), threshold, backbone.stride))
        return RegimeFigures(**figures)

    def training_budget(self, model: Model) -> TrainingBudget | None:
        """The budget ``map`` recorded in the model's meta (``convergence.training_budget``)."""
        budget = model.meta.get("budget")
        return TrainingBudget(**budget) if isinstance(budget, dict) else None

    def predict_coordinates(self, model: Model, frame: Frame) -> CoordinateMap:
        """Every cell's prediction (before any cell selection), for the semantic error analysis."""
        head = cast(CoordinateHead, self.load_model_head(model))
        return coordinate_map(self.backbone(), head, frame, self.profile.image_height, self.device)


M = TypeVar("M", bound=ScrMethod)


def build(method_cls: Callable[..., M], name: str, config: ScrConfig, device: str | None = None,
          n_heads: int = 1) -> Method:
    """One ``method_cls`` head, or an ensemble of ``n_heads`` of them over camera clusters (the one
    ensemble wrapping of every SCR family); ensemble members share one backbone."""
    if n_heads == 1:
        return method_cls(name, config, device)
    return EnsembleMethod(name, method_cls(f"{name}/member", config, device), n_heads)


def create_scr_method(method_cls: Callable[..., M], config_cls: type[C], name: str, profile: str | Profile = "cpu",
                      device: str | None = None, n_heads: int = 1, **fields: Any) -> Method:
    """A method of the shared SCR core: ``config_cls`` made from ``profile`` (``make_config``), then one
    ``method_cls`` head or an ensemble of ``n_heads`` (``build``). What a plugin's factory calls."""
    return build(method_cls, name, make_config(config_cls, profile, **fields), device, n_heads)
