"""``scrbench score``: score poses estimated elsewhere against a scene's ground truth and store them as
a run of a named external method (formats: ACE poses file, camera-to-world CSV; see
``benchmark.results.external``).

Many files in one call: ``--poses`` repeats and takes folders, ``--method-from '{scene}_{method}.txt'``
names each file's method (and scene, among the ``--scene`` values) from its file name. Each scene is
read once for all its files. A file that fails (a bad line, a name of no frame, a pattern it does not
match) prints one line naming it and stores nothing; the others are still scored and stored, and the
exit status is the number of files that failed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import click

from scrbench import defaults
from scrbench.benchmark.commands.options import (
    data_root_option,
    emit_json,
    exit_with,
    json_option,
    multi_option,
    store_option,
)
from scrbench.benchmark.execution.scenes import locate_scene
from scrbench.benchmark.results.external import (
    FORMATS,
    DcreOptions,
    NamePattern,
    scene_fingerprint_of,
    scene_indexes,
    score_poses,
    store_imported,
)
from scrbench.benchmark.results.store import ResultStore, StoreError, open_for_writing
from scrbench.datasets.loader import load_scene
from scrbench.errors import DataError, ScrbenchError, one_line
from scrbench.jsonsafe import figure_value
from scrbench.names import check_name

#: Printed first, in this order; ``--json`` holds every summary key.
SHOWN = ("n_queries", "localized_pct", "median_t_cm", "median_r_deg", "recall_10cm_5deg_pct",
         "recall_5cm_5deg_pct", "recall_2cm_2deg_pct", "recall_1cm_1deg_pct", "recall_25cm_2deg_pct",
         "recall_50cm_5deg_pct", "recall_5m_10deg_pct", "mean_query_s")




@dataclass
class _Job:
    """One poses file to score: which scene and method it is for (None: it failed before scoring)."""

    path: Path
    scene: str | None = None
    method: str | None = None
    error: str | None = None


def _expand(poses: tuple[Path, ...], pattern, aliases: dict[str, str], method: str | None) -> list[_Job]:
    """The files to score: each ``--poses`` file, and every file of a ``--poses`` folder that the pattern
    matches (in name order); each with its scene and method, or the one-line reason it cannot be."""

    jobs: list[_Job] = []
    for given in poses:
        if given.is_dir():
            files = sorted(p for p in given.iterdir() if p.is_file() and not p.name.startswith("."))
            if pattern is None:
                raise DataError(given, "a folder of poses files needs --method-from PATTERN (e.g. "
                                       "'{scene}_{method}.txt') to name each file's method")
            matched = [p for p in files if pattern.match(p.name, aliases) is not None]
            if not matched:
                raise DataError(given, f"no file matches --method-from {pattern.pattern!r} for scene(s) "
                                       f"{', '.join(sorted(set(aliases.values())))}")
            files = matched
        else:
            files = [given]
        for path in files:
            if pattern is None:
                jobs.append(_Job(path, next(iter(aliases.values())), method))
                continue
            hit = pattern.match(path.name, aliases)
            if hit is None:
                jobs.append(_Job(path, error=f"{path}: file name does not match --method-from "
                                             f"{pattern.pattern!r} (for scene(s) "
                                             f"{', '.join(sorted(set(aliases.values())))})"))
                continue
            scene_key, name = hit
            jobs.append(_Job(path, scene_key or next(iter(aliases.values())), name))
    return jobs


def _refuse_clashes(jobs: list[_Job]) -> list[_Job]:
    """The jobs, each file once, and every file whose (scene, method) another file of this call also
    names given a one-line error instead: the two would be stored as two runs of one (method, scene,
    seed), of which the tables show one."""
    out: list[_Job] = []
    seen: set[Path] = set()
    by_key: dict[tuple[str, str], list[_Job]] = {}
    for job in jobs:
        resolved = job.path.resolve()
        if resolved in seen:  # the same file twice (given, and matched in its folder): scored once
            continue
        seen.add(resolved)
        out.append(job)
        if job.error is None and job.scene is not None and job.method is not None:
            by_key.setdefault((job.scene, job.method), []).append(job)
    for (scene, method), clash in by_key.items():
        if len(clash) < 2:
            continue
        for job in clash:
            others = ", ".join(str(o.path) for o in clash if o is not job)
            job.error = (f"{job.path}: method {method!r} on scene {scene!r} also comes from {others}; one method "
                         "and scene take one file per call (name the files apart, e.g. with --method-from)")
    return out


@click.command()
@multi_option("--scene", "scene_specs", required=True, metavar="SCENE",
              help="The scene whose query ground truth the poses are scored against: a folder (ACE layout), a "
                   "name under the data root, or synthetic:KIND[:SEED]; several for files of several scenes "
                   "(with {scene} in --method-from)")
@click.option("--poses", "poses_paths", required=True, multiple=True, type=click.Path(path_type=Path),
              help="ACE poses file (name qw qx qy qz tx ty tz ..., world-to-camera) or CSV (camera-to-world); "
                   "repeat it, or give a folder (every file --method-from matches).")
@click.option("--method-from", "method_from", metavar="PATTERN",
              help="Take each file's method (and scene) from its name, e.g. '{scene}_{method}.txt'.")
@click.option("--format", "fmt", type=click.Choice(FORMATS), default="auto", show_default=True)
@click.option("--method", default=None, help="Method name to store the run under (one file; default external).")
@click.option("--suite", default="external", show_default=True, help="Suite name to store the runs under.")
@store_option()
@data_root_option()
@click.option("--no-store", is_flag=True, help="Only score and print; store nothing.")
@click.option("--allow-empty", is_flag=True,
              help="Accept a poses file without a single pose (stored as a run in which every query failed).")
@click.option("--dcre", "with_dcre", is_flag=True,
              help="Also the dense correspondence reprojection error per query (needs the scene's depth maps) and "
                   "its recall and medians.")
@click.option("--dcre-threshold", type=click.FloatRange(min=0, min_open=True), default=10.0, show_default=True,
              metavar="PX", help="DCRE recall threshold in px of a 640 px wide image (scaled with the width).")
@click.option("--dcre-stride", type=click.IntRange(min=1), default=1, show_default=True,
              help="DCRE from every N-th depth pixel in each direction (faster; the max can only be lower).")
@json_option()
def score(scene_specs: tuple[str, ...], poses_paths: tuple[Path, ...], method_from: str | None, fmt: str,
          method: str | None, suite: str, store: Path | None, data_root: Path | None, no_store: bool,
          allow_empty: bool, with_dcre: bool, dcre_threshold: float, dcre_stride: int, as_json: bool) -> None:
    """Score and store poses estimated elsewhere (stored as imported runs: the tables show them only on
    request, as rows of their own). Exit status: the number of files that failed, at most 125 (as `run`)."""

    # names typed here (or read off file names) follow the one rule of `run --name` and of plugins
    check_name("suite", suite)
    pattern = NamePattern(method_from) if method_from else None
    if pattern is not None and method is not None:
        raise ScrbenchError("give --method (one file) or --method-from (names from the files), not both")
    folders = [p for p in poses_paths if p.is_dir()]
    if pattern is None and folders:
        raise DataError(folders[0], "a folder of poses files needs --method-from PATTERN (e.g. "
                                    "'{scene}_{method}.txt') to name each file's method")
    if pattern is None and len(poses_paths) > 1:
        raise ScrbenchError("several poses files need --method-from PATTERN (e.g. '{scene}_{method}.txt') to "
                            "name each file's method")
    if pattern is not None and not pattern.has_scene and len(scene_specs) > 1:
        raise ScrbenchError("several --scene values need {scene} in --method-from to tell the files apart")
    if pattern is None and len(scene_specs) > 1:
        raise ScrbenchError("several --scene values need --method-from with {scene}")
    method = method or "external"
    check_name("method", method)

    scenes_dir = defaults.out_dir(None, store) / "scenes"
    scenes = {}
    given: dict[str, tuple[str, str]] = {}  # scene name -> (the --scene value, what it is) of the first
    aliases: dict[str, str] = {}
    for spec in scene_specs:  # each scene read once, for all its files
        scene = load_scene(locate_scene(spec, data_root, scenes_dir))
        identity = str(Path(scene.root).resolve()) if scene.root is not None else spec
        if scene.name in given and given[scene.name][1] != identity:
            # the second would replace the first, and its files be scored against the wrong ground truth
            raise ScrbenchError(f"--scene {spec!r} and --scene {given[scene.name][0]!r} are two scenes named "
                                f"{scene.name!r}; score them in separate calls (or rename one in its scene.json)")
        given.setdefault(scene.name, (spec, identity))
        scenes[scene.name] = scene
        for alias in (scene.name, scene.metadata.get("dataset_scene")):
            if isinstance(alias, str) and alias:
                aliases.setdefault(alias, scene.name)
    jobs = _refuse_clashes(_expand(poses_paths, pattern, aliases, method))
    dcre = DcreOptions(dcre_threshold, dcre_stride) if with_dcre else None
    indexes, fingerprints = {}, {}
    results, failures = [], []
    if not no_store:  # a store that cannot take runs is one line before any file is read
        open_for_writing(store or defaults.store_path())
    db = None if no_store else ResultStore(store or defaults.store_path())
    try:
        for job in jobs:
            try:
                if job.error is not None:
                    raise ScrbenchError(job.error)
                assert job.scene is not None and job.method is not None
                check_name("method", job.method)
                scene = scenes[job.scene]
                if scene.name not in indexes:
                    indexes[scene.name] = scene_indexes(scene)
                imported = score_poses(scene, job.path, fmt, allow_empty=allow_empty, indexes=indexes[scene.name],
                                       dcre=dcre)
                if db is not None and scene.name not in fingerprints:  # once per scene, not per file
                    fingerprints[scene.name] = scene_fingerprint_of(scene)
                run_id = None if db is None else store_imported(db, scene, imported, method=job.method,
                                                                 suite=suite, fingerprint=fingerprints.get(scene.name))
            except StoreError:
                raise  # the store, not this file, is the problem: every other file would fail the same way
            except ScrbenchError as exc:  # this file only: nothing of it is stored, the others go on
                if click.get_current_context().find_root().obj.get("debug"):
                    raise
                failures.append({"file": str(job.path), "error": one_line(str(exc))})
                click.echo(f"error: {one_line(str(exc))}", err=True)
                continue
            results.append((job, scene, imported, run_id))
            if imported.missing:
                click.echo(f"warning: {job.path}: {len(imported.missing)} of {len(imported.results)} queries have "
                           f"no pose (first: {imported.missing[0]}); counted as failures", err=True)
    finally:
        if db is not None:
            db.close()
    _show(results, failures, suite, store, as_json, single=pattern is None)
    if failures:
        exit_with(min(len(failures), 125))  # as `run`: 126 and above mean other things to a shell


def _show(results, failures, suite: str, store: Path | None, as_json: bool, single: bool) -> None:
    """The figures of each scored file: one JSON document (one file: its figures; several: a list and
    the failures) or a block per file; the stored run ids on stderr."""
    documents = [{"method": job.method, "scene": scene.name, "suite": suite, "run_id": run_id,
                  "poses": str(job.path), "n_missing": len(imported.missing), "format": imported.format,
                  **{k: figure_value(v) for k, v in imported.summary.items()}}
                 for job, scene, imported, run_id in results]
    if as_json:
        if single and documents and not failures:
            documents[0].pop("poses")
            emit_json(documents[0])
        else:
            emit_json({"runs": documents, "failures": failures})
        return
    for job, scene, imported, run_id in results:
        n = len(imported.results)
        summary = imported.summary
        click.echo(f"{job.method} on {scene.name} ({imported.format} poses, {n} queries"
                   + (f", {len(imported.missing)} missing" if imported.missing else "") + ")")
        for key in [k for k in SHOWN if k in summary] + sorted(set(summary) - set(SHOWN)):
            value = summary[key]
            text = str(value) if key == "n_queries" else f"{value:.4g}"
            click.echo(f"  {key:<22} {text}")
        if run_id is not None:
            click.echo(f"stored as run {run_id} (suite {suite}) in {defaults.store_path(store)}", err=True)
    if len(results) + len(failures) > 1:
        click.echo(f"scored {len(results)} file(s), {len(failures)} failed", err=True)
