"""Seeds: one run seed, and every random stream of a run derived from it by name.

A job has one seed (the runner's ``--seeds``). Each random stream inside it (a buffer fill of a
round, an ensemble head, a query's RANSAC) gets its own seed derived from the job's seed and the
stream's name, so streams never collide (seed 0's second round is not seed 1's first) and a stream
does not change when another is added or reordered.
"""

from __future__ import annotations

import random
import zlib

import numpy as np


def derive_seed(seed: int, *keys: int | str) -> int:
    """A 32-bit seed for the stream ``keys`` of run seed ``seed`` (deterministic across processes)."""
    words = [int(seed) & 0xFFFFFFFF, (int(seed) >> 32) & 0xFFFFFFFF]
    for key in keys:
        words.append(zlib.crc32(key.encode()) if isinstance(key, str) else int(key) & 0xFFFFFFFF)
    return int(np.random.SeedSequence(words).generate_state(1, np.uint32)[0])


def seed_everything(seed: int) -> None:
    """Seed Python's, NumPy's and torch's global generators (for code that uses them implicitly)."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    random.seed(seed)
    np.random.seed(derive_seed(seed, "numpy-global"))
    torch.manual_seed(seed)
