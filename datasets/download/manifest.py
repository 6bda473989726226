"""The checksum manifest: the sha256 and size of every archive that once gave a checked scene.

The datasets publish no checksums, so the first archive that unpacks, prepares and passes
``scrbench check`` is recorded in ``<data-root>/.scrbench-checksums.json``; every later use of an
archive of that name (a fresh download, a cached one, a local copy) must match it. A mismatch
means a corrupt or changed file, and is an error rather than a silent re-record.

Several downloads may share one data root at once (two scenes fetched in two shells), so an entry
is recorded under an exclusive lock (``.scrbench-checksums.json.lock``) by reading the file again,
adding the entry and replacing the file atomically: each keeps the other's checksums.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from scrbench.errors import DataError
from scrbench.files import atomic_write_bytes, exclusive_lock
from scrbench.fingerprints import sha256_of

MANIFEST_NAME = ".scrbench-checksums.json"
_VERSION = 1


@dataclass
class Manifest:
    """Archive key (``<dataset>/<file name>``) -> {"sha256", "size", "source"}."""

    path: Path
    archives: dict[str, dict[str, Any]] = field(default_factory=dict)

    @classmethod
    def load(cls, data_root: Path) -> Manifest:
        path = Path(data_root) / MANIFEST_NAME
        if not path.exists():
            return cls(path)
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DataError(path, f"invalid checksum manifest ({exc}); fix or delete it") from None
        archives = data.get("archives") if isinstance(data, dict) else None
        if not isinstance(archives, dict) or not all(
            isinstance(v, dict) and isinstance(v.get("sha256"), str) and isinstance(v.get("size"), int)
            for v in archives.values()
        ):
            raise DataError(path, "invalid checksum manifest (expected {'archives': {KEY: {sha256, size}}}); "
                                  "fix or delete it")
        return cls(path, archives)

    def verify(self, key: str, file: Path, progress: bool = True) -> str:
        """The file's sha256, after checking size and checksum against the entry (if there is one)."""
        file = Path(file)
        entry = self.archives.get(key)
        size = file.stat().st_size
        if entry is not None and size != entry["size"]:
            raise DataError(file, f"size {size} differs from the {entry['size']} bytes recorded for {key} "
                                  f"in {self.path}")
        digest = sha256_of(file, progress)
        if entry is not None and digest != entry["sha256"]:
            raise DataError(file, f"sha256 {digest[:12]}... differs from the {entry['sha256'][:12]}... "
                                  f"recorded for {key} in {self.path}")
        return digest

    def record(self, key: str, file: Path, digest: str, source: str, **extra: str) -> None:
        """Add an entry (``extra``: more facts of its source, e.g. ``redirected_to``) and save the
        manifest, read again under the lock so that concurrent downloads keep each other's entries.
        An entry already there is kept; a different checksum for it is an error."""
        with exclusive_lock(self.path.with_name(self.path.name + ".lock")):
            current = Manifest.load(self.path.parent)
            entry = current.archives.get(key)
            if entry is not None:
                self.archives = current.archives
                if entry["sha256"] != digest:
                    raise DataError(file, f"sha256 {digest[:12]}... differs from the {entry['sha256'][:12]}... "
                                          f"recorded for {key} in {self.path} (by another download meanwhile)")
                return
            current.archives[key] = {"sha256": digest, "size": Path(file).stat().st_size, "source": source, **extra}
            text = json.dumps({"version": _VERSION, "archives": current.archives}, indent=2, sort_keys=True) + "\n"
            atomic_write_bytes(self.path, text.encode())
            self.archives = current.archives
