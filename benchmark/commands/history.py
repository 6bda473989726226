"""``scrbench history``: one figure of every done run over time, with the code (commit or version) that
produced each run and the run's bootstrap interval; ``--out`` plots it (``benchmark/presentation/history.py``)."""

from __future__ import annotations

from pathlib import Path

import click

from scrbench.benchmark.commands.options import emit_json, existing_store, json_option, multi_option, store_option
from scrbench.benchmark.execution.scenes import stored_scene_names
from scrbench.files import check_output, save_figure


@click.command()
@multi_option("--method", "methods", metavar="METHOD", help="Only these methods")
@multi_option("--scene", "scenes", metavar="SCENE", help="Only these scenes (a scene spec or a stored name)")
@click.option("--figure", default="median_t_cm", show_default=True,
              help="A stored figure with an interval: median_t_cm, median_r_deg, localized_pct, recall_*_pct.")
@click.option("--suite", default=None, help="Only this suite's runs.")
@store_option()
@json_option()
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also plot it to this file (.png or .svg): a line per (method, scene), error bars the CIs.")
def history(methods: tuple[str, ...], scenes: tuple[str, ...], figure: str, suite: str | None, store: Path | None,
            as_json: bool, out: Path | None) -> None:
    """A figure over time and commits, with its CIs."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.presentation.history import history_figure, history_markdown, history_points, history_table
    from scrbench.benchmark.results.store import ResultStore

    path = existing_store(store)
    if out is not None:
        check_output(out, [path])  # before reading: never over the store, a FIFO or a device
    with ResultStore(path, migrate=False) as db:
        if scenes:  # specs as every command takes them, matched to the names the store shows
            scenes = tuple(stored_scene_names(scenes, known=set(db.runs()["scene"])))
        table = history_table(db, figure, methods=list(methods) or None, scenes=list(scenes) or None, suite=suite)
    if out is not None:
        click.echo(f"history: {save_figure(history_figure(table, figure), out)}", err=True)
    if as_json:
        emit_json({"figure": figure, "runs": table.to_dict(orient="records"),
                   "points": history_points(table).to_dict(orient="records")})
    else:
        click.echo(history_markdown(table, figure).rstrip("\n"))
