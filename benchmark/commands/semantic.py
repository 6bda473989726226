"""``scrbench semantic``: break a stored run's query predictions down by semantic label, with the run's
own model (the one its tables' numbers come from), and store the breakdown next to that model."""

from __future__ import annotations

from pathlib import Path

import click

from scrbench import defaults
from scrbench.benchmark.commands.options import (
    RUN_ID,
    data_root_option,
    device_option,
    emit_json,
    existing_store,
    json_option,
    out_option,
    quiet_option,
    store_option,
    wrote,
)
from scrbench.benchmark.execution.scenes import stored_scene_names
from scrbench.benchmark.suites import suite_key
from scrbench.errors import ScrbenchError


def _pick_run(db, method: str | None, scene: str | None, suite: str | None, seed: int | None,
              run_id: int | None, data_root: Path | None):
    """The stored run to analyse: ``run_id``, else the latest done run of (method, scene[, suite, seed])."""

    if run_id is not None:
        run = db.run(run_id)
        if run["status"] != "done":
            raise ScrbenchError(f"{db.path}: run {run_id} failed; it has no model to analyse")
        return run
    if not method or not scene:
        raise click.UsageError("give --method and --scene (or --run ID)")
    everything = db.runs(status="done")
    names = stored_scene_names([scene], known=set(everything["scene"]), root=data_root)
    runs = db.latest_runs(scored=True, method=method, scene=names)
    if suite is not None:
        runs = runs[[suite_key(s) == suite_key(suite) for s in runs["suite"]]]
    if seed is not None:
        runs = runs[runs["seed"] == seed]
    if runs.empty:
        where = f"{method} on {names[0]}" + (f" in suite {suite}" if suite else "") + \
            (f" with seed {seed}" if seed is not None else "")
        raise ScrbenchError(f"{db.path}: no stored run of {where}; run it first, e.g. `scrbench run --methods "
                            f"{method} --scenes {scene} --store {db.path}`")
    return runs.sort_values(["finished_at", "run_id"]).iloc[-1]


@click.command()
@click.option("--method", "method_name", default=None, help="Registered method name, e.g. ace.")
@click.option("--scene", "scene_spec", default=None,
              help="The scene: its stored name or any scene spec (synthetic:outdoor, a path, a name under the data "
                   "root).")
@click.option("--suite", default=None, help="Only runs of this suite (default: the latest run of any suite).")
@click.option("--seed", type=int, default=None, help="Only the run of this seed (default: the latest run).")
@click.option("--run", "run_id", type=RUN_ID, default=None, help="The stored run (by id) instead of --method/--scene.")
@store_option()
@out_option("Folder the run's models are under (its models/)")
@data_root_option()
@device_option()
@click.option("--threshold", type=float, default=10.0, show_default=True, help="Inlier threshold (px).")
@json_option()
@quiet_option()
def semantic(method_name: str | None, scene_spec: str | None, suite: str | None, seed: int | None,
             run_id: int | None, store: Path | None, out: Path | None, data_root: Path | None, device: str | None,
             threshold: float, as_json: bool) -> None:
    """Median reprojection error and inlier ratio per semantic label class of a stored run's own model
    (CSV + bar chart, written next to the model)."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.presentation.semantic import BREAKDOWN_CSV, BREAKDOWN_PNG, analyse_run
    from scrbench.benchmark.results.store import ResultStore

    path = existing_store(store)
    with ResultStore(path, migrate=False) as db:
        run = _pick_run(db, method_name, scene_spec, suite, seed, run_id, data_root)
    table, folder = analyse_run(run, defaults.out_dir(out, path), threshold, device)
    written = [folder / BREAKDOWN_CSV, folder / BREAKDOWN_PNG]
    if as_json:
        emit_json({"run_id": int(run["run_id"]), "suite": run["suite"], "method": run["method"],
                   "scene": run["scene"], "seed": int(run["seed"]), "model": str(folder), "threshold_px": threshold,
                   "labels": table.drop(columns="threshold_px").to_dict("records"),
                   "written": [str(p) for p in written]})
        return
    click.echo(f"{run['method']} on {run['scene']}, seed {int(run['seed'])} (run {int(run['run_id'])}, suite "
               f"{run['suite']}), inliers below {threshold:g} px:", err=True)
    click.echo(table.drop(columns="threshold_px").to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    wrote(written)
