"""SIGINT and SIGTERM while a suite runs: both become exceptions in the runner's main thread, so it can
stop its workers before it exits (a default SIGTERM would kill the runner alone and leave its pool
workers running as orphans), and ``scrbench`` exits 130 (SIGINT) or 143 (SIGTERM), as a shell reports
a process killed by that signal.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

#: Exit statuses: 128 + the signal's number, the shell's convention.
SIGINT_STATUS = 128 + signal.SIGINT
SIGTERM_STATUS = 128 + signal.SIGTERM


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived. A KeyboardInterrupt, so every place that lets Ctrl-C through (the runner
    re-raises it rather than recording a failed job) lets this through too."""


def _raise_terminated(signum, frame) -> None:
    raise Terminated()


@contextmanager
def sigterm_raises() -> Iterator[None]:
    """Within the block, SIGTERM raises ``Terminated`` in the main thread (elsewhere: unchanged, as
    Python only lets the main thread set handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def interrupted_status(exc: BaseException | None) -> tuple[int, str]:
    """(exit status, one-line message) of a run ended by ``exc`` (a KeyboardInterrupt or click's
    Abort raised from one)."""
    while exc is not None:
        if isinstance(exc, Terminated):
            return SIGTERM_STATUS, "terminated"
        exc = exc.__cause__ or exc.__context__
    return SIGINT_STATUS, "interrupted"
