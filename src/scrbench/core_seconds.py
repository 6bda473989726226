"""Where a job's time goes, in core-seconds: the CPU time (user + system, every thread of the process)
spent in each named phase of a job, so the next bottleneck of a suite is visible.

Why CPU time and not wall time: on a machine shared with other work a phase's wall time is its own
work plus the time the scheduler gave to others; CPU time counts only the cores it kept busy (a
single-threaded pool worker's CPU time is its wall time on an idle core; a 2-thread job's counts both).

The phases are ``PHASES``: ``fill`` (the training buffer: augmentation, backbone, sampling),
``train`` (the head's optimisation steps), ``masks`` (EGFS's mask rounds: error maps, expansion,
refinement), ``localize`` (the queries) and ``other`` (everything else the job did: loading the scene,
building the method and its optimiser, scoring; the job's total less the named phases). The code of
each phase marks itself (``@timed_phase("fill")`` or ``with phase("fill")``); a phase entered inside
another is charged to the inner one only. The runner opens an ``Account`` per job
(``runs.extra["core_seconds"]``). Phases outside an open account cost one ``time.process_time`` call
each and are counted nowhere. One job at a time per process (the runner's rule): the account is
process-wide, as the CPU clock is.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import ParamSpec, TypeVar

#: The phases of a job's split, in the order they are shown; ``other`` is the rest of the job.
PHASES = ("fill", "train", "masks", "localize", "other")
#: The named phases code marks (``other`` is what none of them covered).
MARKED = PHASES[:-1]

P = ParamSpec("P")
R = TypeVar("R")


class Account:
    """CPU seconds per phase since ``open``; ``split()`` adds ``other`` (the total less the phases)."""

    def __init__(self) -> None:
        self.start = time.process_time()
        self.seconds: dict[str, float] = dict.fromkeys(MARKED, 0.0)

    def split(self) -> dict[str, float]:
        """Core-seconds per phase of ``PHASES`` so far (``other`` at least 0)."""
        total = time.process_time() - self.start
        named = {name: round(value, 3) for name, value in self.seconds.items()}
        return {**named, "other": round(max(0.0, total - sum(self.seconds.values())), 3)}


@dataclass
class _Open:
    """An open phase: its name and the CPU clock when it last became the innermost one."""

    name: str
    since: float


_account: Account | None = None
#: The open phases, innermost last.
_stack: list[_Open] = []


def open_account() -> Account:
    """A fresh account for the job about to run (the previous one, if any, is dropped)."""
    global _account
    _account = Account()
    _stack.clear()
    return _account


def close_account() -> None:
    global _account
    _account = None
    _stack.clear()


def _charge(now: float) -> None:
    """Charge the innermost open phase for the CPU time since it last became innermost."""
    if _stack:
        top = _stack[-1]
        if _account is not None:
            _account.seconds[top.name] += now - top.since
        top.since = now


@contextmanager
def phase(name: str) -> Iterator[None]:
    """Charge the CPU time of the block to phase ``name`` (one of ``MARKED``)."""
    if name not in MARKED:
        raise ValueError(f"unknown phase {name!r}; known: {', '.join(MARKED)}")
    now = time.process_time()
    _charge(now)
    _stack.append(_Open(name, now))
    try:
        yield
    finally:
        now = time.process_time()
        _charge(now)
        _stack.pop()
        if _stack:
            _stack[-1].since = now  # the outer phase resumes


def timed_phase(name: str) -> Callable[[Callable[P, R]], Callable[P, R]]:
    """A decorator: every call of the function is phase ``name``."""

    def wrap(fn: Callable[P, R]) -> Callable[P, R]:
        @functools.wraps(fn)
        def inner(*args: P.args, **kwargs: P.kwargs) -> R:
            with phase(name):
                return fn(*args, **kwargs)

        return inner

    return wrap


def suite_split(splits: list[dict[str, float]]) -> dict[str, float]:
    """The sum of jobs' splits per phase of ``PHASES`` (a phase a split lacks counts 0)."""
    return {name: round(sum(float(s.get(name) or 0.0) for s in splits), 3) for name in PHASES}


def split_line(split: dict[str, float], jobs: int) -> str:
    """``core-seconds: 812 over 30 job(s): fill 96 (12 %), train 540 (66 %), ...``"""
    total = sum(split.values())
    parts = ", ".join(f"{name} {split.get(name, 0.0):.0f} ({100 * split.get(name, 0.0) / total:.0f} %)"
                      if total > 0 else f"{name} 0" for name in PHASES)
    return f"core-seconds: {total:.0f} over {jobs} job(s): {parts}"
