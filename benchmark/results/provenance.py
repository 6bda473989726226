"""What made a stored run: its backbone, mask expander, pose solver, profile and device.

Why it is its own module: the tables, the report and the listings all say which of these produced a
number, and a number made another way than the paper's (another backbone, another expander, another
RANSAC) must never pass for one of the paper's. Runs made by the paper path store it explicitly as
``config["provenance"]`` (keys ``backbone``, ``expander``, ``pose_solver``, ``profile`` and
``overridden``, the fields set against the profile's choice); for runs stored before, it is read from
the run's ``backbone``, ``profile`` and ``device`` columns and its recorded configuration.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from scrbench.methods.profiles import CUSTOM_SUFFIX

#: The fields every measured table row states, in this order.
PROVENANCE_FIELDS = ("backbone", "expander", "pose_solver", "profile", "device")
#: How the paper made its numbers (the device is not compared: the paper's GPU is not a setting).
PAPER_PROVENANCE = {"backbone": "ace", "expander": "sam-onnx", "pose_solver": "dsac", "profile": "paper"}
#: Shown where a field does not apply (ACE has no mask expander) or was not recorded.
NONE = "-"
#: Where a run's configuration may name its mask expander and pose solver (first hit wins; nested
#: under ``config`` for the methods of this repository).
EXPANDER_KEYS = ("expander", "mask_expander")
POSE_SOLVER_KEYS = ("pose_solver", "solver", "pose_backend")


def config_value(config: Any, keys: Sequence[str]) -> str:
    """The first of ``keys`` found in a run's configuration (top level first, then nested dicts),
    as text; "-" when none is recorded."""
    found = find_in_config(config, keys)
    if found is None:
        return NONE
    if isinstance(found, dict):
        found = found.get("name") or found.get("kind") or ", ".join(f"{k}={v}" for k, v in found.items())
    return str(found)


def find_in_config(config: Any, keys: Sequence[str]) -> Any:
    """The first of ``keys`` in a recorded configuration, top level first, then nested dicts (raw)."""
    if not isinstance(config, dict):
        return None
    frontier = [config]
    while frontier:
        nxt = []
        for d in frontier:
            for key in keys:
                if key in d and d[key] not in (None, ""):
                    return d[key]
            nxt += [v for v in d.values() if isinstance(v, dict)]
        frontier = nxt
    return None


def _uses_expander(config: dict) -> bool:
    """An expander matters only where masks are grown from prompts (not ACE, not the mask-free
    ablations, not the quantile baselines, whose mask is a threshold)."""
    masks = find_in_config(config, ("masks",))
    source = find_in_config(config, ("mask_source",))
    return masks is not False and source in (None, "expander")


def _text(value: Any) -> str:
    if value is None or (isinstance(value, float) and value != value):
        return NONE
    text = str(value).strip()
    return text or NONE


def run_provenance(run: Mapping[str, Any]) -> dict[str, Any]:
    """The run's ``PROVENANCE_FIELDS`` as text (``NONE`` where not applicable or not recorded), plus
    ``overridden``: the fields set explicitly against the profile's choice (empty when unknown)."""
    config = run.get("config") if isinstance(run.get("config"), dict) else {}
    stored = find_in_config(config, ("provenance",))  # top level, or nested with an ensemble's member
    stored = stored if isinstance(stored, dict) else {}
    if run.get("family") == "external":
        return {**dict.fromkeys(PROVENANCE_FIELDS, NONE), "profile": "imported", "device": NONE,
                "overridden": ()}
    out = {
        "backbone": _text(stored.get("backbone") or run.get("backbone")),
        "expander": _text(stored["expander"]) if "expander" in stored else
        (config_value(config, EXPANDER_KEYS) if _uses_expander(config) else NONE),
        "pose_solver": _text(stored.get("pose_solver") or config_value(config, POSE_SOLVER_KEYS)),
        "profile": _text(stored.get("profile") or run.get("profile")),
        "device": _text(run.get("device")),
    }
    overridden = stored.get("overridden") or ()
    if isinstance(overridden, dict):
        overridden = [k for k, v in overridden.items() if v]
    out["overridden"] = tuple(str(k) for k in overridden)
    out["profile"] = custom_profile_text(out["profile"], stored.get("profile_overrides") or ())
    return out


def custom_profile_text(profile: str, overrides: Iterable[str]) -> str:
    """``paper+custom (epochs; fill_batch)``: a profile with fields the user set on top of it names
    them, so a row made so is never taken for the profile's own and its footnote says what changed
    (the fields are joined by "; " because a merged row joins its values by ", ")."""
    fields = sorted({str(f) for f in overrides})
    if profile == NONE or not fields:
        return profile
    base = profile.removesuffix(CUSTOM_SUFFIX)
    return f"{base}{CUSTOM_SUFFIX} ({'; '.join(fields)})"


def merge(provenances: Iterable[Mapping[str, Any]]) -> dict[str, str]:
    """Several runs' provenance as one (a table row averages seeds and scenes): each field the
    distinct values, sorted, joined by ", "."""
    items = list(provenances)
    merged: dict[str, str] = {}
    for field in PROVENANCE_FIELDS:
        values = sorted({str(p.get(field, NONE)) for p in items} - {NONE})
        merged[field] = ", ".join(values) if values else NONE
    return merged


def paper_differences(provenance: Mapping[str, Any]) -> dict[str, str]:
    """The fields whose value is not the paper's (``PAPER_PROVENANCE``); a field that does not apply
    (``NONE``) is no difference."""
    return {field: str(provenance.get(field, NONE)) for field, paper in PAPER_PROVENANCE.items()
            if str(provenance.get(field, NONE)) not in (NONE, paper)}


def describe(provenance: Mapping[str, Any], fields: Sequence[str] = PROVENANCE_FIELDS) -> str:
    """``backbone xfeat, expander segments, pose solver opencv, profile quick, device cpu``."""
    return ", ".join(f"{field.replace('_', ' ')} {provenance[field]}" for field in fields
                     if str(provenance.get(field, NONE)) != NONE)


def _recorded_profile(config: Any) -> dict[str, Any] | None:
    """The profile values a run recorded (the first dict under a ``profile`` key, outermost first)."""
    frontier = [config] if isinstance(config, dict) else []
    while frontier:
        for d in frontier:
            if isinstance(d.get("profile"), dict):
                return d["profile"]
        frontier = [v for d in frontier for v in d.values() if isinstance(v, dict)]
    return None


def profile_changes(run: Mapping[str, Any]) -> dict[str, Any]:
    """The fields whose recorded value differs from the run's named profile (``epochs``: 40 where
    ``quick`` has 20), for a suite's ``[profile_overrides]``, a command-line choice or a plugin's own
    setting alike; empty where nothing differs or the run recorded no profile values. The report
    states them on every row, so two rows under one profile name never pass for one setting."""
    from scrbench.errors import ScrbenchError
    from scrbench.methods.profiles import CUSTOM_SUFFIX, get_profile

    recorded = _recorded_profile(run.get("config"))
    name = str(run.get("profile") or "").removesuffix(CUSTOM_SUFFIX)
    if recorded is None or not name:
        return {}
    try:
        base = get_profile(name)
    except ScrbenchError:  # a profile this installation does not know: nothing to compare with
        return {}

    def same(a: Any, b: Any) -> bool:
        return list(a) == list(b) if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) else a == b

    return {k: v for k, v in recorded.items() if hasattr(base, k) and not same(getattr(base, k), v)}


def describe_changes(changes: Mapping[str, Any]) -> str:
    """``epochs 40, head_width 256`` (empty when nothing differs)."""
    return ", ".join(f"{k} {v}" for k, v in sorted(changes.items()))


def cache_hits(extra: Any) -> int:
    """How many per-image results the suite's cache served a run (``extra["cache"]["hits"]``, what
    the runner records): a run served any has a mapping time the cache shortened (docs/performance.md)."""
    cache = extra.get("cache") if isinstance(extra, dict) else None
    hits = cache.get("hits") if isinstance(cache, dict) else None
    return int(hits) if isinstance(hits, (int, float)) and hits == hits else 0
