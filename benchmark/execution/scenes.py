"""Scene specifications, the one vocabulary every command takes for a scene:

- ``synthetic:KIND[:SEED][:FIELD=VALUE,...]``: a generated scene (made on first use into the output
  folder's ``scenes/``, reused afterwards), optionally with some ``SyntheticConfig`` fields changed,
  e.g. ``synthetic:outdoor:0:n_mapping=30,n_query=24`` (a smaller, faster scene; its cache folder is
  named after the changes, so it never replaces the default one);
- ``kitti:seq1``: the small real-image sequence at ``$SCRBENCH_KITTI`` (``scrbench.defaults.kitti_path``);
- a path to a scene folder (ACE layout);
- a path relative to the data root (``--data-root`` / ``SCRBENCH_DATA``, default ``data/``), e.g.
  ``cambridge/KingsCollege``;
- for commands that read the store (``runs``, ``semantic``, ...), also the name the store shows
  (``synthetic_indoor``, ``KingsCollege``): ``stored_scene_names`` maps any spec to it.

``scene_available`` says whether a spec can be resolved without generating anything, so a suite can
list a scene that is only sometimes present (the gate's ``kitti:seq1``) and run without it.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from scrbench.datasets.ace_layout import read_scene_metadata
from scrbench.defaults import KITTI_ENV, data_root, kitti_path
from scrbench.errors import DataError, ScrbenchError

#: The real sequences a ``kitti:`` spec may name (the one the tests and benchmarks use).
KITTI_SEQUENCES = ("seq1",)


def parse_synthetic(spec: str) -> tuple[str, int, str] | None:
    """(kind, seed, options) of a ``synthetic:KIND[:SEED][:FIELD=VALUE,...]`` spec (options "" when
    none); None for any other spec."""
    if not spec.startswith("synthetic:"):
        return None
    parts = spec.split(":", 3)
    if len(parts) not in (2, 3, 4) or not parts[1]:
        raise DataError(None, f"bad synthetic scene spec {spec!r}; use synthetic:KIND, synthetic:KIND:SEED or "
                              "synthetic:KIND:SEED:FIELD=VALUE,...")
    try:
        seed = int(parts[2]) if len(parts) >= 3 else 0
    except ValueError:
        raise DataError(None, f"bad seed in scene spec {spec!r}") from None
    return parts[1], seed, parts[3] if len(parts) == 4 else ""


def _synthetic_config(spec: str, options: str):
    """The ``SyntheticConfig`` of a spec's ``FIELD=VALUE,...`` part (numbers only: counts, sizes)."""
    # lazy: loads cv2 ~0.4 s (cold); not every user of this module needs it
    from scrbench.datasets.synthetic import SyntheticConfig

    fields = {f.name: f for f in dataclasses.fields(SyntheticConfig)}
    changes: dict[str, Any] = {}  # numbers by field name, checked by SyntheticConfig
    for item in options.split(","):
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or name not in fields:
            known = ", ".join(n for n, f in fields.items() if str(f.type) in ("int", "float"))
            raise DataError(None, f"bad option {item!r} in scene spec {spec!r}; use FIELD=VALUE with one of: {known}")
        kind = str(fields[name].type)
        if kind not in ("int", "float"):
            raise DataError(None, f"scene spec {spec!r}: {name} cannot be set in a spec (numbers only)")
        try:
            changes[name] = int(text) if kind == "int" else float(text)
        except ValueError:
            raise DataError(None, f"bad value {text!r} for {name} in scene spec {spec!r} (a number)") from None
    try:
        return SyntheticConfig(**changes), changes
    except ScrbenchError as exc:
        raise DataError(None, f"scene spec {spec!r}: {exc}") from None


def _synthetic(spec: str, cache_dir: Path) -> Path:
    parsed = parse_synthetic(spec)
    if parsed is None:
        raise ScrbenchError(f"not a synthetic scene spec: {spec!r}")
    kind, seed, options = parsed
    # lazy: loads cv2 ~0.4 s (cold); not every user of this module needs it
    from scrbench.datasets.synthetic import generate_scene

    config, folder = None, f"synthetic-{kind}-seed{seed}"
    if options:
        config, changes = _synthetic_config(spec, options)
        folder += f"-{hashlib.sha256(repr(sorted(changes.items())).encode()).hexdigest()[:8]}"
    return Path(generate_scene(kind, Path(cache_dir) / folder, seed=seed, config=config))


def _kitti(spec: str) -> Path:
    sequence = spec.partition(":")[2]
    if sequence not in KITTI_SEQUENCES:
        raise DataError(None, f"bad scene spec {spec!r}; known: {', '.join('kitti:' + s for s in KITTI_SEQUENCES)}")
    path = kitti_path()
    if path is None:
        raise DataError(None, f"scene {spec!r}: set {KITTI_ENV} to the folder of the sequence")
    if not (path / "train").is_dir():
        raise DataError(path, f"scene {spec!r} not found ({KITTI_ENV} names no ACE-layout scene)")
    return path


def scene_available(spec: str, root: str | Path | None = None) -> bool:
    """True when ``spec`` names a scene that exists (synthetic scenes always do: they are generated)."""
    if spec.startswith("synthetic:"):
        return True
    if spec.startswith("kitti:"):
        path = kitti_path()
        return path is not None and (path / "train").is_dir()
    return Path(spec).expanduser().is_dir() or (data_root(root) / spec).is_dir()


def resolve_scene(spec: str | Path, root: str | Path | None, cache_dir: Path) -> Path:
    """The folder of the scene that ``spec`` names, generating synthetic scenes into ``cache_dir``."""
    spec = str(spec)
    if parse_synthetic(spec) is not None:
        return _synthetic(spec, cache_dir)
    if spec.startswith("kitti:"):
        return _kitti(spec)
    path = Path(spec).expanduser()
    if path.is_dir():
        return path
    candidate = data_root(root) / spec
    if candidate.is_dir():
        return candidate
    raise DataError(candidate, f"scene {spec!r} not found (give a path, synthetic:KIND, kitti:seq1, or a scene "
                               "prepared under the data root with `scrbench prepare`; see the README)")


def stored_scene_name(spec: str, root: str | Path | None = None) -> str:
    """The name runs of ``spec`` are stored under, found without generating or reading images:
    ``synthetic:indoor`` -> ``synthetic_indoor`` (``synthetic:indoor:0:n_mapping=24,n_query=12`` ->
    ``synthetic_indoor_n24x12``: the name carries the changes), a scene folder -> its ``scene.json`` name (or folder
    name), anything else -> itself (already a stored name)."""
    synthetic = parse_synthetic(spec)
    if synthetic is not None:
        # lazy: loads cv2 ~0.4 s (cold); not every user of this module needs it
        from scrbench.datasets.synthetic import synthetic_scene_name

        kind, seed, options = synthetic
        config = _synthetic_config(spec, options)[0] if options else None
        return synthetic_scene_name(kind, seed, config)
    folders = [Path(spec).expanduser(), data_root(root) / spec]
    kitti = kitti_path() if spec.startswith("kitti:") else None
    if kitti is not None:
        folders.insert(0, kitti)
    for folder in folders:
        if folder.is_dir():
            try:
                return str(read_scene_metadata(folder)["name"])
            except DataError:
                return folder.resolve().name
    return spec


def stored_scene_names(specs: Iterable[str], known: Iterable[str] = (), root: str | Path | None = None) -> list[str]:
    """``stored_scene_name`` of each spec; a spec that already is one of the ``known`` stored names
    stays as it is (a stored name wins over a folder of the same name in the working directory)."""
    known = set(known)
    return list(dict.fromkeys(s if s in known else stored_scene_name(s, root) for s in specs))


def locate_scene(spec: str | Path, root: str | Path | None, cache_dir: Path) -> Path:
    """Like ``resolve_scene`` for commands that read a scene themselves (``check``, ``score``): a
    synthetic spec is generated, a name under the data root found, and anything else handed back as
    a path, so that the command's own reader reports what is wrong with it."""
    spec = str(spec)
    if parse_synthetic(spec) is not None or spec.startswith("kitti:"):
        return resolve_scene(spec, root, cache_dir)
    path = Path(spec).expanduser()
    if not path.exists() and (data_root(root) / spec).is_dir():
        return data_root(root) / spec
    return path
