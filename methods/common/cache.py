"""A suite's cache of per-image results that do not depend on a method's weights, kept on disk.

Many jobs of a suite compute the same thing for the same image: every mask round of every EGFS-family
method runs the frozen backbone over each mapping image (un-augmented, at the profile's height), and
the ``segments`` expander over-segments each of them, although neither depends on the head, the
method or the seed. The runner hands each job a ``ResultCache`` under the output folder
(``<out>/cache/``); the first job to need an entry computes and writes it, every later job (other
methods, other seeds, other pool workers: the cache is a folder) reads it back.

Keys are content keys: a hash of the pixel array the computation reads (the image as loaded at the
profile's height, so the height, the decoder and the resize are part of it), plus everything else
the result depends on (the backbone's name and a hash of its weights, or the segmenter's options),
the torch version, device and thread count (floating-point results may differ in their last bits
between them), and ``FORMAT_VERSION``. Hashing the decoded pixels, rather than a file's path, size
and mtime, costs a fraction of a millisecond per image and cannot be fooled: a scene rewritten in
place, two scenes of one name, or one image in two scene copies all get the right entry.

An entry is written atomically (``scrbench.files.atomic_write_bytes``: a temporary file, then a rename), and is
checked when read: magic bytes, a digest of its payload, its array's dtype and shape. Anything else
(truncated, bit-flipped, another array, unreadable) is counted as ``rejected``, recomputed and
rewritten, never used. A cache that cannot be written (read-only folder, full disk) only costs the
saving: the result is computed and returned, and ``write_errors`` says so.
"""

from __future__ import annotations

import hashlib
import io
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from scrbench.errors import DataError
from scrbench.files import atomic_write_bytes

#: Bump when an entry's layout or meaning changes: older entries then simply stop matching.
FORMAT_VERSION = 1
MAGIC = b"SCRBCAC1"
DIGEST_BYTES = 16


def array_digest(array: np.ndarray) -> str:
    """Hex digest of an array's content, dtype and shape (two images of one byte string but other
    shapes must not collide)."""
    array = np.ascontiguousarray(array)
    h = hashlib.blake2b(array.data, digest_size=16)
    h.update(f"{array.dtype.str}{array.shape}".encode())
    return h.hexdigest()


@dataclass
class CacheStats:
    hits: int = 0
    misses: int = 0
    rejected: int = 0        # entries found but unusable (corrupt, wrong shape or dtype): recomputed
    write_errors: int = 0    # entries that could not be written (the result was still returned)


class ResultCache:
    """Arrays by (kind, key) under ``folder/kind/``; ``stats`` counts per kind for the job's record."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.stats: dict[str, CacheStats] = {}

    # -- keys ---------------------------------------------------------------------------------------
    @staticmethod
    def key(kind: str, parts: dict[str, Any]) -> str:
        text = json.dumps({"kind": kind, "format": FORMAT_VERSION, "parts": parts}, sort_keys=True, default=str)
        return hashlib.blake2b(text.encode(), digest_size=20).hexdigest()

    def path(self, kind: str, key: str) -> Path:
        if not kind.replace("-", "").replace("_", "").isalnum():
            raise ValueError(f"cache kind must be a plain name, got {kind!r}")
        return self.folder / kind / f"{key}.npy"

    # -- entries ------------------------------------------------------------------------------------
    def _counter(self, kind: str) -> CacheStats:
        return self.stats.setdefault(kind, CacheStats())

    def load(self, kind: str, key: str, shape: tuple[int, ...] | None = None,
             dtype: np.dtype | type | None = None) -> np.ndarray | None:
        """The entry's array, or None when there is none or it is unusable (``rejected``)."""
        path = self.path(kind, key)
        try:
            blob = path.read_bytes()
        except FileNotFoundError:
            return None
        except OSError:
            self._counter(kind).rejected += 1
            return None
        array = _decode(blob)
        if array is None or (shape is not None and tuple(array.shape) != tuple(shape)) or \
                (dtype is not None and array.dtype != np.dtype(dtype)):
            self._counter(kind).rejected += 1
            return None
        return array

    def store(self, kind: str, key: str, array: np.ndarray) -> None:
        try:
            atomic_write_bytes(self.path(kind, key), _encode(array))
        except DataError:  # a folder or file that cannot be written: only the saving is lost
            self._counter(kind).write_errors += 1

    def lookup(self, kind: str, parts: dict[str, Any], shape: tuple[int, ...] | None = None,
               dtype: np.dtype | type | None = None) -> tuple[str, np.ndarray | None]:
        """(key, the cached array or None), counted as a hit or a miss; after a miss the caller
        computes the result and ``store``s it under the key."""
        key = self.key(kind, parts)
        array = self.load(kind, key, shape, dtype)
        counter = self._counter(kind)
        if array is None:
            counter.misses += 1
        else:
            counter.hits += 1
        return key, array

    def fetch(self, kind: str, parts: dict[str, Any], compute: Callable[[], np.ndarray],
              shape: tuple[int, ...] | None = None, dtype: np.dtype | type | None = None) -> np.ndarray:
        """The cached result for ``parts``, else ``compute()`` (stored for the next job)."""
        key, array = self.lookup(kind, parts, shape, dtype)
        if array is None:
            array = compute()
            self.store(kind, key, array)
        return array

    def summary(self) -> dict[str, Any]:
        """{kind: counts} and the totals, as recorded with a run."""
        out: dict[str, Any] = {kind: asdict(s) for kind, s in sorted(self.stats.items())}
        out["hits"] = sum(s.hits for s in self.stats.values())
        out["misses"] = sum(s.misses for s in self.stats.values())
        return out


def _encode(array: np.ndarray) -> bytes:
    payload = io.BytesIO()
    np.save(payload, np.ascontiguousarray(array), allow_pickle=False)
    data = payload.getvalue()
    return MAGIC + hashlib.blake2b(data, digest_size=DIGEST_BYTES).digest() + data


def _decode(blob: bytes) -> np.ndarray | None:
    head = len(MAGIC) + DIGEST_BYTES
    if len(blob) < head or not blob.startswith(MAGIC):
        return None
    data = blob[head:]
    if hashlib.blake2b(data, digest_size=DIGEST_BYTES).digest() != blob[len(MAGIC):head]:
        return None
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, OSError, EOFError):
        return None


def module_fingerprint(module: Any) -> str:
    """Hash of a torch module's state (parameters and buffers, names, dtypes, shapes, values), kept on
    the module: the weights part of a key, whatever file or package the weights came from."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    cached = getattr(module, "_scrbench_state_digest", None)
    if cached:
        return cached
    h = hashlib.blake2b(digest_size=16)
    for name, tensor in module.state_dict().items():
        t = tensor.detach().cpu().contiguous().reshape(-1)
        h.update(f"{name}:{t.dtype}:{tuple(tensor.shape)}".encode())
        if t.numel():
            h.update(t.view(torch.uint8).numpy().tobytes())
    digest = h.hexdigest()
    object.__setattr__(module, "_scrbench_state_digest", digest)
    return digest


def compute_setting(device: Any) -> dict[str, Any]:
    """What besides the inputs can change a float result's last bits: torch's version, the device (the
    GPU's model) and the CPU thread count."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    device = torch.device(device)
    where = device.type
    if device.type == "cuda":
        where = f"cuda:{torch.cuda.get_device_name(device)}"
    return {"torch": torch.__version__, "device": where, "threads": torch.get_num_threads()}
