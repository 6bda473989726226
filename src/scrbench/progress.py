"""The one progress bar of scrbench: every loop that reports progress (buffer filling, training, mask
rounds, suites, scene checks, preparing, downloads) goes through ``progress_bar``.

Why a wrapper and not tqdm directly: a bar is for a person at a terminal. Written into a file or a
pipe, tqdm's carriage returns and cursor movements (nested bars move the cursor up) turn a log into
hundreds of kilobytes of escape codes. So:

- on a terminal (stderr is a TTY) the bar is tqdm's;
- otherwise it prints a plain line (``desc: 30/60 frame (50%), 12 s``) at most every
  ``$SCRBENCH_PROGRESS_SECONDS`` seconds (default ``PLAIN_INTERVAL_S``), and a last line when it
  closes if it printed before, so what ends within the interval stays silent;
- ``set_quiet(True)`` (the command line's ``--quiet``) or ``$SCRBENCH_QUIET=1`` silences every bar,
  in this process and in the worker processes it starts (they inherit the environment variable).

The object returned has the tqdm methods scrbench uses: iteration, ``update``, ``set_postfix``,
``set_postfix_str``, ``reset``, ``refresh``, ``close``, ``total``/``n`` and the context manager.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable, Iterator
from typing import Any, TextIO

from scrbench.defaults import PROGRESS_SECONDS_ENV, QUIET_ENV

#: Seconds between two plain progress lines when stderr is not a terminal.
PLAIN_INTERVAL_S = 15.0


def set_quiet(quiet: bool = True) -> None:
    """Silence (or re-enable) every progress bar of this process and of the processes it starts."""
    if quiet:
        os.environ[QUIET_ENV] = "1"
    else:
        os.environ.pop(QUIET_ENV, None)


def is_quiet() -> bool:
    return os.environ.get(QUIET_ENV, "").strip().lower() not in ("", "0", "false", "no")


def _interval() -> float:
    try:
        return max(0.0, float(os.environ.get(PROGRESS_SECONDS_ENV, PLAIN_INTERVAL_S)))
    except ValueError:
        return PLAIN_INTERVAL_S


def _is_terminal(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # a closed or replaced stream
        return False


def _scaled(value: float, unit_scale: bool, divisor: int) -> str:
    if not unit_scale:
        return f"{value:g}" if isinstance(value, float) and not value.is_integer() else f"{int(value)}"
    for prefix in ("", "k", "M", "G", "T"):
        if abs(value) < divisor or prefix == "T":
            return f"{value:.0f}{prefix}" if prefix == "" else f"{value:.1f}{prefix}"
        value /= divisor
    return f"{value:.1f}"  # pragma: no cover


class PlainProgress:
    """Progress as periodic plain lines (no carriage returns, no cursor codes)."""

    def __init__(self, iterable: Iterable[Any] | None = None, total: float | None = None, desc: str = "",
                 unit: str = "it", unit_scale: bool = False, unit_divisor: int = 1000, leave: bool = True,
                 initial: float = 0, disable: bool = False, file: TextIO | None = None,
                 interval: float | None = None):
        self.iterable = iterable
        if total is None and iterable is not None:
            try:
                total = len(iterable)  # type: ignore[arg-type]
            except TypeError:
                total = None
        self.total = total
        self.desc, self.unit, self.unit_scale, self.unit_divisor = desc, unit, unit_scale, unit_divisor
        self.leave, self.disable = leave, disable
        self.n = initial
        self.file = file
        self.interval = _interval() if interval is None else interval
        self.postfix = ""
        self.start = self.last = time.monotonic()
        self.printed = False
        self.closed = False

    # -- the tqdm surface ------------------------------------------------------------------------
    def __iter__(self) -> Iterator[Any]:
        if self.iterable is None:
            raise TypeError("this progress bar has nothing to iterate")
        try:
            for item in self.iterable:
                yield item
                self.update(1)
        finally:
            self.close()

    def __enter__(self) -> PlainProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def update(self, n: float = 1) -> None:
        self.n += n
        self._maybe_print()

    def set_postfix(self, ordered_dict: dict[str, Any] | None = None, refresh: bool = True, **kwargs: Any) -> None:
        items = {**(ordered_dict or {}), **kwargs}
        self.postfix = ", ".join(f"{k}={v}" for k, v in items.items())

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self.postfix = str(s)

    def set_description(self, desc: str | None = None, refresh: bool = True) -> None:
        self.desc = desc or ""

    def reset(self, total: float | None = None) -> None:
        self.n = 0
        if total is not None:
            self.total = total
        self.start = self.last = time.monotonic()

    def refresh(self) -> None:
        return None  # lines are printed on their own schedule

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if not self.disable and self.printed:
            self._print()

    # -- lines -----------------------------------------------------------------------------------
    def _maybe_print(self) -> None:
        if self.disable:
            return
        now = time.monotonic()
        if now - self.last >= self.interval:
            self.last = now
            self._print()

    def line(self) -> str:
        done = _scaled(self.n, self.unit_scale, self.unit_divisor)
        text = f"{self.desc}: " if self.desc else ""
        if self.total:
            pct = 100.0 * self.n / self.total
            text += f"{done}/{_scaled(self.total, self.unit_scale, self.unit_divisor)} {self.unit} ({pct:.0f}%)"
        else:
            text += f"{done} {self.unit}"
        text += f", {time.monotonic() - self.start:.0f} s"
        if self.postfix:
            text += f" [{self.postfix}]"
        return text

    def _print(self) -> None:
        stream = self.file or sys.stderr
        print(self.line(), file=stream, flush=True)
        self.printed = True


def progress_bar(iterable: Iterable[Any] | None = None, *, total: float | None = None, desc: str = "",
                 unit: str = "it", unit_scale: bool = False, unit_divisor: int = 1000, leave: bool = True,
                 initial: float = 0, disable: bool | None = False, file: TextIO | None = None) -> Any:
    """A progress bar over ``iterable`` (or updated by hand up to ``total``): tqdm's on a terminal,
    plain periodic lines otherwise, nothing when ``disable`` is true or progress is silenced.
    ``disable=None`` means "only on a terminal" (no plain lines either)."""
    stream = file or sys.stderr
    terminal = _is_terminal(stream)
    off = bool(disable) or is_quiet() or (disable is None and not terminal)
    if terminal and not off:
        # lazy: loads tqdm ~0.2 s (cold); not every user of this module needs it
        from tqdm import tqdm

        return tqdm(iterable, total=total, desc=desc, unit=unit, unit_scale=unit_scale, unit_divisor=unit_divisor,
                    leave=leave, initial=initial, file=stream, dynamic_ncols=True)
    return PlainProgress(iterable, total=total, desc=desc, unit=unit, unit_scale=unit_scale,
                         unit_divisor=unit_divisor, leave=leave, initial=initial, disable=off, file=file)
