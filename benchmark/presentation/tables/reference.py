"""The paper's tables as data: their layout (datasets, scenes, cell style, which rows are ranked)
and the published numbers in ``results/reference/<table>.csv``.

Reference CSVs are long: ``table,group,method,size,mapping_time,scene,metric,value,mark`` with one row
per printed number; ``mark`` is ``best`` (bold), ``second`` (underlined) or empty. In the Cambridge
and Indoor6 tables ``group`` is the method group of the paper (FM, SCR with a 3D model, SCR); in the
error-mask, ablation and prompt tables it names the dataset block (``cambridge``, ``indoor6``).

Numbers are printed with a fixed number of decimals per metric (``DECIMALS``); rounding is half-up on
the decimal value, as a person rounding the printed number would, so an average of 35.55 prints as
35.6 whatever its binary representation.
"""

from __future__ import annotations

from dataclasses import dataclass
from decimal import ROUND_HALF_UP, Decimal
from functools import cache
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from scrbench.errors import DataError, ScrbenchError

REFERENCE_COLUMNS = ["table", "group", "method", "size", "mapping_time", "scene", "metric", "value", "mark"]
AVERAGE = "Average"

#: Metrics a cell shows, per cell style: "tr" = median translation (cm) / rotation (deg) as "17/0.3"
#: (lower is better, ranked by translation then rotation); "pct" = 5cm/5deg recall in % (higher is better).
#: A measured block may show another recall than 5cm/5deg: style ``pct@<threshold>`` (``pct@50cm_5deg``),
#: where a suite's ``indoor_recall`` asks for it (``recall_style``).
STYLE_METRICS: dict[str, tuple[str, ...]] = {"tr": ("median_t_cm", "median_r_deg"), "pct": ("recall_5cm_5deg_pct",)}
STYLE_HIGHER_IS_BETTER = {"tr": False, "pct": True}
STYLE_UNITS = {"tr": "median cm / deg", "pct": "5cm/5deg recall, %"}
#: The recall of a plain ``pct`` cell: Indoor6's figure in the paper.
DEFAULT_RECALL = "5cm_5deg"


def recall_style(threshold: str | None) -> str:
    """The cell style showing the recall at ``threshold`` (a threshold name, ``50cm_5deg``): ``pct`` for
    the paper's 5cm/5deg (or none), else ``pct@<threshold>``."""
    return "pct" if not threshold or threshold == DEFAULT_RECALL else f"pct@{threshold}"


def base_style(style: str) -> str:
    """``tr`` or ``pct``: what a style ranks and how it prints."""
    return style.partition("@")[0]


def style_metrics(style: str) -> tuple[str, ...]:
    """The metrics a cell of ``style`` shows (``pct@50cm_5deg``: ``recall_50cm_5deg_pct``)."""
    base, _, threshold = style.partition("@")
    return (f"recall_{threshold}_pct",) if threshold else STYLE_METRICS[base]


def style_units(style: str) -> str:
    """What a style's cells are, for a block's title: ``50cm/5deg recall, %``."""
    base, _, threshold = style.partition("@")
    return f"{threshold.replace('_', '/')} recall, %" if threshold else STYLE_UNITS[base]
DECIMALS: dict[str, int] = {"median_t_cm": 0, "median_r_deg": 1}
DEFAULT_DECIMALS = 1


@dataclass(frozen=True)
class Block:
    """A group of columns of one dataset (or of the measured scenes), one cell style."""

    key: str
    title: str
    style: str
    scenes: tuple[str, ...]  # column labels in the paper's order, Average included where printed


@dataclass(frozen=True)
class TableSpec:
    name: str
    caption: str
    blocks: tuple[Block, ...]
    #: True where the CSV's ``group`` column names the block (error-mask, ablation, prompts tables).
    group_is_block: bool
    #: Groups whose rows the paper ranks (bold/underline); None = every row.
    ranked_groups: tuple[str, ...] | None
    marks: tuple[str, ...]
    show_size_time: bool
    #: True where the paper prints scenes as rows and methods as columns (the error-mask table).
    scenes_as_rows: bool = False


CAMBRIDGE_SCENES = ("King's College", "Great Court", "Old Hospital", "Shop Facade", "St Mary's Church")
INDOOR6_SCENES = ("scene1", "scene2a", "scene3", "scene4a", "scene5", "scene6")

CAMBRIDGE = Block("cambridge", "Cambridge Landmarks", "tr", (*CAMBRIDGE_SCENES, AVERAGE))
INDOOR6 = Block("indoor6", "Indoor6", "pct", (*INDOOR6_SCENES, AVERAGE))
CAMBRIDGE_AVG = Block("cambridge", "Cambridge Landmarks", "tr", (AVERAGE,))
INDOOR6_AVG = Block("indoor6", "Indoor6", "pct", (AVERAGE,))

TABLES: dict[str, TableSpec] = {
    "cambridge": TableSpec(
        "cambridge", "Cambridge Landmarks: median translation (cm) / rotation (deg) errors.",
        (CAMBRIDGE,), False, ("SCR",), ("best", "second"), True),
    "indoor6": TableSpec(
        "indoor6", "Indoor6: percentage of queries within 5 cm / 5 deg.",
        (INDOOR6,), False, ("SCR",), ("best", "second"), True),
    "error_mask": TableSpec(
        "error_mask", "Error-guided masks against quantile thresholds of the reprojection error.",
        (CAMBRIDGE, INDOOR6), True, None, ("best",), False, scenes_as_rows=True),
    "ablation": TableSpec(
        "ablation", "Ablation: error-guided masks and confidence-based refinement.",
        (CAMBRIDGE_AVG, INDOOR6_AVG), True, None, ("best",), False),
    "prompts": TableSpec(
        "prompts", "Proportion tau of lowest-error cells used as point prompts.",
        (CAMBRIDGE_AVG, INDOOR6_AVG), True, None, ("best",), False),
}

#: Stored scene names (ACE-layout folder names, as ``scrbench prepare`` writes them) -> (block, column).
PAPER_SCENES: dict[str, tuple[str, str]] = {
    "KingsCollege": ("cambridge", "King's College"),
    "GreatCourt": ("cambridge", "Great Court"),
    "OldHospital": ("cambridge", "Old Hospital"),
    "ShopFacade": ("cambridge", "Shop Facade"),
    "StMarysChurch": ("cambridge", "St Mary's Church"),
    **{s: ("indoor6", s) for s in INDOOR6_SCENES},
}


def table_name(table: str) -> str:
    """The table's name as scrbench shows it; ``error-mask`` and ``error_mask`` are one table."""
    name = str(table).strip().replace("-", "_")
    if name not in TABLES:
        raise ScrbenchError(f"unknown table {table!r}; known: {', '.join(TABLES)}")
    return name


def get_spec(table: str) -> TableSpec:
    return TABLES[table_name(table)]


def decimals(metric: str) -> int:
    return DECIMALS.get(metric, DEFAULT_DECIMALS)


def round_printed(value: float, metric: str) -> float:
    """The value as printed (half-up on its shortest decimal form); non-finite values unchanged."""
    if not np.isfinite(value):
        return float(value)
    quantum = Decimal(1).scaleb(-decimals(metric))
    return float(Decimal(repr(float(value))).quantize(quantum, rounding=ROUND_HALF_UP))


def format_value(value: float | None, metric: str) -> str:
    """``12``, ``0.3``, ``86.0``; ``inf`` for an infinite median (most queries failed); '' when missing."""
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return ""
    value = float(value)
    if np.isinf(value):
        return "inf" if value > 0 else "-inf"
    return f"{round_printed(value, metric):.{decimals(metric)}f}"


@cache
def _read_reference(path: Path) -> pd.DataFrame:
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False)
    except (OSError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise DataError(path, f"cannot read reference table: {exc}") from None
    if list(df.columns) != REFERENCE_COLUMNS:
        raise DataError(path, f"reference table columns must be {','.join(REFERENCE_COLUMNS)}, got "
                              f"{','.join(df.columns)}")
    bad = ~df["mark"].isin(["best", "second", ""])
    if bad.any():
        raise DataError(path, f"line {int(np.argmax(bad.to_numpy())) + 2}: mark must be best, second or empty")
    values = pd.to_numeric(df["value"], errors="coerce")
    if values.isna().any():
        raise DataError(path, f"line {int(np.argmax(values.isna().to_numpy())) + 2}: value is not a number")
    return df


def load_reference(table: str, reference_dir: Path | str | None = None) -> pd.DataFrame:
    """The published rows of a table, as strings exactly as in the CSV (a copy)."""
    table = table_name(table)
    folder = Path(reference_dir) if reference_dir else Path(str(resources.files("scrbench.reference")))
    path = folder / f"{table}.csv"
    if not path.is_file():
        raise DataError(path, "reference table not found")
    df = _read_reference(path.resolve()).copy()
    wrong = df["table"] != table
    if wrong.any():
        raise DataError(path, f"line {int(np.argmax(wrong.to_numpy())) + 2}: table is "
                              f"{df['table'][wrong].iloc[0]!r}, expected {table!r}")
    return df
