"""The paper's tables (Cambridge, Indoor6, error-mask, ablation, prompts) as CSV and LaTeX, built from
results/reference (published, "reported") and the results store ("measured")."""

from scrbench.benchmark.presentation.tables.build import WideTable, build_table, compute_marks, to_wide
from scrbench.benchmark.presentation.tables.export import write_store_tables, write_tables
from scrbench.benchmark.presentation.tables.reference import TABLES, TableSpec, load_reference
from scrbench.benchmark.presentation.tables.rows import TABLE_ROWS, register_table_row, row_label, table_methods

__all__ = [
    "TABLES",
    "TABLE_ROWS",
    "TableSpec",
    "WideTable",
    "build_table",
    "compute_marks",
    "load_reference",
    "register_table_row",
    "row_label",
    "table_methods",
    "to_wide",
    "write_store_tables",
    "write_tables",
]
