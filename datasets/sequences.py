"""Which recording sequence a query frame belongs to, read from the frame's id.

Why: the test queries of the video datasets are consecutive frames of a few recordings, so the
errors of neighbouring frames are alike. The bootstrap (``benchmark/scoring/resampling.py``) must
resample whole sequences, or blocks of consecutive frames within one, for its intervals to keep
their level; it needs each frame's sequence and its place in it.

The ids the readers write name the sequence wherever the dataset has several (no new field is
stored: the id a run's queries table already holds says it):

- 7-Scenes ``seq-03-frame-000120`` (``datasets/sevenscenes.py``): sequence ``seq-03``;
- Cambridge ``seq2_frame00011`` (``datasets/cambridge.py``): sequence ``seq2``;
- generated scenes ``frame_000040`` (``datasets/synthetic``): the queries lie on the two walks of
  the trajectory, the first ``n - n // 2`` on walk 1 and the rest on walk 2
  (``query_walk_counts``);
- 12-Scenes ``frame-000000`` (its test split is the first sequence of the recording), KITTI
  ``000002`` (a prepared KITTI scene is one drive) and Indoor6 ``image-000001`` (the release does
  not say which session a test image is from): one sequence.

Any other naming is one sequence in frame order, and the description says that the frames carried
no sequence (so the basis of a verdict does). Within a sequence, frames are ordered by the last
number of their id (the frame counter).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def query_walk_counts(n_query: int) -> tuple[int, int]:
    """How many of a generated scene's ``n_query`` queries lie on walk 1 (the first, in frame order)
    and on walk 2 (``synthetic.trajectories`` places them so): the queries' two sequences. Here, not
    in the generator, so that reading a frame's sequence does not load the renderer."""
    return n_query - n_query // 2, n_query // 2


_SEVEN = re.compile(r"^(seq-\d+)-frame-(\d+)$")
_CAMBRIDGE = re.compile(r"^(seq\d+)_\D*(\d+)$")
_GENERATED = re.compile(r"^frame_(\d+)$")
_ONE_SEQUENCE = {
    "12-Scenes": re.compile(r"^frame-(\d+)$"),
    "KITTI": re.compile(r"^(\d+)$"),
    "Indoor6": re.compile(r"^image-(\d+)$"),
}
_LAST_NUMBER = re.compile(r"(\d+)(?!.*\d)")


@dataclass(frozen=True)
class FrameSequences:
    """The sequence of each frame (``labels``: one small integer per frame, in the order the frames
    were given), each frame's place in its sequence (``position``), and ``source``: how they were
    found, as a verdict's basis prints it. ``known`` is False when the names carried no sequence."""

    labels: np.ndarray
    position: np.ndarray
    source: str
    known: bool

    @property
    def n_sequences(self) -> int:
        return int(self.labels.max()) + 1 if self.labels.size else 0

    def runs(self) -> list[np.ndarray]:
        """Per sequence, the indices of its frames in frame order (the block bootstrap's series)."""
        order = np.lexsort((self.position, self.labels))
        cuts = np.flatnonzero(np.diff(self.labels[order])) + 1
        return [part for part in np.split(order, cuts) if part.size]


def _frame_number(frame_id: str, fallback: int) -> int:
    m = _LAST_NUMBER.search(frame_id)
    return int(m.group(1)) if m else fallback


def frame_sequences(frame_ids: Sequence[str] | np.ndarray) -> FrameSequences:
    """Each frame's sequence, from its id (the module docstring's rules)."""
    ids = [str(f) for f in frame_ids]
    n = len(ids)
    empty = np.zeros(n, dtype=np.int64)
    if n == 0:
        return FrameSequences(empty, empty, "no frames", False)
    for pattern, what in ((_SEVEN, "7-Scenes"), (_CAMBRIDGE, "Cambridge")):
        matches = [pattern.match(f) for f in ids]
        if all(matches):
            names = [m.group(1) for m in matches if m]
            distinct = sorted(set(names), key=lambda s: _frame_number(s, 0))
            code = {name: i for i, name in enumerate(distinct)}
            labels = np.array([code[s] for s in names], dtype=np.int64)
            position = np.array([int(m.group(2)) for m in matches if m], dtype=np.int64)
            return FrameSequences(labels, position, f"{len(distinct)} {what} sequence(s) from the frame names", True)
    generated = [_GENERATED.match(f) for f in ids]
    if all(generated):
        position = np.array([int(m.group(1)) for m in generated if m], dtype=np.int64)
        rank = np.argsort(np.argsort(position, kind="stable"), kind="stable")
        first, _ = query_walk_counts(n)
        labels = (rank >= first).astype(np.int64)
        walks = int(labels.max()) + 1
        return FrameSequences(labels, position, f"{walks} walk(s) of the generated trajectory", True)
    for what, pattern in _ONE_SEQUENCE.items():
        matches = [pattern.match(f) for f in ids]
        if all(matches):
            position = np.array([int(m.group(1)) for m in matches if m], dtype=np.int64)
            return FrameSequences(empty, position, f"one sequence ({what} naming)", True)
    numbers = [_LAST_NUMBER.search(f) for f in ids]
    position = (np.array([int(m.group(1)) for m in numbers if m], dtype=np.int64) if all(numbers)
                else np.arange(n, dtype=np.int64))
    return FrameSequences(empty, position, "no sequence in the frame names: one sequence in frame order", False)
