"""Exports of the results store: the static HTML report (``write_html_report``, ``write_compare_html``,
``write_claims_html``) and the file exports (``write_suite_report``: tables as CSV + LaTeX and PNG plots;
``write_run_report``).

The names are resolved on first use (PEP 562): importing ``report.model`` (dates, figures of a run,
what ``history`` and ``runs`` print) must not load the plotting code, and with it matplotlib."""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {"write_run_report": "exports", "write_suite_report": "exports", "write_compare_html": "site",
          "write_html_report": "site", "write_claims_html": "site"}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
