"""``scrbench compare BASE NEW``: regressions between two stores, or two suites / runs of one store.

- ``scrbench compare base.sqlite new.sqlite``: every done run of each file, matched on (method, scene);
- ``scrbench compare --store F SUITE_A SUITE_B``: two suites of one store;
- ``scrbench compare --store F 12 17``: two runs (by id) of one store, compared with each other.

Accuracy figures are judged by a bootstrap interval of the difference and a tolerance, so noise is
not a regression (how to read the verdicts: docs/compare.md). Exit status 1 when anything regressed
(or a method/scene of BASE is missing or failed in NEW), and with ``--fail-inconclusive`` also when a
judged row is inconclusive; 0 otherwise; markdown on stdout, or one JSON object with ``--json``.
"""

from __future__ import annotations

from pathlib import Path

import click

from scrbench.benchmark.commands.options import (
    FiniteFloatRange,
    bootstrap_options,
    exit_with,
    json_option,
    multi_option,
    run_id_spec,
    store_option,
)

#: A tolerance: a finite number >= 0 (``inf`` would pass every regression, ``nan`` judge nothing).
_TOLERANCE = FiniteFloatRange(min=0)
#: A ratio tolerance: a finite factor >= 1.
_RATIO = FiniteFloatRange(min=1)


@click.command()
@click.argument("base")
@click.argument("new")
@store_option("Compare two suites or run ids inside this store instead of two store files.", default_note=None)
@click.option("--suite", default=None, help="Two-store mode: only this suite's runs on both sides.")
@multi_option("--method", "methods", metavar="METHOD", help="Only these methods")
@bootstrap_options("the difference's confidence interval", "(method, scene)")
@click.option("--tol-median", type=_TOLERANCE, default=0.10, show_default=True,
              help="Medians (t and r): allowed change as a fraction of BASE's median.")
@click.option("--tol-t-cm", type=_TOLERANCE, default=0.1, show_default=True,
              help="Median translation: the tolerance is never below this many cm.")
@click.option("--tol-r-deg", type=_TOLERANCE, default=0.02, show_default=True,
              help="Median rotation: the tolerance is never below this many degrees.")
@click.option("--tol-recall-pct", type=_TOLERANCE, default=2.0, show_default=True,
              help="Recalls and localized share: percentage points.")
@click.option("--tol-time-ratio", type=_RATIO, default=1.5, show_default=True,
              help="Times and throughputs (same host only) and within-run ratios: allowed factor.")
@click.option("--tol-size-ratio", type=_RATIO, default=1.01, show_default=True, help="Model size factor.")
@click.option("--no-timing", is_flag=True, help="Show times and ratios but do not judge them.")
@click.option("--changes-only", is_flag=True, help="Markdown: list only rows that are not ok (or unjudged).")
@click.option("--fail-inconclusive", is_flag=True,
              help="Exit 1 also when a judged row is inconclusive (default: exit 0; the headline says it).")
@json_option("Print one JSON object instead of markdown.")
@click.option("--html", "html", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Also write OUT/compare.html (regressions highlighted); OUT may be a report folder.")
@click.option("--host-label", default=None, metavar="LABEL",
              help="A name for the machine the page shows where a time's basis names it (default: none; the page "
                   "never shows the host name, being made to be shared).")
def compare(base: str, new: str, store: Path | None, suite: str | None, methods: tuple[str, ...],
            confidence: float, resamples: int, bootstrap_seed: int, tol_median: float, tol_t_cm: float,
            tol_r_deg: float, tol_recall_pct: float, tol_time_ratio: float, tol_size_ratio: float,
            no_timing: bool, changes_only: bool, fail_inconclusive: bool, as_json: bool, html: Path | None,
            host_label: str | None) -> None:
    """Compare two stores or runs; exit 1 on regressions."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.results.compare import compare_in_store, compare_stores, default_rules

    if store is not None:  # two run ids or suites of one store: an id SQLite cannot hold is refused here
        base, new = run_id_spec(base, "BASE run id"), run_id_spec(new, "NEW run id")
    rules = default_rules(tol_median=tol_median, tol_t_cm=tol_t_cm, tol_r_deg=tol_r_deg,
                          tol_recall_pct=tol_recall_pct, tol_time_ratio=tol_time_ratio,
                          tol_size_ratio=tol_size_ratio, timing=not no_timing)
    if store is not None:
        result = compare_in_store(store, base, new, rules, methods=list(methods) or None, level=confidence,
                                  n_resamples=resamples, seed=bootstrap_seed)
    else:
        result = compare_stores(base, new, rules, suite=suite, methods=list(methods) or None,
                                level=confidence, n_resamples=resamples, seed=bootstrap_seed)
    if html is not None:
        # lazy: loads matplotlib ~1.9 s, pandas ~1.3 s, jinja2 ~0.2 s (cold); not every user of this module needs it
        from scrbench.benchmark.presentation.report import write_compare_html

        click.echo(f"wrote {write_compare_html(result, html, host_label=host_label)}", err=True)
    click.echo(result.to_json() if as_json else result.to_markdown(only_changes=changes_only).rstrip("\n"))
    exit_with(result.exit_status(fail_inconclusive))
