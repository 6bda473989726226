"""Values as JSON: the one module that converts what the project writes as JSON.

- ``jsonable``: configurations, provenance and model metadata as plain JSON types (dataclasses,
  paths, tuples, NumPy scalars and arrays), non-finite floats kept as they are: configuration hashes
  (``scrbench.methods.base.config_hash``) are computed from it, so it must never change a value.
- ``figure_value``: a figure of a ``--json`` output. JSON has no infinity or NaN, and ``json``
  refuses NumPy scalars; a figure that is not finite (the median of a run whose queries all failed,
  a difference nobody could compute) is ``null`` instead, which every JSON reader takes;
  ``json_document`` applies the same rule to a whole ``--json`` document.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np


def figure_value(value: Any) -> Any:
    """``value`` with NumPy scalars as Python numbers and non-finite floats as ``None``."""
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON types (dataclasses, paths, tuples, NumPy scalars and arrays)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return jsonable(dataclasses.asdict(value))
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    return value



def json_document(value: Any) -> Any:
    """A ``--json`` document as JSON values: non-finite floats as ``None``, paths as text, NumPy
    scalars as numbers, mappings with text keys, tuples as lists (what ``emit_json`` prints)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): json_document(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_document(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "item") and callable(value.item):  # NumPy scalars
        return json_document(value.item())
    return value
