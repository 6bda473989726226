"""``scrbench score``: score poses estimated elsewhere against a scene's ground truth and store them as
a run of a named external method (formats: ACE poses file, camera-to-world CSV; see
``benchmark.external``)."""

from __future__ import annotations

import math
from pathlib import Path

import click

from scrbench import defaults
from scrbench.benchmark.commands.options import data_root_option, emit_json, json_option, store_option
from scrbench.benchmark.external import FORMATS

#: Printed first, in this order; ``--json`` holds every summary key.
SHOWN = ("n_queries", "localized_pct", "median_t_cm", "median_r_deg", "recall_10cm_5deg_pct",
         "recall_5cm_5deg_pct", "recall_2cm_2deg_pct", "recall_1cm_1deg_pct", "recall_25cm_2deg_pct",
         "recall_50cm_5deg_pct", "recall_5m_10deg_pct", "mean_query_s")


def _jsonable(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None  # JSON has no infinity/NaN: an all-failed median is null
    return value


@click.command()
@click.option("--scene", "scene_spec", required=True, metavar="SCENE",
              help="The scene whose query ground truth the poses are scored against: a folder (ACE layout), a "
                   "name under the data root, or synthetic:KIND[:SEED].")
@click.option("--poses", "poses_path", required=True, type=click.Path(path_type=Path),
              help="ACE poses file (name qw qx qy qz tx ty tz ..., world-to-camera) or CSV (camera-to-world).")
@click.option("--format", "fmt", type=click.Choice(FORMATS), default="auto", show_default=True)
@click.option("--method", default="external", show_default=True, help="Method name to store the run under.")
@click.option("--suite", default="external", show_default=True, help="Suite name to store the run under.")
@store_option()
@data_root_option()
@click.option("--no-store", is_flag=True, help="Only score and print; store nothing.")
@click.option("--allow-empty", is_flag=True,
              help="Accept a poses file without a single pose (stored as a run in which every query failed).")
@json_option()
def score(scene_spec: str, poses_path: Path, fmt: str, method: str, suite: str, store: Path | None,
          data_root: Path | None, no_store: bool, allow_empty: bool, as_json: bool) -> None:
    """Score and store poses estimated elsewhere (stored as an imported run: the tables show it only on
    request, as a row of its own)."""
    from scrbench.benchmark.external import score_poses, store_imported
    from scrbench.benchmark.scenes import locate_scene
    from scrbench.benchmark.store import ResultStore
    from scrbench.datasets.loader import load_scene
    from scrbench.names import check_name

    # names typed here follow the one rule of `run --name` and of plugins' method names
    check_name("method", method)
    check_name("suite", suite)
    scene = load_scene(locate_scene(scene_spec, data_root, defaults.out_dir(None, store) / "scenes"))
    imported = score_poses(scene, poses_path, fmt, allow_empty=allow_empty)
    n = len(imported.results)
    if imported.missing:
        click.echo(f"warning: {poses_path}: {len(imported.missing)} of {n} queries have no pose "
                   f"(first: {imported.missing[0]}); counted as failures", err=True)
    run_id = None
    if not no_store:
        with ResultStore(store or defaults.store_path()) as db:
            run_id = store_imported(db, scene, imported, method=method, suite=suite)
    summary = imported.summary
    if as_json:
        emit_json({"method": method, "scene": scene.name, "suite": suite, "run_id": run_id,
                   "n_missing": len(imported.missing), "format": imported.format,
                   **{k: _jsonable(v) for k, v in summary.items()}})
        return
    click.echo(f"{method} on {scene.name} ({imported.format} poses, {n} queries"
               + (f", {len(imported.missing)} missing" if imported.missing else "") + ")")
    for key in [k for k in SHOWN if k in summary] + sorted(set(summary) - set(SHOWN)):
        value = summary[key]
        text = str(value) if key == "n_queries" else f"{value:.4g}"
        click.echo(f"  {key:<22} {text}")
    if run_id is not None:
        click.echo(f"stored as run {run_id} (suite {suite}) in {defaults.store_path(store)}", err=True)
