"""``scrbench baseline``: a suite's committed baseline (``results/baselines/<suite>.json``) and the
regression gate against it (docs/compare.md).

- ``scrbench baseline update --reason "..."``: run the suite into a fresh temporary store (or read its
  runs from ``--store``) and write the baseline, recording the reason, date, version and commit;
- ``scrbench baseline check``: run the suite into a fresh temporary store (or read ``--store``) and
  compare it with the baseline; exit 1 on a regression. ``tox -e regress`` runs this for the ``ci`` suite.

A scene the suite names that is not present here (the real ``kitti:seq1`` without ``$SCRBENCH_KITTI``)
is left out, and the output says so: the check then gates the other scenes alone.
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import click

from scrbench import defaults
from scrbench.benchmark.commands.options import data_root_option, exit_with, json_option, multi_option, store_option
from scrbench.benchmark.execution.executors import execute
from scrbench.benchmark.execution.runner import plan_jobs
from scrbench.benchmark.execution.scenes import scene_available
from scrbench.benchmark.suites import CUSTOM_MARK, load_suite
from scrbench.errors import ScrbenchError
from scrbench.files import check_output
from scrbench.version import __version__

DEFAULT_SUITE = "ci"
#: The gate's confidence level: it judges about 40 figures at once, and at 0.95 two sets of random draws
#: of unchanged code failed it in a quarter of the trials (docs/compare.md, "The regression gate").
GATE_LEVEL = 0.99


def _suite_option(f):
    return click.option("--suite", "suite_name", default=DEFAULT_SUITE, show_default=True,
                        help="Built-in suite name or a suite file.")(f)


def _file_option(f):
    return click.option("--file", "baseline_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
                        help="The baseline file (default: results/baselines/<suite>.json).")(f)


def _common(f):
    options = [
        _suite_option, _file_option,
        store_option("Read the suite's runs from this store instead of running it into a fresh temporary one.",
                     default_note=None),
        click.option("--keep", type=click.Path(file_okay=False, path_type=Path), default=None,
                     help="Run into this folder (store, models, scenes) and keep it, instead of a temporary one."),
        click.option("--jobs", "workers", type=click.IntRange(min=1), default=2, show_default=True,
                     help="Parallel jobs (a local process pool when > 1); each job runs on one core."),
        data_root_option(),
    ]
    for option in reversed(options):
        f = option(f)
    return f


def _present(suite, data_root):
    """The suite with only the scenes present here, and the specs of those that are not."""

    absent = [spec for spec in suite.scenes if not scene_available(spec, data_root)]
    if absent and len(absent) == len(suite.scenes):
        raise ScrbenchError(f"suite {suite.name!r}: none of its scenes is present ({', '.join(absent)})")
    return dataclasses.replace(suite, scenes=tuple(s for s in suite.scenes if s not in absent)), absent


def _run_into(suite, folder: Path, data_root, workers: int) -> Path:
    """Run ``suite`` into ``folder/store.sqlite`` (models and generated scenes under ``folder``), every
    job on one torch thread: a job's numbers then depend neither on ``--jobs`` nor on the machine's
    core count (the thread count changes how reductions add up, and so the random draws of training)."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch


    store = folder / "store.sqlite"
    jobs = plan_jobs(suite, store, folder, data_root=data_root)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rows = execute(jobs, executor="pool" if workers > 1 else "inprocess", workers=workers,
                       folder=folder / "slurm", desc=f"suite {suite.name}", threads=1)
    finally:
        torch.set_num_threads(threads)
    failed = [r for r in rows if r["status"] == "failed"]
    for r in failed:
        click.echo(f"failed: {r['method']} @ {r['scene']} seed {r['seed']}: {r.get('error')}", err=True)
    return store


def _say_absent(absent: list[str], suite) -> None:

    for spec in absent:
        hint = f" (set {defaults.KITTI_ENV} to its folder)" if spec.startswith("kitti:") else ""
        click.echo(f"note: scene {spec} is not present here{hint}; suite {suite.name} runs on "
                   f"{', '.join(suite.scenes)} alone", err=True)


def _suite_store(suite, store: Path | None, folder: Path, data_root: Path | None, workers: int,
                 allow_absent: bool = True) -> tuple[Path, list[str]]:
    """(the store holding the suite's runs, the suite's scenes absent here): ``store`` as given (it
    must exist), or the suite run afresh into ``folder`` on the scenes present here. A baseline
    update refuses absent scenes unless ``allow_absent`` (they would be left ungated)."""

    if store is not None:
        if not store.is_file():
            raise ScrbenchError(f"{store}: results database not found")
        return store, []
    present, absent = _present(suite, data_root)
    if absent and not allow_absent:
        raise ScrbenchError(f"scene(s) {', '.join(absent)} of suite {suite.name!r} are not present here: "
                            "a baseline without them leaves them ungated (--allow-absent writes it anyway)")
    _say_absent(absent, present)
    folder.mkdir(parents=True, exist_ok=True)
    return _run_into(present, folder, data_root, workers), absent


@click.group()
def baseline() -> None:
    """Write or check a suite's committed baseline (the regression gate)."""


@baseline.command()
@click.option("--reason", required=True, help="Why the baseline changes (recorded in the file).")
@click.option("--allow-absent", is_flag=True, help="Write it even when a scene of the suite is not present here.")
@_common
def update(reason: str, allow_absent: bool, suite_name: str, baseline_file: Path | None, store: Path | None,
           keep: Path | None, workers: int, data_root: Path | None) -> None:
    """Refresh the baseline on purpose: run (or read) the suite and write results/baselines/<suite>.json."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.results.baseline import (
        baseline_document,
        baseline_path,
        is_baseline_file,
        read_baseline,
        write_baseline,
    )
    from scrbench.benchmark.results.store import ResultStore

    suite = load_suite(suite_name)
    out = baseline_file or baseline_path(suite.name)
    check_output(out, [store] if store is not None else [])  # before anything runs: never over the store
    previous = read_baseline(out).document if is_baseline_file(out) else None
    with tempfile.TemporaryDirectory(prefix="scrbench-baseline-") as tmp:
        store, absent = _suite_store(suite, store, keep or Path(tmp), data_root, workers, allow_absent=allow_absent)
        with ResultStore(store, migrate=False) as db:
            document = baseline_document(db, suite, reason=reason, absent=absent, previous=previous)
    write_baseline(document, out)
    click.echo(f"baseline: {out} ({len(document['runs'])} runs of suite {suite.name}; reason: {reason})")


@baseline.command()
@click.option("--seed-offset", type=click.IntRange(min=0), default=0, show_default=True,
              help="Run the suite's seeds plus this (another set of random draws of the same code: an unchanged "
                   "method should pass).")
@multi_option("--method", "methods", metavar="METHOD", help="Only these methods of the suite")
@click.option("--confidence", type=click.FloatRange(0.5, 1.0, max_open=True), default=GATE_LEVEL, show_default=True,
              help="Level of the difference's confidence interval (a gate judges many figures at once: "
                   "docs/compare.md says why 0.99).")
@json_option("Print the comparison as one JSON object.")
@click.option("--html", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Also write OUT/compare.html.")
@click.option("--stored-suite", default=None, metavar="NAME",
              help="With --store: the name the suite's runs are stored under there (default: the suite's own; "
                   "a run with --set, --profile, ... stores them as <suite>+custom-<hash>, which `run` prints).")
@click.option("--fail-inconclusive", is_flag=True,
              help="Fail the gate (exit 1) also when a judged row is inconclusive (default: exit 0, said on stderr).")
@_common
def check(seed_offset: int, methods: tuple[str, ...], confidence: float, as_json: bool, html: Path | None,
          stored_suite: str | None, fail_inconclusive: bool, suite_name: str, baseline_file: Path | None,
          store: Path | None, keep: Path | None, workers: int, data_root: Path | None) -> None:
    """The regression gate: run the suite afresh and compare it with its baseline; exit 1 on a regression."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.results.baseline import baseline_path
    from scrbench.benchmark.results.compare import compare_sides, default_rules, load_baseline_side, load_side
    from scrbench.benchmark.results.store import ResultStore

    suite = load_suite(suite_name)
    path = baseline_file or baseline_path(suite.name)
    if not path.is_file():
        raise ScrbenchError(f"{path}: baseline not found (write one with `scrbench baseline update --reason ...`)")
    unknown = sorted(set(methods) - set(suite.methods))
    if unknown:
        raise ScrbenchError(f"suite {suite.name!r} has no method(s) {', '.join(unknown)}")
    suite = dataclasses.replace(suite, seeds=tuple(s + seed_offset for s in suite.seeds),
                                methods=tuple(m for m in suite.methods if not methods or m in methods))
    base = load_baseline_side(path, suite=suite.name, methods=list(suite.methods))
    _check_baseline_covers(path, base, suite)
    if stored_suite and store is None:
        raise click.UsageError("--stored-suite names the suite's runs in a given --store")
    given = store is not None
    with tempfile.TemporaryDirectory(prefix="scrbench-gate-") as tmp:
        store, absent = _suite_store(suite, store, keep or Path(tmp), data_root, workers)
        with ResultStore(store, migrate=False) as db:
            stored = _stored_suite(db, suite.name, stored_suite) if given else suite.name
            new = load_side(db, suite=stored, methods=list(suite.methods))
    if absent:  # the baseline's rows of scenes that did not run here are not judged
        ran = set(new.runs["scene"]) | {scene for _, scene in new.failed}
        left_out = sorted(set(base.runs["scene"]) - ran)
        base.runs = base.runs[base.runs["scene"].isin(ran)].reset_index(drop=True)
        if left_out:
            click.echo(f"note: baseline scene(s) {', '.join(left_out)} not judged (not present here)", err=True)
    # times depend on the machine and its load: shown, not judged
    result = compare_sides(base, new, default_rules(timing=False), level=confidence)
    if html is not None:
        # lazy: loads matplotlib ~1.9 s, pandas ~1.3 s, jinja2 ~0.2 s (cold); not every user of this module needs it
        from scrbench.benchmark.presentation.report import write_compare_html

        click.echo(f"compare: {write_compare_html(result, html)}", err=True)
    click.echo(result.to_json() if as_json else result.to_markdown().rstrip("\n"))
    expected = len(suite.methods) * (len(suite.scenes) - len(absent))
    compared = _compared_pairs(result)
    short = len(compared) < expected  # a gate that compared less than its suite passes nothing
    if short:
        verdict = f"FAILED: compared {len(compared)} of the suite's {expected} (method, scene) pairs"
    elif result.regressed:
        verdict = "FAILED"
    elif not result.inconclusive.empty:  # not a pass: the data could not settle these rows
        verdict = ("FAILED (--fail-inconclusive), " if fail_inconclusive else "") + result.status
    else:
        verdict = "passed"
    click.echo(f"gate {verdict} against {path}: {result.headline()}", err=True)
    exit_with(1 if short else result.exit_status(fail_inconclusive))


def _stored_suite(db, name: str, given: str | None) -> str:
    """The suite name to read from a given ``--store``: ``given`` or ``name``, which the store must
    hold; else one line naming the store's suites of that name with changes (``<name>+custom-<hash>``,
    what ``scrbench run --set ...`` stores) and how to read one."""
    wanted = given or name
    held = sorted(set(db.runs(status="done")["suite"]))
    if wanted in held:
        return wanted
    variants = [s for s in held if s.startswith(f"{name}{CUSTOM_MARK}")]
    hint = (f"; it holds {', '.join(variants)} (a run of suite {name} with changes): pass --stored-suite "
            f"{variants[0]}" if variants else f"; it holds: {', '.join(held) or 'none'}")
    raise ScrbenchError(f"{db.path}: no done runs of suite {wanted!r}{hint}")


def _compared_pairs(result) -> set[tuple[str, str]]:
    """The (method, scene) pairs with a done run on both sides (a figure row, not ``missing`` / ``added``)."""
    rows = result.rows[result.rows["figure"] != "-"]
    return set(zip(rows["method"], rows["scene"], strict=True))


def _check_baseline_covers(path: Path, base, suite) -> None:
    """Refuse a baseline that holds no run of one of the gated methods (the gate would compare nothing for
    it), and say so when another scrbench version computed it (compared anyway: that is what a
    refresh after an upgrade needs to see)."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.results.baseline import read_baseline

    whole = read_baseline(path)
    held = set(base.runs["method"]) if "method" in base.runs.columns else set()
    lacking = [m for m in suite.methods if m not in held]
    if lacking:
        others = sorted(set(whole.runs["method"]) - held)
        raise ScrbenchError(f"{path}: the baseline holds no runs of method(s) {', '.join(lacking)} of suite "
                            f"{suite.name!r}" + (f" (only of {', '.join(others)})" if others else "")
                            + "; write one with `scrbench baseline update --reason ...`")
    versions = whole.versions
    if versions and versions != [__version__]:
        click.echo(f"note: the baseline was computed by scrbench {', '.join(versions)}, this is {__version__}: "
                   "compared anyway (a change of numbers may be the version's; refresh it on purpose)", err=True)
