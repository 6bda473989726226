"""Exports of the results store: the static HTML report (``write_html_report``, ``write_compare_html``)
and the file exports (``write_suite_report``: tables as CSV + LaTeX and PNG plots; ``write_run_report``)."""

from scrbench.benchmark.report.exports import write_run_report, write_suite_report
from scrbench.benchmark.report.site import write_claims_html, write_compare_html, write_html_report

__all__ = ["write_claims_html", "write_compare_html", "write_html_report", "write_run_report", "write_suite_report"]
