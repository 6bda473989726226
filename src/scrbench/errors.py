"""The error types every layer raises for bad input.

They live in the foundation of the package, below the three layers (datasets -> methods ->
benchmark), so every layer raises and catches the same base class. The command line turns a
``ScrbenchError`` into one line on stderr and a non-zero exit status, without a traceback.
"""

from __future__ import annotations

import unicodedata
from pathlib import Path


class ScrbenchError(Exception):
    """An error whose message is fit to show a user as a single line."""


class DataError(ScrbenchError):
    """Bad input data; the message names the file (or frame) and the problem."""

    def __init__(self, source: str | Path | None, problem: str):
        self.source = None if source is None else str(source)
        self.problem = problem
        # A file name with a newline would split the one line in two: such names are quoted.
        where = self.source if self.source is None or self.source == one_line(self.source) else repr(self.source)
        super().__init__(problem if where is None else f"{where}: {problem}")


def one_line(text: object) -> str:
    """``text`` (a message, or an exception as ``str`` shows it) with its control characters escaped (a
    newline becomes ``\\n``): what an error line prints, so that a name holding a newline never splits one
    problem into two lines."""
    return "".join(repr(ch)[1:-1] if unicodedata.category(ch) == "Cc" else ch for ch in str(text))
