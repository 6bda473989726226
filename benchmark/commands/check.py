"""``scrbench check SCENE``: read a scene, decode every image, print a summary.

Exit status 0 when the scene is sound; 1 when it has problems (each printed as one line on
stderr, naming the file); 2 when SCENE is not a scene at all (the CLI's usage-error status).
"""

from __future__ import annotations

from pathlib import Path

import click

from scrbench import defaults
from scrbench.benchmark.commands.options import (
    data_root_option,
    emit_json,
    exit_with,
    json_option,
    quiet_option,
    store_option,
)
from scrbench.datasets.check import check_scene, format_summary
from scrbench.errors import one_line


@click.command()
@click.argument("scene", metavar="SCENE")
@data_root_option()
@store_option("Results database whose output folder holds generated scenes")
@json_option()
@quiet_option()
def check(scene: str, data_root: Path | None, store: Path | None, as_json: bool) -> None:
    """Read SCENE (a folder, a name under the data root, or synthetic:KIND[:SEED]), decode every image,
    print a summary; non-zero exit on any problem."""
    from scrbench.benchmark.execution.scenes import locate_scene

    path = locate_scene(scene, data_root, defaults.out_dir(None, store) / "scenes")
    result = check_scene(path)
    for problem in result.problems:
        click.echo(f"error: {one_line(problem)}", err=True)
    if as_json:
        emit_json({"ok": result.ok, "problems": [str(p) for p in result.problems], "summary": result.summary})
    elif result.summary is not None:
        click.echo("\n".join(format_summary(result.summary)))
    if not result.ok:
        exit_with(1)
