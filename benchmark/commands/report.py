"""``scrbench report [RUN_OR_SUITE] [--html [OUT]]``: the HTML report, or tables and plots, of what the
store holds."""

from __future__ import annotations

from pathlib import Path

import click

from scrbench import defaults
from scrbench.benchmark.commands.options import (
    emit_json,
    existing_store,
    json_option,
    out_option,
    run_id_spec,
    run_selection,
    selection_options,
    store_option,
    wrote,
)
from scrbench.benchmark.suites import suite_key
from scrbench.errors import ScrbenchError


@click.command()
@click.argument("target", required=False)
@store_option()
@out_option()
@click.option("--html", "html", metavar="FOLDER", is_flag=False, flag_value="", default=None,
              help="Write the HTML report into FOLDER (a bare --html: OUT/report).")
@click.option("--show-paths", is_flag=True,
              help="Show absolute paths (store, scenes, poses files) and host names in the HTML (hidden by default: "
                   "a report is made to be shared).")
@selection_options()
@json_option()
def report(target: str | None, store: Path | None, out: Path | None, html: str | None, as_json: bool,
           show_paths: bool, methods: tuple[str, ...], scenes: tuple[str, ...]) -> None:
    """With --html: a static site of the store (only suite TARGET's runs, if given; a run id TARGET
    prints its page). Without: TARGET is a run id (plots of that run) or a suite name (its tables and
    plots), as CSV, LaTeX and PNG files under --out."""
    # lazy: loads matplotlib ~1.9 s, pandas ~1.3 s, jinja2 ~0.2 s (cold); not every user of this module needs it
    from scrbench.benchmark.presentation.report import write_html_report, write_run_report, write_suite_report
    from scrbench.benchmark.results.store import ResultStore

    store = existing_store(store)
    out = defaults.out_dir(out, store)
    selection = None
    if methods or scenes:
        with ResultStore(store, migrate=False) as db:
            selection = run_selection(db, methods, scenes)
    if target is not None:
        run_id_spec(target)
        with ResultStore(store, migrate=False) as db:
            if target.isdigit() and db.runs(run_id=int(target)).empty:
                raise ScrbenchError(f"{store}: no run with id {target}")
            if not target.isdigit():
                stored = sorted({s for s in db.runs()["suite"] if suite_key(s) == suite_key(target)})
                if not stored:
                    raise ScrbenchError(f"{store}: no runs of suite {target!r} (see `scrbench runs`)")
                target = stored[0]
    if html is not None:
        folder = Path(html) if html else out / "report"
        suites = [target] if target is not None and not target.isdigit() else None
        index = write_html_report(store, folder, suites=suites, show_paths=show_paths, selection=selection)
        page = folder / f"run-{int(target)}.html" if target is not None and target.isdigit() else index
        if not page.is_file():
            raise ScrbenchError(f"run {target} has no page in the report (only latest and failed runs get one); "
                                f"see {index}")
        if as_json:
            emit_json({"index": str(index), "page": str(page)})
        else:
            wrote([page])
        return
    if target is None:
        raise click.UsageError("give a run id or a suite name, or --html for the whole store")
    if target.isdigit() and selection:
        raise click.UsageError("--methods and --scenes choose among a suite's runs, not within one run")
    written = write_run_report(store, int(target), out) if target.isdigit() else write_suite_report(
        store, target, out, selection=selection)
    if as_json:
        emit_json({"written": [str(p) for p in written]})
    else:
        wrote(written)
