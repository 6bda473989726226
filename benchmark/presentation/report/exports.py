"""The file exports of the store: the paper tables (CSV + LaTeX) and PNG plots, for a suite or a run.

The HTML report (``benchmark.presentation.report.site``) shows the same numbers and figures in pages; these files
are for papers and scripts.
"""

from __future__ import annotations

from pathlib import Path

from scrbench.benchmark.suites import KNOWN_TABLES, Suite, shown_suite_name
from scrbench.names import path_under


def write_suite_report(store_path: Path, suite: Suite | str, out: Path, tables: tuple[str, ...] | None = None,
                       plots: bool = True, selection=None) -> list[Path]:
    """``out/tables/<suite>/`` (CSV + LaTeX of the suite's tables that it has a measured row in, its rows
    beside the reported ones) and, with ``plots``, ``out/plots/<suite>/`` (cumulative error curves per
    scene, a trajectory per latest run and seed)."""
    # lazy: loads matplotlib ~1.9 s, pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.presentation.plots import write_scene_plots
    from scrbench.benchmark.presentation.tables import write_tables
    from scrbench.benchmark.results.store import ResultStore

    name = suite.name if isinstance(suite, Suite) else suite
    wanted = list(tables or (suite.tables if isinstance(suite, Suite) and suite.tables else KNOWN_TABLES))
    with ResultStore(store_path, migrate=False) as store:
        written = write_tables(path_under(out / "tables", shown_suite_name(name)), store, tables=wanted, suites=[name],
                               measured_only_tables=True, selection=selection)
        if plots:
            written += write_scene_plots(store, path_under(out / "plots", name), suites=[name])
    return written


def write_run_report(store_path: Path, run_id: int, out: Path) -> list[Path]:
    """The trajectory of one run and the cumulative error curves of its scene (PNG)."""
    # lazy: loads matplotlib ~1.9 s, pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.presentation.plots import (
        cumulative_filename,
        plot_cumulative_errors,
        plot_trajectory,
        trajectory_filename,
    )
    from scrbench.benchmark.results.store import ResultStore

    with ResultStore(store_path, migrate=False) as store:
        run = store.run(run_id)
        folder = out / "plots" / f"run{run_id}"
        return [plot_trajectory(store, run_id, folder / trajectory_filename(run["method"], run["scene"], run["seed"])),
                plot_cumulative_errors(store, run["scene"], folder / cumulative_filename(run["scene"]),
                                       suites=[run["suite"]])]
