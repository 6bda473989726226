"""The data of a run page's two plots, drawn by the browser (``assets/plots.js``) instead of matplotlib.

A store of 1,000 runs has 2,000 per-run plots. As matplotlib SVGs they cost 0.3 s each to draw
and 430 kB each on disk (a trajectory of 2,000 queries is 2,000 vector markers), which alone
put the report far past a minute and 500 MB. What a run's plots need is small: its errors and its
queries' positions. The positions are the same for every run of a scene, so they are written once,
content-keyed, to a shared file; each page carries only its own errors, rounded to what a picture
shows (three significant digits, millimetres), and its cumulative curve thinned to the levels
``plots.curve_steps`` draws at. The figures keep the matplotlib pictures' conventions (the same
colour map and per-scene log colour scale, the same staircase, the same projection), so a run
page and ``scrbench plot`` show the same thing. ``scrbench plot`` still writes matplotlib files.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from functools import cache
from typing import Any

import numpy as np

from scrbench.benchmark.presentation import plots

#: Steps of a run page's cumulative curve at most: one per 1.4 pixels of its 270-pixel-high panel.
CDF_LEVELS = 200


def _rounded(values: np.ndarray, digits: int = 3) -> list[float | None]:
    """``values`` to ``digits`` significant digits (JSON numbers), None where not finite; in NumPy,
    since a page has thousands (a formatted string per number cost a report of 1,000 runs 3 s)."""
    v = np.asarray(values, float)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        scale = 10.0 ** (digits - 1 - np.floor(np.log10(np.abs(v))))
        r = np.where(v == 0, 0.0, np.round(v * scale) / scale)
    return [x if math.isfinite(x) else None for x in r.tolist()]


def positions_key(frames: Sequence[str], centres: np.ndarray) -> str:
    """A content key of a run's query positions: runs of one scene share their positions file."""
    h = hashlib.sha256(json.dumps(list(frames)).encode())
    h.update(np.ascontiguousarray(centres, dtype="<f8").tobytes())
    return h.hexdigest()[:16]


def positions_script(key: str, frames: Sequence[str], centres: np.ndarray) -> str:
    """A script that registers the queries' positions (``plots.plane_axes``: the two main axes of
    the centres, in metres, millimetre precision) under ``key`` for ``plots.js``."""
    centres = np.asarray(centres, float).reshape(-1, 3)
    known = np.isfinite(centres).all(axis=1)
    xy = np.full((len(centres), 2), np.nan)
    if known.any():
        pts = centres[known]
        xy[known] = (pts - pts.mean(axis=0)) @ plots.plane_axes(pts).T
    payload = {"frames": list(frames), "x": [None if not math.isfinite(v) else round(v, 3) for v in xy[:, 0].tolist()],
               "y": [None if not math.isfinite(v) else round(v, 3) for v in xy[:, 1].tolist()]}
    blob = json.dumps(payload, separators=(",", ":"))
    return f"(window.scrbenchPositions = window.scrbenchPositions || {{}})[{json.dumps(key)}] = {blob};\n"


@cache
def trajectory_palette() -> tuple[str, ...]:
    """The trajectory's error colours (``plots.TRAJECTORY_CMAP`` in ``TRAJECTORY_LEVELS`` steps), as hex."""
    import matplotlib as mpl
    from matplotlib.colors import to_hex

    cmap = mpl.colormaps[plots.TRAJECTORY_CMAP].resampled(plots.TRAJECTORY_LEVELS)
    return tuple(to_hex(cmap(i)) for i in range(plots.TRAJECTORY_LEVELS))


def trajectory_data(positions: str, t_cm: np.ndarray, scale: tuple[float, float] | None) -> dict[str, Any]:
    """A run's trajectory: its translation errors (cm; None for a failed query) coloured on the
    scene's log scale ``scale`` (cm, ``plots.error_span`` of the scene's runs; None when no run of
    the scene has a finite error, so there is nothing to colour)."""
    return {"positions": positions, "t_cm": _rounded(np.asarray(t_cm, float)), "scale": scale,
            "palette": list(trajectory_palette())}


def cdf_data(t_cm: np.ndarray, r_deg: np.ndarray, median_t_cm: float, median_r_deg: float) -> dict[str, Any]:
    """A run's cumulative error curves (``plots.curve_steps`` of its one seed) with the medians it
    reports, for the translation (cm) and rotation (degrees) panels; a run of more than
    ``CDF_LEVELS`` queries is drawn at that many evenly spaced levels (``plots.curve_steps``)."""
    panels = []
    for values, median, unit, what in ((t_cm, median_t_cm, "cm", "translation error"),
                                       (r_deg, median_r_deg, "deg", "rotation error")):
        x, bottom, top = plots.curve_steps([np.asarray(values, float)], CDF_LEVELS)
        # step k rises at x[k] from y[k] to y[k + 1] (% of queries): each step's top is the next one's bottom
        y = _rounded(100.0 * np.append(bottom, top[-1:]), 4)
        panels.append({"what": what, "unit": unit, "x": _rounded(x), "y": y,
                       "median": float(f"{median:.3g}") if math.isfinite(median) else None})
    return {"panels": panels, "threshold": 5.0}
