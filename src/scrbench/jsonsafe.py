"""Figures as JSON values: the one conversion every ``--json`` output of figures uses.

JSON has no infinity or NaN, and ``json`` refuses NumPy scalars; a figure that is not finite (the
median of a run whose queries all failed, a difference nobody could compute) is ``null`` instead,
which every JSON reader takes. (Configuration hashing has its own converter,
``scrbench.methods.base.jsonable``, which must keep non-finite values as they are.)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def figure_value(value: Any) -> Any:
    """``value`` with NumPy scalars as Python numbers and non-finite floats as ``None``."""
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value
