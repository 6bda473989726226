"""Tables as plain text from plain rows, laid out as pandas' ``DataFrame.to_string(index=False)``
lays out the frame those rows make: ``scrbench runs`` lists a store without importing pandas (its
import alone was most of the command's start-up) and prints what it printed before, byte for byte
(``tests/test_text_table.py`` checks it against pandas on rows of every kind).

The layout: each column as wide as its widest cell or header, cells and headers right-aligned, one
space between columns, a numeric column's header one space wider (pandas leaves room for a sign).
A column's kind is the dtype pandas infers from its values: all integers print as integers;
numbers with at least one float or missing value are floats, printed through ``float_format``
(missing: NaN); text (missing: NaN); only missing values: None; a mix of text and numbers prints
each as itself. Tabs, newlines and carriage returns in text print as ``\\t``, ``\\n``, ``\\r``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

_ESCAPES = str.maketrans({"\t": "\\t", "\n": "\\n", "\r": "\\r"})


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _kind(values: Sequence[Any]) -> str:
    """'int', 'float', 'text', 'none' or 'mixed': the dtype pandas gives a column of ``values``."""
    present = [v for v in values if v is not None]
    if not present:
        return "none"
    if all(isinstance(v, str) for v in present):
        return "text"
    if len(present) == len(values) and all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int"
    if all(_is_number(v) for v in present):
        return "float"
    return "mixed"


def _cell(value: Any, kind: str, float_format: Callable[[float], str]) -> str:
    if value is None:
        return "NaN" if kind in ("float", "text") else "None"
    if kind == "int":
        return f"{value:d}"
    if isinstance(value, float) or kind == "float":
        return "NaN" if math.isnan(value) else float_format(float(value))
    return str(value).translate(_ESCAPES)


def text_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str],
               float_format: Callable[[float], str] = str) -> str:
    """``columns`` of ``rows`` (dicts; a row lacking a column has None there) as
    ``pandas.DataFrame(rows)[columns].to_string(index=False, float_format=float_format)`` prints them."""
    blocks = []
    for name in columns:
        values = [row.get(name) for row in rows]
        kind = _kind(values)
        header = f" {name}" if kind in ("int", "float") else str(name)
        cells = [_cell(v, kind, float_format) for v in values]
        width = max(len(header), *(len(c) for c in cells)) if cells else len(header)
        blocks.append([header.rjust(width), *(c.rjust(width) for c in cells)])
    return "\n".join(" ".join(line) for line in zip(*blocks, strict=True))
