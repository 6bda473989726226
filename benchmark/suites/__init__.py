"""Suites as data: which methods run on which scenes, with which profile and seeds, feeding which table.

Built-in suites are the TOML files in this folder; a user's suite is a TOML or YAML file with the same
keys. Validation happens here, so a typo in a suite file fails before any job starts, with one line
naming the file and the key: every key has a type and a range (``seeds``: a count in
1..``MAX_SEEDS`` or distinct seeds in 0..``MAX_SEED``; names: at most 100 characters, no control
characters; ``profile_overrides``: the profile's own field types and ranges).
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from scrbench.errors import DataError, ScrbenchError
from scrbench.files import missing_reason, parse_toml, read_regular_text
from scrbench.methods.profiles import get_profile
from scrbench.names import MAX_NAME, check_label, check_name, has_control, shown

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

KNOWN_TABLES = ("cambridge", "indoor6", "error_mask", "ablation", "prompts")
_KEYS = {"name", "description", "tables", "profile", "seeds", "methods", "scenes", "slurm", "profile_overrides",
         "indoor_recall", "overrides_for_every_profile"}
#: Where a run records its suite's ``indoor_recall`` (``extra``): the tables read it from the runs, so
#: a store's tables need no suite file, and runs that differ in it never share a block (a row whose
#: runs disagree shows the paper's 5cm/5deg, which every run has).
INDOOR_RECALL_KEY = "indoor_recall"
#: SLURM keys and their (type, lowest value) (strings: no bound).
_SLURM_KEYS: dict[str, tuple[type, int | None]] = {
    "partition": (str, None), "gpus": (int, 0), "time_min": (int, 1), "cpus": (int, 1), "mem_gb": (int, 1),
    "account": (str, None), "qos": (str, None)}
#: A seed count above this is a typo, not a study (each seed is a full training per method and scene).
MAX_SEEDS = 1000
#: Seeds go to NumPy and torch generators, which take 32-bit seeds.
MAX_SEED = 2**31 - 1
#: A suite file is a few kilobytes; anything far larger is not one.
MAX_SUITE_BYTES = 1 << 20
_MAX_SPEC = 4096


@dataclass(frozen=True)
class Suite:
    name: str
    methods: tuple[str, ...]
    scenes: tuple[str, ...]
    profile: str = "cpu"
    seeds: tuple[int, ...] = (0,)
    tables: tuple[str, ...] = ()
    description: str = ""
    slurm: dict[str, Any] = field(default_factory=dict)
    profile_overrides: dict[str, Any] = field(default_factory=dict)
    source: str = ""
    #: The recall (a threshold name, ``50cm_5deg``) the tables show for this suite's indoor scenes
    #: standing in for Indoor6; "" is the paper's 5cm/5deg. A scene whose recall lies at 0 or 100 %
    #: at the suite's budget tells no method from another (docs/tables.md).
    indoor_recall: str = ""
    #: The fields of ``profile_overrides`` that hold for every profile (``overrides_for_every_profile``):
    #: ``--profile`` keeps these and drops the others, which were tuned for the suite's own profile.
    every_profile: tuple[str, ...] = ()


def suite_key(name: str) -> str:
    """The spelling-free key of a suite or table name: ``error-mask`` and ``error_mask`` are one name.
    Every command accepts both and shows the underscore form, the one tables and files use."""
    return str(name).strip().replace("-", "_")


def same_suite(a: str, b: str) -> bool:
    return suite_key(a) == suite_key(b)


def shown_suite_name(name: str) -> str:
    """The one spelling scrbench shows for a suite: a built-in suite's own name (``error_mask`` for a
    store's ``error-mask``), any other suite's name as given."""
    builtin = {suite_key(n): n for n in builtin_suites()}
    return builtin.get(suite_key(name), str(name))


def builtin_suites() -> dict[str, Path]:
    folder = resources.files(__name__)
    return {Path(p.name).stem: Path(str(p)) for p in folder.iterdir() if p.name.endswith(".toml")}


def _read(path: Path) -> dict[str, Any]:
    text = read_regular_text(path, MAX_SUITE_BYTES)  # a FIFO, a binary or a huge file: one line
    if path.suffix not in (".yaml", ".yml"):
        data = parse_toml(text, path, "malformed suite file")
    else:
        try:
            data = yaml.safe_load(text)
        except (yaml.YAMLError, ValueError, RecursionError) as exc:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise DataError(path, f"malformed suite file: {first}") from None
    if not isinstance(data, dict):
        raise DataError(path, "suite file must hold a mapping of keys (name, methods, scenes, ...)")
    return data


def _str_list(data: dict[str, Any], key: str, path: Path, required: bool = True) -> tuple[str, ...]:
    value = data.get(key)
    if value is None:
        if required:
            raise DataError(path, f"suite needs a non-empty list {key!r}")
        return ()
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise DataError(path, f"{key!r} must be a list of non-empty strings")
    if required and not value:
        raise DataError(path, f"suite needs a non-empty list {key!r}")
    return tuple(value)


def parse_seeds(value: object, where: str | Path | None) -> tuple[int, ...]:
    """A seed count (1..``MAX_SEEDS``: seeds 0..N-1) or a list of distinct seeds in 0..``MAX_SEED``."""
    if isinstance(value, int) and not isinstance(value, bool):
        if not 1 <= value <= MAX_SEEDS:
            raise DataError(where, f"'seeds' as a count must be in 1..{MAX_SEEDS}, got {value}")
        return tuple(range(value))
    if not isinstance(value, list) or not value or not all(
            isinstance(s, int) and not isinstance(s, bool) for s in value):
        raise DataError(where, "'seeds' must be a count or a non-empty list of integers")
    bad = [s for s in value if not 0 <= s <= MAX_SEED]
    if bad:
        raise DataError(where, f"'seeds' must lie in 0..{MAX_SEED}, got {bad[0]}")
    if len(set(value)) != len(value):
        dup = next(s for i, s in enumerate(value) if s in value[:i])
        raise DataError(where, f"'seeds' lists seed {dup} twice")
    if len(value) > MAX_SEEDS:
        raise DataError(where, f"'seeds' lists {len(value)} seeds; at most {MAX_SEEDS}")
    return tuple(value)


def _labels(kind: str, values: tuple[str, ...], path: Path, check=check_label) -> tuple[str, ...]:
    for value in values:
        try:
            check(kind, value)
        except ScrbenchError as exc:
            raise DataError(path, str(exc)) from None
    return values


def _scene_specs(values: tuple[str, ...], path: Path) -> tuple[str, ...]:
    for spec in values:
        if has_control(spec) or len(spec) > _MAX_SPEC:
            raise DataError(path, f"scene {shown(spec)} is not a usable path or name (control characters, or "
                                  f"longer than {_MAX_SPEC} characters)")
    return values


def _slurm(value: object, path: Path) -> dict[str, Any]:
    if not isinstance(value, dict) or set(value) - set(_SLURM_KEYS):
        raise DataError(path, f"'slurm' accepts only: {', '.join(sorted(_SLURM_KEYS))}")
    for key, item in value.items():
        kind, low = _SLURM_KEYS[key]
        # item is an instance of kind, a number wherever low is set
        ok = isinstance(item, kind) and not isinstance(item, bool) and (low is None or item >= low)  # type: ignore[operator]
        if kind is str:
            ok = ok and bool(item) and not has_control(item) and len(item) <= MAX_NAME
        if not ok:
            what = "a non-empty string" if kind is str else f"an integer >= {low}"
            raise DataError(path, f"'slurm.{key}' must be {what}, got {shown(item)}")
    return dict(value)


def _overrides(value: object, profile: str, path: Path) -> dict[str, Any]:
    """The profile overrides, checked against the suite's profile (types, ranges, unknown fields). A
    method family's fields may sit in a sub-table (``[profile_overrides.egfs]`` with ``tau = 0.2``),
    which is the dotted name ``egfs.tau``."""

    if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
        raise DataError(path, "'profile_overrides' must be a table of profile fields")
    flat: dict[str, Any] = {}
    for key, item in value.items():
        if isinstance(item, dict):
            if not all(isinstance(k, str) for k in item):
                raise DataError(path, f"'profile_overrides.{key}' must be a table of the family's fields")
            flat.update({f"{key}.{k}": v for k, v in item.items()})
        else:
            flat[key] = item
    value = flat
    if "name" in value:
        raise DataError(path, "'profile_overrides' cannot set 'name' (the suite's 'profile' names the profile)")
    try:
        get_profile(profile).replace(**value)
    except ScrbenchError as exc:
        raise DataError(path, str(exc)) from None
    return dict(value)


def parse_settings(items: Sequence[str], option: str) -> dict[str, Any]:
    """``FIELD=VALUE`` items of the command line as profile overrides: the value read as a TOML value
    (``5``, ``0.2``, ``true``, ``"text"``), else kept as text (``segments``). The fields themselves
    are checked where the suite's overrides are (``with_overrides``, then the profile)."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = str(item).partition("=")
        if not sep or not name.strip():
            raise ScrbenchError(f"{option} {item!r}: expected FIELD=VALUE (for example egfs.tau=0.2)")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except (tomllib.TOMLDecodeError, RecursionError):  # nested past the parser's depth: text, refused later
            value = text.strip()
        out[name.strip()] = value
    return out


def parse_suite(data: dict[str, Any], path: Path) -> Suite:
    """A suite from a suite file's mapping; every key is checked here (type, range, names fit to
    file results under), so a bad suite is one line naming the file before anything runs."""
    if not all(isinstance(k, str) for k in data):
        raise DataError(path, "suite keys must be strings")
    unknown = set(data) - _KEYS
    if unknown:
        raise DataError(path, f"unknown suite key(s): {', '.join(sorted(unknown))}")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise DataError(path, "'name' must be a non-empty string")
    _labels("suite", (name,), path)
    seeds = parse_seeds(data.get("seeds", [0]), path)
    tables = _str_list(data, "tables", path, required=False)
    bad = [t for t in tables if t not in KNOWN_TABLES]
    if bad:
        raise DataError(path, f"unknown table(s) {', '.join(bad)}; known: {', '.join(KNOWN_TABLES)}")
    profile = data.get("profile", "cpu")
    if not isinstance(profile, str):
        raise DataError(path, "'profile' must be a profile name")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise DataError(path, "'description' must be a string")
    methods = _labels("method", _str_list(data, "methods", path), path, check=check_name)
    scenes = _scene_specs(_str_list(data, "scenes", path), path)
    slurm = _slurm(data.get("slurm", {}), path)
    overrides = _overrides(data.get("profile_overrides", {}), profile, path)
    every_profile = _str_list(data, "overrides_for_every_profile", path, required=False)
    stray = [k for k in every_profile if k not in overrides]
    if stray:
        raise DataError(path, f"'overrides_for_every_profile' names {', '.join(stray)}, which "
                              "[profile_overrides] does not set")
    return Suite(name=name, methods=methods, scenes=scenes, profile=profile, seeds=seeds, tables=tables,
                 description=description, slurm=slurm, profile_overrides=overrides, source=str(path),
                 indoor_recall=_recall(data.get("indoor_recall", ""), path), every_profile=every_profile)


def dropped_overrides(base: Suite, suite: Suite) -> dict[str, Any]:
    """The fields of ``base``'s ``[profile_overrides]`` that ``suite`` (``base`` with the command line's
    changes) no longer applies: those tuned for ``base``'s profile, after ``--profile`` chose another."""
    return {k: v for k, v in base.profile_overrides.items() if k not in suite.profile_overrides}


def overrides_text(overrides: dict[str, Any]) -> str:
    """``epochs=40, repro_tau_max=100.0`` (sorted), or ``none``: how a line names overrides."""
    return ", ".join(f"{k}={v}" for k, v in sorted(overrides.items())) or "none"


def _recall(value: object, path: Path) -> str:
    """A registered threshold's name (docs/scoring.md), or "" for the paper's 5cm/5deg."""
    # lazy: the scoring package loads NumPy; suites are read by commands that never score
    from scrbench.benchmark.scoring.thresholds import THRESHOLDS

    if value == "":
        return ""
    if not isinstance(value, str) or value not in THRESHOLDS:
        raise DataError(path, f"'indoor_recall' must name a recall threshold ({', '.join(THRESHOLDS.names())}), "
                              f"got {shown(value)}")
    return value


def recorded_indoor_recall(extra: object) -> str | None:
    """The ``indoor_recall`` a run recorded (None: none, the paper's 5cm/5deg)."""
    value = extra.get(INDOOR_RECALL_KEY) if isinstance(extra, dict) else None
    return str(value) if value else None


def load_suite(name_or_path: str | Path) -> Suite:
    """A built-in suite by name, or a suite file (TOML or YAML) by path."""
    builtin = {suite_key(name): path for name, path in builtin_suites().items()}
    if suite_key(str(name_or_path)) in builtin:
        path = builtin[suite_key(str(name_or_path))]
    else:
        path = Path(name_or_path)
        if not path.suffix and not path.is_symlink():
            raise DataError(None, f"unknown suite {str(name_or_path)!r}; built-in: {', '.join(sorted(builtin))}")
        if not path.exists():
            raise DataError(path, missing_reason(path, "suite file not found"))
    return parse_suite(_read(path), path)


#: How a suite run with other scenes, methods or profile is named: ``demo+custom-1a2b3c``.
CUSTOM_MARK = "+custom-"


def with_overrides(suite: Suite, *, scenes: tuple[str, ...] = (), methods: tuple[str, ...] = (),
                   profile: str | None = None, seeds: tuple[int, ...] | None = None,
                   profile_overrides: dict[str, Any] | None = None, name: str | None = None) -> Suite:
    """``suite`` with the command line's changes. Other scenes, methods, profile or profile fields
    make another experiment, so it gets its own suite name (its runs and tables never mix with the
    suite it started from): ``name`` if given, else ``<suite>+custom-<hash of the changes>``, the same
    name for the same changes. Other seeds keep the name (they repeat the same experiment; the tables
    state each row's seed count)."""

    changes: dict[str, Any] = {}
    if scenes and tuple(scenes) != suite.scenes:
        changes["scenes"] = tuple(scenes)
    if methods and tuple(methods) != suite.methods:
        changes["methods"] = tuple(methods)
    kept = suite.profile_overrides
    if profile and profile != suite.profile:
        changes["profile"] = profile
        # the suite's overrides were tuned for its own profile: only those it says hold for every
        # profile go along (the demo's 40 epochs are twice quick's, not cpu's 100)
        kept = {k: v for k, v in suite.profile_overrides.items() if k in suite.every_profile}
    merged = {**kept, **(profile_overrides or {})}
    if merged != suite.profile_overrides:
        changes["profile_overrides"] = merged
    renamed = dict(changes)
    if seeds is not None:
        changes["seeds"] = tuple(seeds)
    if name:
        check_name("suite", name)  # a name typed on the command line: the rule plugins and `score` follow
        changes["name"] = name
    elif renamed:
        text = json.dumps({k: sorted(v) if isinstance(v, tuple) else v for k, v in sorted(renamed.items())},
                          sort_keys=True, default=str)
        changes["name"] = f"{suite.name}{CUSTOM_MARK}{hashlib.sha256(text.encode()).hexdigest()[:6]}"
    if "name" in changes and changes["name"] != suite.name:
        said = "; ".join(f"overrides {overrides_text(v)}" if isinstance(v, dict) else
                         f"{k}={','.join(v) if isinstance(v, tuple) else v}" for k, v in renamed.items())
        changes["description"] = f"{suite.name} with {said}" if said else suite.description
    return replace(suite, **changes) if changes else suite
