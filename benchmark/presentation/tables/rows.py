"""Which table row a stored run becomes: registry method name -> the row label the paper prints.

The mapping is by method, not suite, so the demo suite (every method on synthetic scenes) fills all
five tables. Each table has a registry of its rows (method name -> label, in the paper's order). A
method without a row anywhere (a plugin, or poses imported with ``scrbench score``) appears in the
two main comparison tables (``OPEN_TABLES``) under its own name; ``register_table_row`` gives it a
label or a place in another table. The reference rows (``REFERENCE_LABELS``) have a row in every
table, last, marked with ``REFERENCE_MARK``; the tables never rank them.
"""

from __future__ import annotations

from scrbench.errors import ScrbenchError
from scrbench.methods.catalog import QUANTILES, REFERENCE_METHODS
from scrbench.registry import Registry, caller_origin

#: The marker every reference row's label carries (and its footnote starts with); not the regime mark's
#: dagger (``results.regime.OUT_MARK``).
REFERENCE_MARK = "‡"
#: The reference rows (``methods.reference``): a row in every table, after the paper's.
REFERENCE_LABELS = {"retrieval": f"Retrieval{REFERENCE_MARK}",
                    "nearest-camera": f"Nearest camera (oracle){REFERENCE_MARK}"}
#: What each reference row is, for the tables' footnote and the report.
REFERENCE_NOTES = {
    "retrieval": "the pose of the most similar mapping image (pooled XFeat descriptor), no training",
    "nearest-camera": "an oracle: the mapping pose nearest the true query pose (it reads the ground truth)",
}
REFERENCE_FOOTNOTE = (f"{REFERENCE_MARK} Reference rows, never ranked: they learn nothing and say what a score is "
                      "worth on this scene")
assert tuple(REFERENCE_LABELS) == REFERENCE_METHODS == tuple(REFERENCE_NOTES)

_MAIN = {"ace": "ACE", "ace-quad": "ACE (quad.)", "egfs": "EGFS", "egfs-dual": "EGFS (dual)"}

_BUILTIN_ROWS: dict[str, dict[str, str]] = {
    "cambridge": dict(_MAIN),
    "indoor6": dict(_MAIN),
    # the second reading of the quantile baselines (EGFS with only the mask source replaced) has
    # columns of its own, shown where it ran; it has no row in the other tables (docs/methods.md)
    "error_mask": {**{f"quantile-q{q}": f"Q{q}" for q in QUANTILES},
                   **{f"quantile-conf-q{q}": f"Q{q}+conf" for q in QUANTILES}, "egfs": "EGFS masks"},
    "ablation": {
        "egfs-nomask-noconf": "masks=no,confidence=no",
        "egfs-mask-noconf": "masks=yes,confidence=no",
        "egfs-nomask-conf": "masks=no,confidence=yes",
        "egfs": "masks=yes,confidence=yes",
    },
    # tau = 10 % is EGFS's default, so `egfs` is that row (as the reference numbers show)
    "prompts": {"egfs-tau5": "tau=5", "egfs": "tau=10", "egfs-tau15": "tau=15", "egfs-tau20": "tau=20"},
}
for _rows in _BUILTIN_ROWS.values():
    _rows.update(REFERENCE_LABELS)

#: table -> (method name -> row label), in the paper's row order.
TABLE_ROWS: dict[str, Registry[str]] = {table: Registry(f"{table} table row") for table in _BUILTIN_ROWS}
for _table, _rows in _BUILTIN_ROWS.items():
    for _method, _label in _rows.items():
        TABLE_ROWS[_table].register(_method, _label)

#: Tables where methods without a row anywhere appear under their own name.
OPEN_TABLES = ("cambridge", "indoor6")


def is_reference_method(method: str) -> bool:
    """Whether ``method`` (a registry name) is one of the reference rows, which no table ranks."""
    return method in REFERENCE_LABELS


def reference_footnote(methods) -> str:
    """The footnote of a table holding the reference rows of ``methods`` (registry names)."""
    shown = [m for m in REFERENCE_LABELS if m in set(methods)]
    return REFERENCE_FOOTNOTE + ": " + "; ".join(f"{REFERENCE_LABELS[m].rstrip(REFERENCE_MARK)}, {REFERENCE_NOTES[m]}"
                                                 for m in shown)


def register_table_row(table: str, method: str, label: str) -> None:
    if table not in TABLE_ROWS:
        raise ScrbenchError(f"unknown table {table!r}; known: {', '.join(TABLE_ROWS)}")
    TABLE_ROWS[table].register(method, label, origin=caller_origin(1))


def table_methods(table: str) -> list[str]:
    """The methods with a row in ``table``, in the table's order."""
    return TABLE_ROWS[table].names() if table in TABLE_ROWS else []


def row_label(table: str, method: str) -> str | None:
    """The row a method's runs fill in ``table``, or None when it has no place there."""
    rows = TABLE_ROWS.get(table)
    if rows is not None and method in rows:
        return rows.get(method)
    if table in OPEN_TABLES and not any(method in r for r in TABLE_ROWS.values()):
        return method
    return None
