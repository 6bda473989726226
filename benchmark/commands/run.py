"""``scrbench run`` / ``scrbench demo``: plan a suite's jobs, skip what the store already holds, run the
rest, record each, then write the suite's tables and the HTML report (``<out>/report/index.html``)."""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import click

from scrbench import defaults
from scrbench.benchmark.commands.options import (
    data_root_option,
    device_option,
    exit_with,
    json_option,
    multi_option,
    out_option,
    quiet_option,
    store_option,
)
from scrbench.benchmark.execution.executors import execute
from scrbench.benchmark.execution.runner import plan_jobs, stops_suite
from scrbench.benchmark.perf.calibration import calibrate, load_average
from scrbench.benchmark.presentation.figures import collect, write_figures
from scrbench.benchmark.suites import (
    KNOWN_TABLES,
    Suite,
    dropped_overrides,
    load_suite,
    overrides_text,
    parse_seeds,
    parse_settings,
    with_overrides,
)
from scrbench.core_seconds import split_line, suite_split
from scrbench.files import ensure_folder


def _options(f):
    options = [
        multi_option("--scenes", "scenes", metavar="SPEC",
                     help="Scene specs replacing the suite's (synthetic:KIND, a path, or a name under the data root)"),
        multi_option("--methods", "methods", metavar="METHOD", help="Methods replacing the suite's"),
        click.option("--profile", default=None, help="Profile replacing the suite's (paper, cpu, quick)."),
        click.option("--seeds", type=int, default=None, help="Run seeds 0..N-1 instead of the suite's seeds."),
        click.option("--backbone", default=None,
                     help="Override the profile's backbone (ace, xfeat, auto, a plugin's); recorded with each run."),
        click.option("--expander", default=None,
                     help="Override the profile's EGFS mask expander (sam-onnx, segments, points, a plugin's); "
                          "recorded with each run."),
        multi_option("--set", "settings", metavar="FIELD=VALUE",
                     help="Override profile fields, common or a method family's (epochs=5, egfs.tau=0.2, a "
                          "plugin's <method>.<field>=...), each value a TOML value, else text; recorded with each "
                          "run like the suite's [profile_overrides]"),
        click.option("--name", "suite_rename", default=None,
                     help="Suite name to store the runs under (default: the suite's, or <suite>+custom-<hash> when "
                          "--scenes, --methods or --profile change it)."),
        store_option(),
        out_option(),
        data_root_option(),
        device_option("auto (default), cpu, cuda, cuda:1 ..."),
        click.option("--executor", type=click.Choice(["auto", "inprocess", "pool", "slurm", "submitit-local"]),
                     default="auto", show_default=True,
                     help="auto: a process pool of one single-threaded worker per usable CPU (affinity and "
                          "cgroup quota), in this process on one CPU or a GPU."),
        click.option("--jobs", "workers", type=click.IntRange(min=1), default=None,
                     help="Parallel jobs (default: one per usable CPU); 1 runs every job in this process."),
        click.option("--no-cache", is_flag=True,
                     help="Recompute per-image results (backbone features, segmentations) instead of reusing "
                          "OUT/cache."),
        click.option("--cold-times", is_flag=True,
                     help="Measure mapping times cold (the default of the paper profile): no cache, and stored "
                          "runs whose mapping time the cache shortened run again."),
        click.option("--slurm-partition", default=None), click.option("--slurm-gpus", type=int, default=None),
        click.option("--slurm-time", "slurm_time", type=int, default=None, help="Minutes per job."),
        json_option("Print one JSON list of job rows on stdout."),
        click.option("--no-report", is_flag=True, help="Skip writing the tables and the HTML report."),
        click.option("--record-figures", "record_figures", type=click.Path(dir_okay=False, path_type=Path),
                     default=None, help="Write the run's figures (wall time, peak memory, medians) to this JSON "
                                        "file, the one the README quotes (docs/figures.json)."),
        quiet_option(),
    ]
    for option in reversed(options):
        f = option(f)
    return f


def run_suite(suite_name: str | Path, scenes=(), methods=(), profile=None, seeds=None,
              backbone: str | None = None, expander: str | None = None, settings: tuple[str, ...] = (),
              store: Path | None = None, out: Path | None = None, data_root=None, device=None,
              executor: str = "auto", workers: int | None = None, slurm_partition=None, slurm_gpus=None,
              slurm_time=None, as_json: bool = False, no_report: bool = False, no_cache: bool = False,
              suite_rename: str | None = None, record_figures: Path | None = None,
              cold_times: bool = False) -> list[dict]:
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.results.store import open_for_writing

    started = time.perf_counter()
    machine = calibrate()  # the machine's speed and load as the run starts: what its times are read against
    base = load_suite(suite_name)
    chosen = {**parse_settings(settings, "--set"),
              **{k: v for k, v in (("backbone", backbone), ("mask_expander", expander)) if v}}
    # explicit choices of the user, like the suite's own [profile_overrides]
    suite = with_overrides(base, scenes=tuple(scenes), methods=tuple(methods), profile=profile,
                           seeds=None if seeds is None else parse_seeds(seeds, "--seeds"),
                           profile_overrides=chosen or None, name=suite_rename)
    store = defaults.store_path(store)
    out = defaults.out_dir(out, store)
    if store.exists():
        open_for_writing(store)  # fail early (one line) on a corrupt, newer or read-only database
    ensure_folder(out)
    # planned under the name the user gave, so a bad method or scene is reported against that suite
    jobs = plan_jobs(dataclasses.replace(suite, name=base.name), store, out, data_root=data_root, device=device)
    if suite.name != base.name:
        jobs = [dataclasses.replace(job, suite=suite.name) for job in jobs]
        click.echo(f"suite {base.name} with changes: runs are stored as suite {suite.name!r} ({suite.description}); "
                   f"read them with --suite {suite.name} (tables, claims; baseline check --store F --stored-suite "
                   f"{suite.name})", err=True)
    if no_cache:
        jobs = [dataclasses.replace(job, cache=False) for job in jobs]
    if cold_times:
        jobs = [dataclasses.replace(job, cold=True) for job in jobs]
    open_for_writing(store)  # created here once the suite is sound, not by racing workers
    click.echo(profile_line(base, suite), err=True)
    for note in dict.fromkeys(job.scene_note for job in jobs if job.scene_note):
        click.echo(note, err=True)
    slurm = dict(suite.slurm)
    slurm.update({k: v for k, v in (("partition", slurm_partition), ("gpus", slurm_gpus),
                                     ("time_min", slurm_time)) if v is not None})
    rows = execute(jobs, executor=executor, workers=workers, folder=out / "slurm", slurm=slurm,
                   desc=f"suite {suite.name}")
    _echo_cache(rows, out / "cache")
    _echo_core_seconds(rows)
    if any(stops_suite(r) for r in rows):
        no_report = True  # the store refused a write: report the job rows, not a half-true report
        click.echo("not writing the tables and the report: the results store refused a write", err=True)
    if not no_report:
        # lazy: loads matplotlib ~1.9 s, pandas ~1.3 s, jinja2 ~0.2 s (cold); not every user of this module needs it
        from scrbench.benchmark.presentation.report import write_html_report, write_suite_report

        # only the tables the run's methods have a row in (`--name demo --methods ace` rewrites no prompts table)
        written = write_suite_report(store, suite, out, tables=fed_tables(suite),
                                     plots=False)  # the plots are in the HTML report
        for path in written:
            click.echo(f"wrote {path}", err=True)
        click.echo(f"wrote {write_html_report(store, out / 'report')}", err=True)
    if as_json:
        click.echo(json.dumps(rows, indent=None, default=str))
    else:
        _print_rows(rows, table_recalls(store, rows, suite) if store.is_file() else {})
    wall_s = time.perf_counter() - started
    if record_figures is not None:
        path = write_figures(record_figures, collect(rows, suite, wall_s, machine=machine))
        click.echo(f"wrote {path}", err=True)
    click.echo(machine_line(wall_s, machine), err=True)
    return rows


def fed_tables(suite: Suite) -> tuple[str, ...]:
    """The suite's tables (all five when it names none) that one of its methods has a row in: what a
    run of it changes (``tables.rows.row_label``)."""
    # lazy: the tables package loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.presentation.tables.rows import row_label

    wanted = suite.tables or KNOWN_TABLES
    return tuple(t for t in wanted if any(row_label(t, m) is not None for m in suite.methods))


def profile_line(base: Suite, suite: Suite) -> str:
    """The line before a run that names its profile and every override it applies (the suite's and the
    command line's), and the suite's overrides it dropped because ``--profile`` chose another profile
    than the one they were tuned for: ``profile cpu, overrides: none (dropped suite demo's overrides
    tuned for quick: epochs=40, ...)``."""
    line = f"profile {suite.profile}, overrides: {overrides_text(suite.profile_overrides)}"
    dropped = dropped_overrides(base, suite)
    if dropped:
        line += (f" (dropped suite {base.name}'s overrides tuned for {base.profile}: {overrides_text(dropped)}; "
                 "a suite keeps them under another profile by listing them in overrides_for_every_profile)")
    return line


def machine_line(wall_s: float, machine: dict) -> str:
    """The closing line of a run: its wall time, the load it met and the machine's calibration, so a
    slower run than the README's says why (``run: 412 s; load average 6.1 at the start, 7.9 at the
    end; calibration 31 GFLOP/s (single-thread fp32 matmul)``)."""

    def load(value: float | None) -> str:
        return "unknown" if value is None else f"{value:.1f}"

    gflops = machine.get("calibration_gflops")
    return (f"run: {wall_s:.0f} s; load average {load(machine.get('load_average'))} at the start, "
            f"{load(load_average())} at the end; calibration "
            + ("not measured" if gflops is None else f"{gflops:.0f} GFLOP/s (single-thread fp32 matmul)"))


def _echo_cache(rows: list[dict], folder: Path) -> None:
    """One line: how often the jobs that ran found their per-image results in the cache."""
    counted = [r for r in rows if r.get("cache_hits") is not None]
    if counted:
        hits = sum(r["cache_hits"] for r in counted)
        misses = sum(r["cache_misses"] or 0 for r in counted)
        click.echo(f"cache: {hits} hits, {misses} misses over {len(counted)} job(s) ({folder})", err=True)


def _echo_core_seconds(rows: list[dict]) -> None:
    """One line: the core-seconds of the jobs that ran, split by phase (``scrbench.core_seconds``)."""
    splits = [r["core_seconds"] for r in rows if r.get("core_seconds")]
    if splits:
        click.echo(split_line(suite_split(splits), len(splits)), err=True)


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def table_recalls(store: Path, rows: list[dict], suite: Suite) -> dict[int, tuple[str, float | None]]:
    """Per stored run of ``rows``: the recall its suite's tables show for its scene (the suite's
    ``indoor_recall`` for a scene standing in for Indoor6, the paper's 5cm/5deg otherwise) as
    (threshold as printed, ``50cm/5deg``, its value in %), so the summary after a run reads as its
    tables do (docs/tables.md, "Which recall an indoor stand-in shows")."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.presentation.tables.placement import stand_in
    from scrbench.benchmark.results.store import ResultStore
    from scrbench.benchmark.scoring.thresholds import THRESHOLDS

    ids = [int(r["run_id"]) for r in rows if r.get("run_id") is not None]
    if not ids:
        return {}
    with ResultStore(store, readonly=True) as db:
        runs = db.runs(run_id=ids)
    out: dict[int, tuple[str, float | None]] = {}
    for run in runs.to_dict(orient="records"):
        indoor = stand_in(str(run["scene"]), str(run["dataset"])) == ("indoor6",)
        threshold = THRESHOLDS.get(suite.indoor_recall if indoor and suite.indoor_recall else "5cm_5deg")
        value = run.get(threshold.column)
        shown = f"{threshold.t_m * 100:g}cm/{threshold.r_deg:g}deg" if threshold.t_m < 1 else \
            f"{threshold.t_m:g}m/{threshold.r_deg:g}deg"
        out[int(run["run_id"])] = (shown, None if value is None or value != value else float(value))
    return out


def _print_rows(rows: list[dict], recalls: dict[int, tuple[str, float | None]] | None = None) -> None:
    """The summary after a run, one line per job: its medians, the recall its tables show for its
    scene and at which threshold (``table_recalls``; 5cm/5deg where the run is not stored), its
    mapping time and size."""
    recalls = recalls or {}
    wide = max([22, *(len(str(r["scene"])) for r in rows)])  # a scene's name may carry its fields
    header = f"{'method':<20} {'scene':<{wide}} {'seed':>4} {'status':<7} {'t cm':>8} {'r deg':>7} " \
             f"{'recall %':>8} {'at':<10} {'map s':>7} {'MiB':>6}"
    click.echo(header)
    for r in rows:
        at, recall = recalls.get(r.get("run_id") or -1, ("5cm/5deg", r.get("recall_5cm_5deg_pct")))
        click.echo(f"{r['method']:<20} {r['scene']:<{wide}} {r['seed']:>4} {r['status']:<7} "
                   f"{_fmt(r.get('median_t_cm'), '.1f'):>8} {_fmt(r.get('median_r_deg'), '.2f'):>7} "
                   f"{_fmt(recall, '.1f'):>8} {at:<10} {_fmt(r.get('mapping_s'), '.1f'):>7} "
                   f"{_fmt(r.get('size_mib'), '.2f'):>6}")
        if r.get("error"):
            click.echo(f"    {'failed' if r['status'] == 'failed' else 'not run'}: {r['error']}")
        if r.get("note"):
            click.echo(f"    note: {r['note']}")


def _finish(rows: list[dict]) -> None:
    failed = sum(r["status"] == "failed" for r in rows)
    if failed:
        click.echo(f"{failed} of {len(rows)} job(s) failed", err=True)
    skipped = sum(r["status"] == "skipped" for r in rows)
    if skipped:
        click.echo(f"stopped the suite: {skipped} job(s) not run because the results store refused a write "
                   "(see above); fix the store and rerun: finished jobs are cached", err=True)
        failed = max(failed, 1)
    sys.stdout.flush()
    exit_with(min(failed, 125))


@click.command()
@click.option("--suite", "suite_name", default="demo", show_default=True,
              help="Built-in suite name or a suite file (TOML/YAML).")
@_options
def run(suite_name: str, **kwargs) -> None:
    """Run a suite: plan method x scene x seed, skip stored jobs, run the rest, write tables and the report.

    Exit status: the number of failed jobs (0 when all succeeded)."""
    _finish(run_suite(suite_name, **kwargs))


@click.command()
@_options
def demo(**kwargs) -> None:
    """The embedded default: every method of the paper's tables on two synthetic scenes, on a CPU (the time
    one run took is in the README, from docs/figures.json)."""
    _finish(run_suite("demo", **kwargs))
