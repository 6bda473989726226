"""Hyperparameter profiles: ``paper`` (the published values, for a GPU), ``cpu`` (minutes per scene on
2 cores) and ``quick`` (the embedded demo's budget). A profile is data: methods read its fields and
never branch on its name (docs/profiles.md lists every field and value).

Every field declares its type, its allowed range and its *scope*: ``scr`` fields are read by every
SCR method, ``egfs`` fields only by the EGFS family, ``config`` fields are resolved into the method's
own configuration (the backbone: ``auto`` becomes the one that runs; the pose solver; EGFS's mask
expander), which is hashed instead. A
method's configuration hash covers the scopes it reads, so changing an EGFS-only field never
invalidates cached ACE results. Values are
checked when a profile is made (``Profile(...)``, ``replace``), so a suite's override with the
wrong type or an out-of-range value is one line naming the field before any job starts.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from scrbench.errors import ScrbenchError

SCOPES = ("scr", "egfs", "config")
#: Appended to a profile's name when a user overrides some of its fields.
CUSTOM_SUFFIX = "+custom"


def _field(default: Any, scope: str = "scr", *, low: float | None = None, high: float | None = None,
           choices: tuple[str, ...] | None = None, doc: str = "") -> Any:
    """A profile field with its scope, range (inclusive) or choices, and a one-line meaning."""
    return field(default=default, metadata={"scope": scope, "low": low, "high": high, "choices": choices,
                                            "doc": doc})


@dataclass(frozen=True)
class Profile:
    name: str = field(default="custom", metadata={"scope": "name", "doc": "profile name (not part of any hash)"})
    #: The fields a user set on top of the named profile (a suite's ``[profile_overrides]``, ``--backbone``,
    #: ``--expander``): recorded with every run so a row says what was not the profile's own choice.
    overrides: tuple[str, ...] = field(default=(), metadata={"scope": "name", "doc": "fields set by the user"})
    # backbone
    backbone: str = _field("ace", "config", doc="feature backbone: ace, xfeat, a plugin's, or auto (ace when "
                                      "SCRBENCH_ACE_ENCODER is set, else xfeat)")
    # images
    image_height: int = _field(480, low=16, high=4096, doc="mapping and query images are resized to this height (px)")
    # training buffer (ACE)
    buffer_size: int = _field(8_000_000, low=1, high=10**11, doc="features in the training buffer")
    samples_per_image: int = _field(1024, low=1, high=10**6, doc="features drawn per augmented view")
    aug_scale_min: float = _field(1 / 1.5, low=0.05, high=20.0, doc="smallest augmentation scale")
    aug_scale_max: float = _field(1.5, low=0.05, high=20.0, doc="largest augmentation scale")
    aug_rotation_deg: float = _field(15.0, low=0.0, high=180.0, doc="in-plane rotation range (+- deg)")
    aug_brightness: float = _field(0.1, low=0.0, high=1.0, doc="brightness jitter (relative)")
    aug_contrast: float = _field(0.1, low=0.0, high=1.0, doc="contrast jitter (relative)")
    fill_batch: int = _field(1, low=1, high=256, doc="views per backbone forward while filling (they share a scale)")
    # head
    head_width: int = _field(512, low=1, high=8192, doc="width of the head's 1x1 convolutions")
    head_blocks: int = _field(1, low=0, high=64, doc="residual blocks after the first")
    # trainer
    batch_size: int = _field(5120, low=1, high=10**7, doc="rows per optimisation step")
    epochs: int = _field(16, low=1, high=10**5, doc="passes over the buffer (ACE)")
    lr_max: float = _field(5e-3, low=0.0, high=10.0, doc="one-cycle peak learning rate")
    lr_start: float = _field(2e-4, low=0.0, high=10.0, doc="one-cycle initial learning rate")
    weight_decay: float = _field(0.01, low=0.0, high=10.0, doc="AdamW weight decay")
    repro_tau_max: float = _field(50.0, low=0.0, high=1e4, doc="the loss clamp falls from tau_max + 1 to 1 (px)")
    min_depth: float = _field(0.1, low=0.0, high=1e6, doc="predictions nearer than this (m) are invalid")
    max_depth: float = _field(1000.0, low=0.0, high=1e9, doc="predictions farther than this (m) are invalid")
    max_repro_error: float = _field(1000.0, low=0.0, high=1e9, doc="predictions off by more (px) are invalid")
    dummy_depth: float = _field(10.0, low=0.0, high=1e6, doc="depth (m) invalid predictions are pulled to")
    cpu_bf16: bool = _field(True, doc="bf16 autocast on CPUs with bf16 matrix units")
    # pose solver
    pose_solver: str = _field("dsac", "config", doc="pose solver backend: dsac (DSAC*'s RANSAC, as ACE), opencv "
                                         "or pycolmap")
    inlier_threshold_px: float = _field(10.0, low=1e-3, high=1e4, doc="RANSAC inlier threshold (px)")
    ransac_hypotheses: int = _field(64, low=1, high=10**6, doc="RANSAC hypotheses per query (dsac)")
    ransac_inlier_alpha: float = _field(100.0, low=0.0, high=1e6, doc="scale of the soft inlier score (dsac)")
    ransac_inlier_beta: float = _field(5.0, low=1e-6, high=1e6,
                                       doc="sharpness of the soft inlier sigmoid, times 1 / threshold (dsac)")
    ransac_max_error_px: float = _field(100.0, low=1e-3, high=1e6, doc="reprojection errors clamped here (dsac)")
    ransac_refine_steps: int = _field(100, low=0, high=10**6, doc="refinement steps of the winner at most (dsac)")
    ransac_max_tries: int = _field(1_000_000, low=1, high=10**9,
                                   doc="draws per hypothesis before it is given up (dsac)")
    # timing (``config`` scope: never hashed, results do not depend on it)
    cold_mapping_times: bool = _field(True, "config", doc="measure mapping times cold: jobs run without the "
                                      "suite's cache of per-image results (the paper's Mapping Time column)")
    # EGFS: the expander reads only the methods that expand masks (``config`` scope)
    mask_expander: str = _field("sam-onnx", "config", doc="EGFS's mask expander: sam-onnx (SCRBENCH_SAM_ENCODER / "
                                             "SCRBENCH_SAM_DECODER), segments, points, or a plugin's")
    # EGFS
    egfs_epochs: int = _field(20, "egfs", low=1, high=10**5, doc="EGFS epochs in all")
    egfs_round_epochs: int = _field(5, "egfs", low=1, high=10**5, doc="epochs per round (masks refresh after each)")
    egfs_alpha: float = _field(10.0, "egfs", low=0.0, high=1e6, doc="weight of the confidence terms of the loss")
    egfs_prompt_fraction: float = _field(0.10, "egfs", low=1e-6, high=1.0,
                                         doc="share of an image's cells that become point prompts")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.metadata["scope"] != "name":
                _check_field(f, getattr(self, f.name))
        if not isinstance(self.name, str) or not self.name:
            raise ScrbenchError(f"a profile's name must be a non-empty string, got {self.name!r}")
        object.__setattr__(self, "overrides", tuple(sorted(set(self.overrides))))
        if self.aug_scale_min > self.aug_scale_max:
            raise ScrbenchError(f"profile field aug_scale_min ({self.aug_scale_min}) exceeds aug_scale_max "
                                f"({self.aug_scale_max})")

    def replace(self, **changes: object) -> Profile:
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ScrbenchError(f"unknown profile field(s): {', '.join(sorted(unknown))}; known: "
                                f"{', '.join(f.name for f in dataclasses.fields(self) if f.name != 'name')}")
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]

    def override(self, **changes: object) -> Profile:
        """This profile with fields the *user* chose (a suite's ``[profile_overrides]``, a command-line
        option): the name becomes ``<name>+custom`` and the fields are remembered in ``overrides``, so
        a run records which of its backbone, expander and pose solver were not the profile's own."""
        if not changes:
            return self
        name = self.name if self.name.endswith(CUSTOM_SUFFIX) else f"{self.name}{CUSTOM_SUFFIX}"
        return self.replace(name=name, overrides=(*self.overrides, *changes), **changes)

    @property
    def base_name(self) -> str:
        """The named profile this one was made from (``paper`` for ``paper+custom``)."""
        return self.name.removesuffix(CUSTOM_SUFFIX)

    def overridden(self, field_name: str) -> bool:
        """Whether ``field_name`` was set by the user rather than by the profile."""
        return field_name in self.overrides

    def identity(self, scopes: tuple[str, ...] = ("scr", "egfs")) -> dict[str, Any]:
        """The values of the fields in ``scopes``: what a method reading those scopes depends on (the
        name is not among them: two profiles with equal values give equal results)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.metadata["scope"] in scopes}


def _check_field(f: dataclasses.Field, value: Any) -> None:
    kind = {"int": int, "float": float, "bool": bool, "str": str}[str(f.type)]
    where = f"profile field {f.name}"
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if kind is bool:
        ok = isinstance(value, bool)
    elif kind in (int, float):
        ok = isinstance(value, kind) and not isinstance(value, bool)
    else:
        ok = isinstance(value, str)
    if not ok:
        raise ScrbenchError(f"{where} must be {'an' if kind is int else 'a'} {kind.__name__}, got {value!r}")
    meta = f.metadata
    if kind in (int, float):
        if not math.isfinite(value):
            raise ScrbenchError(f"{where} must be finite, got {value!r}")
        low, high = meta.get("low"), meta.get("high")
        if (low is not None and value < low) or (high is not None and value > high):
            raise ScrbenchError(f"{where} must be in [{low:g}, {high:g}], got {value!r}")
    if meta.get("choices") and value not in meta["choices"]:
        raise ScrbenchError(f"{where} must be one of {', '.join(meta['choices'])}, got {value!r}")


def field_docs() -> list[tuple[str, str, str]]:
    """(name, scope, meaning) of every field, for the docs and ``--help``."""
    return [(f.name, f.metadata["scope"], f.metadata.get("doc", "")) for f in dataclasses.fields(Profile)
            if f.metadata["scope"] != "name"]


#: What the CPU profiles choose instead of the paper's GPU setting: the backbone that needs no
#: weights file when none is given, the weight-free expander (SAM's weights are not downloadable at
#: run time, and a CPU mask step must stay well under a second per image), four views per backbone
#: forward (sharing one scale: 1.6x faster per image on 2 cores), and the more accurate pose solver
#: on kitti_seq1 (docs/measurements.md gives each measurement with its command).
_CPU_CHOICES: dict[str, object] = {"backbone": "auto", "mask_expander": "segments", "fill_batch": 4,
                                   "pose_solver": "opencv", "cold_mapping_times": False}

PROFILES: dict[str, Profile] = {
    # The published setting (ACE's and EGFS's values, on a GPU). Nothing here falls back silently:
    # without SCRBENCH_ACE_ENCODER or the SAM files a run stops while planning unless the user
    # overrides the backbone or expander (docs/profiles.md).
    "paper": Profile(name="paper"),
    # Chosen by measurement: kitti_seq1 (38 mapping frames) maps in about 4 min on 2 idle cores. The
    # iteration count is what buys accuracy here (the head underfits below ~2k steps): 100 epochs
    # (5800 steps) gave a mean query error of 94 cm against 107 cm at 50 epochs; bf16 autocast makes a
    # 256-wide step ~2.5x cheaper than fp32 at the same accuracy.
    "cpu": Profile(
        name="cpu",
        image_height=368,                # KITTI's native height; 240 px gave 3.5 m instead of 1.1 m
        buffer_size=300_000,
        head_width=256,
        epochs=100,
        egfs_epochs=120,     # about the paper's EGFS:ACE epoch ratio (20:16), in its four rounds
        egfs_round_epochs=30,
        **_CPU_CHOICES,  # type: ignore[arg-type]
    ),
    # The embedded demo's budget: ~10-15 s of mapping per head on 2 cores for 60 frames of 320x240
    # (one view per frame, ~580 steps of a 128-wide head).
    "quick": Profile(
        name="quick",
        image_height=240,
        buffer_size=60_000,
        head_width=128,
        batch_size=2048,
        epochs=20,
        egfs_epochs=20,      # as many epochs as ACE's, in the paper's four rounds
        egfs_round_epochs=5,
        **_CPU_CHOICES,  # type: ignore[arg-type]
    ),
}


def get_profile(name: str | Profile) -> Profile:
    if isinstance(name, Profile):
        return name
    try:
        return PROFILES[name]
    except (KeyError, TypeError):
        raise ScrbenchError(f"unknown profile {name!r}; known: {', '.join(sorted(PROFILES))}") from None
