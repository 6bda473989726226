"""Hyperparameter profiles: ``paper`` (the published values, for a GPU), ``cpu`` (minutes per scene on
2 cores) and ``quick`` (the embedded demo's budget). A profile is data: methods read its fields and
never branch on its name (docs/profiles.md lists every field and value).

Two kinds of fields. The *common* profile (``Profile``'s own dataclass fields) holds what every SCR
method shares: image height, buffer and augmentation, head, the training schedule, the pose solver
and the backbone. A method *family* declares its own fields next to its code (``declare_fields``:
ACE's in methods/ace/config.py, EGFS's in methods/egfs/config.py, a plugin's in its module), each a
``ProfileField`` with its ``paper`` / ``cpu`` / ``quick`` values, range and meaning; a profile holds
the values of those that were set on it and gives the declared default for the others
(``profile.of("egfs").tau``). Every field is reachable by its *key* (the flat name it is hashed and
recorded under: ``egfs_prompt_fraction``, which is also how suites wrote it before families owned
their fields) or its dotted name (``egfs.tau``).

Every field declares its type, its allowed range and its *scope*: ``scr`` fields (and a family's
hashed fields) enter the configuration hash of the methods that read them, ``config`` fields are
resolved into the method's own configuration (the backbone: ``auto`` becomes the one that runs; the
pose solver; EGFS's mask expander), which is hashed instead. A method's configuration hash covers
the common ``scr`` fields and the families it reads, so changing an EGFS-only field never
invalidates cached ACE results. Values are checked when a profile is made (``Profile(...)``,
``replace``, ``override``), so a suite's override with the wrong type or an out-of-range value is
one line naming the field before any job starts.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import re
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any

from scrbench.errors import ScrbenchError
from scrbench.methods.catalog import ACE_MODULE, EGFS_MODULE, ENTRY_POINT_GROUP
from scrbench.registry import Registry, caller_origin

SCOPES = ("scr", "config")
#: The built-in profiles, each a column of every family's declared defaults.
PROFILE_NAMES = ("paper", "cpu", "quick")
#: Appended to a profile's name when a user overrides some of its fields.
CUSTOM_SUFFIX = "+custom"


_UNSET: Any = object()
_KINDS = {bool: "bool", int: "int", float: "float", str: "str"}
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def _field(default: Any, scope: str = "scr", *, low: float | None = None, high: float | None = None,
           choices: tuple[str, ...] | None = None, doc: str = "") -> Any:
    """A common profile field with its scope, range (inclusive) or choices, and a one-line meaning."""
    return field(default=default, metadata={"scope": scope, "low": low, "high": high, "choices": choices,
                                            "doc": doc})


@dataclass(frozen=True)
class ProfileField:
    """One configuration field a method family declares next to its code (``declare_fields``).

    ``paper`` is the value of the ``paper`` profile (and of a profile made from scratch), ``cpu`` and
    ``quick`` those of the CPU profiles (the paper's value when not given); the type is the paper
    value's (bool, int, float or str). ``low`` / ``high`` (inclusive) or ``choices`` bound what a
    user may set. ``key`` is the flat name the value is hashed and recorded under (default
    ``<family>.<name>``; the built-in families keep the names suites used before they owned their
    fields, e.g. ``egfs_prompt_fraction``). ``hashed=False`` for a field that is resolved into the
    method's own configuration (which is hashed instead: EGFS's mask expander and its files' hash).
    """

    name: str
    paper: Any
    cpu: Any = _UNSET
    quick: Any = _UNSET
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    doc: str = ""
    hashed: bool = True
    key: str = ""
    family: str = ""   # set by ``declare_fields``

    @property
    def kind(self) -> str:
        return _KINDS.get(type(self.paper), "")

    def default(self, profile: str) -> Any:
        """The declared value of the built-in profile ``profile``."""
        value = getattr(self, profile) if profile in PROFILE_NAMES else self.paper
        return self.paper if value is _UNSET else value

    @property
    def dotted(self) -> str:
        return f"{self.family}.{self.name}"


@dataclass(frozen=True)
class FieldFamily:
    """The fields one method family declared (registered under the family's name)."""

    name: str
    fields: tuple[ProfileField, ...]


#: Families and their fields: the built-in ones register when their method modules are imported; a
#: plugin's when its module is (the method registry loads the entry points).
FAMILIES: Registry[FieldFamily] = Registry("profile field family")


def declare_fields(family: str, *fields: ProfileField) -> tuple[ProfileField, ...]:
    """Declare ``family``'s own profile fields (call it at import of the family's module). A wrong
    default, a key taken by a common field or another family, or a family name that is taken is
    one line; declaring the same fields again is a no-op. Returns the fields with their family set."""

    declared = tuple(dataclasses.replace(f, family=family, key=f.key or f"{family}.{f.name}") for f in fields)
    for f in declared:
        where = f"profile field {f.dotted}"
        if not isinstance(f.name, str) or not _IDENTIFIER.match(f.name):
            raise ScrbenchError(f"{where}: a field name must be an identifier, got {f.name!r}")
        if not f.kind:
            raise ScrbenchError(f"{where}: the paper value must be a bool, int, float or str, got {f.paper!r}")
        for profile in PROFILE_NAMES:
            _check_value(where, f.kind, f.default(profile), f.low, f.high, f.choices)
        if f.key in COMMON_FIELDS:
            raise ScrbenchError(f"{where}: key {f.key!r} is a common profile field")
        for other_name, other in FAMILIES.items():
            if other_name != family and f.key in {o.key for o in other.fields}:
                raise ScrbenchError(f"{where}: key {f.key!r} is already family {other_name!r}'s")
    if len({f.key for f in declared}) < len(declared) or len({f.name for f in declared}) < len(declared):
        raise ScrbenchError(f"profile fields of {family!r}: a name or key is declared twice")
    FAMILIES.register(family, FieldFamily(family, declared), origin=caller_origin(1))
    return declared


def _families() -> list[FieldFamily]:
    """Every declared family, after importing the modules that declare them: the built-in families'
    and the method plugins' (by their entry points' module names, as the method registry imports
    them; a plugin whose import fails declares nothing here, and the registry reports it when used)."""


    global _imported
    if not _imported:
        _imported = True  # first: a family module that reads profiles while importing must not recurse
        for module in (ACE_MODULE, EGFS_MODULE):
            importlib.import_module(module)
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            try:
                importlib.import_module(ep.module)
            except KeyboardInterrupt:
                raise
            except BaseException:  # a plugin's sys.exit() too: the method registry reports it when used
                continue
    return [family for _, family in FAMILIES.items()]


_imported = False


def family_fields(family: str) -> tuple[ProfileField, ...]:
    """The fields ``family`` declared (an unknown family is one line naming the known ones)."""
    if family not in FAMILIES:
        _families()
    if family not in FAMILIES:
        raise ScrbenchError(f"no profile fields declared by method family {family!r}; known: "
                            f"{', '.join(FAMILIES.names()) or 'none'}")
    return FAMILIES.get(family).fields


def _lookup(name: str) -> ProfileField | None:
    """The family field ``name`` spells: its key (``egfs_prompt_fraction``) or dotted name (``egfs.tau``)."""
    for load in (False, True):
        families = _families() if load else [family for _, family in FAMILIES.items()]
        for family in families:
            for f in family.fields:
                if name in (f.key, f.dotted):
                    return f
    return None


class FamilyValues:
    """A family's field values on one profile, by field name (``profile.of("egfs").tau``)."""

    def __init__(self, family: str, values: dict[str, Any]):
        self._family = family
        self._values = values

    def __getattr__(self, name: str) -> Any:
        try:
            return self.__dict__["_values"][name]
        except KeyError:
            raise AttributeError(f"method family {self.__dict__.get('_family')!r} declares no profile field "
                                 f"{name!r}") from None

    def as_dict(self) -> dict[str, Any]:
        return dict(self._values)

    def __repr__(self) -> str:
        return f"FamilyValues({self._family!r}, {self._values!r})"


@dataclass(frozen=True)
class Profile:
    name: str = field(default="custom", metadata={"scope": "name", "doc": "profile name (not part of any hash)"})
    #: The fields a user set on top of the named profile (a suite's ``[profile_overrides]``, ``--backbone``,
    #: ``--expander``): recorded with every run so a row says what was not the profile's own choice.
    overrides: tuple[str, ...] = field(default=(), metadata={"scope": "name", "doc": "fields set by the user"})
    #: Which built-in profile's column of the families' declared defaults this profile reads
    #: (``paper`` for a profile made from scratch; ``replace`` and ``override`` keep it).
    defaults: str = field(default="paper", metadata={"scope": "name", "doc": "profile whose family defaults apply"})
    #: The family fields set on this profile, by key (sorted): the others take their declared default.
    family_values: tuple[tuple[str, Any], ...] = field(default=(), metadata={"scope": "name",
                                                                             "doc": "family fields set here"})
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

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.metadata["scope"] != "name":
                _check_field(f, getattr(self, f.name))
        if not isinstance(self.name, str) or not self.name:
            raise ScrbenchError(f"a profile's name must be a non-empty string, got {self.name!r}")
        if self.defaults not in PROFILE_NAMES:
            raise ScrbenchError(f"a profile's defaults must be one of {', '.join(PROFILE_NAMES)}, got "
                                f"{self.defaults!r}")
        object.__setattr__(self, "overrides", tuple(sorted(set(self.overrides))))
        object.__setattr__(self, "family_values", tuple(sorted(dict(self.family_values).items())))
        if self.aug_scale_min > self.aug_scale_max:
            raise ScrbenchError(f"profile field aug_scale_min ({self.aug_scale_min}) exceeds aug_scale_max "
                                f"({self.aug_scale_max})")

    def __getattr__(self, name: str) -> Any:
        """A family field by its key, as a flat attribute (``profile.egfs_epochs``): how code wrote it
        before the families owned their fields."""
        if name.startswith("_") or name in COMMON_FIELDS or "family_values" not in self.__dict__:
            raise AttributeError(name)
        f = _lookup(name)
        if f is None or name != f.key:
            raise AttributeError(f"profile has no field {name!r}")
        return self.value(f)

    def value(self, f: ProfileField) -> Any:
        """The value of family field ``f`` on this profile (set here, else its declared default)."""
        values = dict(self.family_values)
        return values[f.key] if f.key in values else f.default(self.defaults)

    def of(self, family: str) -> FamilyValues:
        """``family``'s fields on this profile, by field name: ``profile.of("egfs").epochs``."""
        return FamilyValues(family, {f.name: self.value(f) for f in family_fields(family)})

    def _split(self, changes: dict[str, object]) -> tuple[dict[str, object], dict[str, object]]:
        """``changes`` as (common fields, family fields by key), each family value checked."""
        common, family = {}, {}
        for name, value in changes.items():
            if name in COMMON_FIELDS or name in ("name", "overrides", "defaults", "family_values"):
                common[name] = value
                continue
            f = _lookup(name)
            if f is None:
                raise ScrbenchError(f"unknown profile field(s): {name}; known: {', '.join(field_keys())} (a "
                                    "family's fields also as <family>.<field>)")
            if f.key in family:
                raise ScrbenchError(f"profile field {f.key} is set twice (as {name} and another spelling)")
            _check_value(f"profile field {name}", f.kind, value, f.low, f.high, f.choices)
            family[f.key] = value
        return common, family

    def replace(self, **changes: object) -> Profile:
        """This profile with other values (common fields by name, a family's by key or dotted name)."""
        common, family = self._split(changes)
        if family:
            common["family_values"] = tuple({**dict(self.family_values), **family}.items())
        return dataclasses.replace(self, **common)  # type: ignore[arg-type]

    def override(self, **changes: object) -> Profile:
        """This profile with fields the *user* chose (a suite's ``[profile_overrides]``, a command-line
        option): the name becomes ``<name>+custom`` and the fields are remembered in ``overrides`` (a
        family's by key), so a run records which of its backbone, expander and pose solver were not
        the profile's own."""
        if not changes:
            return self
        name = self.name if self.name.endswith(CUSTOM_SUFFIX) else f"{self.name}{CUSTOM_SUFFIX}"
        common, family = self._split(changes)
        return self.replace(name=name, overrides=(*self.overrides, *common, *family), **common, **family)

    @property
    def base_name(self) -> str:
        """The named profile this one was made from (``paper`` for ``paper+custom``)."""
        return self.name.removesuffix(CUSTOM_SUFFIX)

    def overridden(self, field_name: str) -> bool:
        """Whether ``field_name`` (a common field, or a family field by key) was set by the user."""
        return field_name in self.overrides

    def identity(self, families: tuple[str, ...] = ()) -> dict[str, Any]:
        """The values of the common ``scr`` fields and of the hashed fields of ``families``, by key:
        what a method reading them depends on (the name is not among them: two profiles with equal
        values give equal results)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.metadata["scope"] == "scr"}
        for family in families:
            out.update({f.key: self.value(f) for f in family_fields(family) if f.hashed})
        return out


#: The common fields' names (every other name a profile reads is a family's).
COMMON_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Profile) if f.metadata["scope"] != "name")


def _check_value(where: str, kind: str, value: Any, low: float | None, high: float | None,
                 choices: tuple[str, ...] | None) -> None:
    typ = {"int": int, "float": float, "bool": bool, "str": str}[kind]
    if typ is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if typ is bool:
        ok = isinstance(value, bool)
    elif typ in (int, float):
        ok = isinstance(value, typ) and not isinstance(value, bool)
    else:
        ok = isinstance(value, str)
    if not ok:
        raise ScrbenchError(f"{where} must be {'an' if typ is int else 'a'} {typ.__name__}, got {value!r}")
    if typ in (int, float):
        if not math.isfinite(value):
            raise ScrbenchError(f"{where} must be finite, got {value!r}")
        if (low is not None and value < low) or (high is not None and value > high):
            bounds = f"[{-math.inf if low is None else low:g}, {math.inf if high is None else high:g}]"
            raise ScrbenchError(f"{where} must be in {bounds}, got {value!r}")
    if choices and value not in choices:
        raise ScrbenchError(f"{where} must be one of {', '.join(choices)}, got {value!r}")


def _check_field(f: dataclasses.Field, value: Any) -> None:
    meta = f.metadata
    _check_value(f"profile field {f.name}", str(f.type), value, meta.get("low"), meta.get("high"), meta.get("choices"))


def field_keys() -> list[str]:
    """Every name a profile is hashed and recorded by: the common fields, then each family's keys."""
    return [*COMMON_FIELDS, *(f.key for family in _families() for f in family.fields)]


def field_docs() -> list[tuple[str, str, str]]:
    """(name, scope, meaning) of every field, the families' by key, for the docs and ``--help``."""
    common = [(f.name, f.metadata["scope"], f.metadata.get("doc", "")) for f in dataclasses.fields(Profile)
              if f.metadata["scope"] != "name"]
    return common + [(f.key, family.name if f.hashed else "config", f.doc) for family in _families()
                     for f in family.fields]


#: What the CPU profiles choose instead of the paper's GPU setting: the backbone that needs no
#: weights file when none is given, four views per backbone forward (sharing one scale: 1.6x faster
#: per image on 2 cores), the more accurate pose solver on kitti_seq1 (docs/measurements.md gives each
#: measurement with its command), and mapping times with the suite's cache (many EGFS variants share
#: its per-image results; ``paper`` measures them cold). (The weight-free mask expander is EGFS's own
#: field, methods/egfs/config.py.)
_CPU_CHOICES: dict[str, object] = {"backbone": "auto", "fill_batch": 4, "pose_solver": "opencv",
                                   "cold_mapping_times": False}

PROFILES: dict[str, Profile] = {
    # The published setting (ACE's and EGFS's values, on a GPU). Nothing here falls back silently:
    # without SCRBENCH_ACE_ENCODER or the SAM files a run stops while planning unless the user
    # overrides the backbone or expander (docs/profiles.md).
    "paper": Profile(name="paper"),
    # Chosen by measurement: kitti_seq1 (38 mapping frames) maps in about 4 min on 2 idle cores. The
    # iteration count is what buys accuracy here (ACE's epochs, methods/ace/config.py); bf16 autocast
    # makes a 256-wide step ~2.5x cheaper than fp32 at the same accuracy.
    "cpu": Profile(
        name="cpu",
        defaults="cpu",
        image_height=368,                # KITTI's native height; 240 px gave 3.5 m instead of 1.1 m
        buffer_size=300_000,
        head_width=256,
        **_CPU_CHOICES,  # type: ignore[arg-type]
    ),
    # The embedded demo's budget: ~10-15 s of mapping per head on 2 cores for 60 frames of 320x240
    # (one view per frame, ~580 steps of a 128-wide head).
    "quick": Profile(
        name="quick",
        defaults="quick",
        image_height=240,
        buffer_size=60_000,
        head_width=128,
        batch_size=2048,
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
