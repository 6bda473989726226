"""Plans and runs jobs (method x scene x seed). A job is self-contained (scene spec, method name,
profile, store path), so any executor (in-process, process pool, SLURM) can run it and record into
the one store. A job records itself in one store transaction: killed at any point, it leaves either
a complete run or nothing, and a rerun skips exactly what is complete.

A cached run belongs to the scene's content, not to its name: the job carries the scene's content
fingerprint (``datasets.fingerprint``), the store keys done runs on it, and a job whose scene changed
since its cached run runs again and says so (``note`` in its row).

Every folder a job writes (its model folder, its lock file) is built from safe path components of
its names and checked to lie under ``<out>/models`` before anything is written or removed
(``scrbench.names``). A store that refuses a write (read-only, disk full, locked, corrupt) fails
the job with one line naming the store and the cause, keeps the trained model's files, and stops
the suite (``stops_suite``): every further job would train for nothing.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import time
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scrbench import core_seconds
from scrbench.benchmark.execution.scenes import resolve_scene
from scrbench.benchmark.perf.calibration import calibrate, load_average
from scrbench.benchmark.perf.machine import machine_kind
from scrbench.benchmark.results.harness import harness_info, run_harness
from scrbench.benchmark.results.provenance import cache_hits
from scrbench.benchmark.scoring.records import QueryResults
from scrbench.benchmark.suites import INDOOR_RECALL_KEY, Suite
from scrbench.datasets.check import preflight_scene
from scrbench.datasets.fingerprint import scene_fingerprint
from scrbench.datasets.loader import load_scene
from scrbench.datasets.scene import stack_poses
from scrbench.errors import ScrbenchError
from scrbench.faults import degradation, fault_point
from scrbench.files import exclusive_lock
from scrbench.jsonsafe import jsonable
from scrbench.methods.base import check_estimates
from scrbench.methods.common.cache import ResultCache
from scrbench.methods.profiles import get_profile
from scrbench.methods.regime import (
    RegimeFigures,
    TrainingBudget,
    incomplete_record,
    query_figures,
    regime_record,
)
from scrbench.methods.registry import available_methods, check_method, create_method
from scrbench.names import check_label, inside, path_under
from scrbench.seeds import seed_everything
from scrbench.version import __version__

PhaseCallback = Callable[[str], None]


@dataclass(frozen=True)
class Job:
    suite: str
    method: str
    scene_spec: str
    scene_path: str
    scene_name: str
    seed: int
    profile: str
    store: str
    workdir: str
    device: str | None = None
    profile_overrides: tuple[tuple[str, Any], ...] = ()
    cache: bool = True   # reuse per-image results across jobs (<workdir>/cache); never changes results
    #: measure the mapping time cold: no cache, and a stored run the cache shortened does not count as
    #: done (it runs again, cold); the profile's ``cold_mapping_times`` (``paper``) or ``--cold-times``
    cold: bool = False
    scene_fingerprint: str = ""  # of the scene's content when planned ("": computed when the job runs)
    indoor_recall: str = ""  # the suite's ``indoor_recall``, recorded with the run for its tables
    #: Why the scene is stored under another name than its own (``scene_name_in_store``): its content
    #: differs from the runs the store holds under that name.
    scene_note: str = ""

    @property
    def label(self) -> str:
        return f"{self.method} @ {self.scene_name} (seed {self.seed})"


def _profile(job: Job):
    """The job's profile (with a deliberate degradation's schedule, ``faults.degradation``, when asked for)."""
    profile = _resolve_profile(job.profile, job.profile_overrides)
    degraded = degradation()
    return profile if degraded is None else degraded.profile(profile)


def _resolve_profile(name: str, overrides: tuple[tuple[str, Any], ...]):

    # override(), not replace(): the run records which fields the user chose (its provenance)
    return get_profile(name).override(**dict(overrides))


def create_job_method(job: Job):
    """The configured method of a job, on the job's device (the seed goes to ``map``)."""

    return create_method(job.method, profile=_profile(job), device=job.device)


def plan_jobs(suite: Suite, store: str | Path, workdir: str | Path, data_root: str | Path | None = None,
              device: str | None = None) -> list[Job]:
    """Resolve the suite's scenes (generating synthetic ones) and list its jobs in a stable order."""

    known = available_methods()
    unknown = [m for m in suite.methods if m not in known]
    if unknown:
        raise ScrbenchError(f"suite {suite.name!r}: unknown method(s) {', '.join(unknown)}; "
                            f"known: {', '.join(known)}")
    overrides = tuple(sorted(suite.profile_overrides.items()))
    try:  # a bad profile fails here, once, not inside every job after the progress bar started
        profile = _resolve_profile(suite.profile, overrides)
    except ScrbenchError as exc:
        where = f" ({suite.source})" if suite.source else ""
        raise ScrbenchError(f"suite {suite.name!r}{where}: {exc}") from None
    # likewise a method whose files are missing or unusable (the ACE encoder, SAM's ONNX files): one
    # line naming the variable to set or the file, before any scene is resolved or job planned
    for name in suite.methods:
        check_method(create_method(name, profile=profile, device=device))
    cache = Path(workdir) / "scenes"
    scenes = [(spec, path, *scene_name_in_store(store, name, fingerprint), fingerprint)
              for spec, path, name, fingerprint in _plan_scenes(suite, data_root, cache)]
    return [Job(suite=suite.name, method=m, scene_spec=spec, scene_path=str(path), scene_name=name, seed=seed,
                profile=suite.profile, store=str(store), workdir=str(workdir), device=device,
                profile_overrides=overrides, scene_fingerprint=fingerprint, cold=profile.cold_mapping_times,
                indoor_recall=suite.indoor_recall, scene_note=note)
            for spec, path, name, note, fingerprint in scenes for m in suite.methods for seed in suite.seeds]


def scene_name_in_store(store: str | Path, name: str, fingerprint: str) -> tuple[str, str]:
    """(the name a scene's runs are stored under, why it is not the scene's own name or ""). A name in
    the store stands for one content: when the store holds done runs under ``name`` and none of them
    ran on this content (fingerprint), this content is another scene and is named apart,
    ``<name>-<8 hex of its fingerprint>``, so the tables, ``compare`` and ``claims`` never put two
    scenes in one row (a scene edited in place included: its earlier runs stay under the plain name).
    The same content gets the same name again, so its runs are found on the next run."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.results.store import ResultStore

    if not fingerprint or not Path(store).is_file():
        return name, ""
    with ResultStore(store, readonly=True) as db:
        stored = db.runs(scene=name, status="done")
    if stored.empty:
        return name, ""
    known = {str(f) for f in stored["scene_fingerprint"] if f}
    if not known or fingerprint in known:  # runs from before fingerprints: the name is not contested
        return name, ""
    apart = check_label("scene", f"{name}-{fingerprint[:8]}")
    latest = stored.sort_values("run_id").iloc[-1]
    return apart, (f"scene changed since its cached run {int(latest['run_id'])} (the store's runs of {name!r} ran "
                   f"on other content): stored as scene {apart!r}")


def _plan_scenes(suite: Suite, data_root: str | Path | None, cache: Path) -> list[tuple[str, Path, str, str]]:
    """(spec, folder, name, content fingerprint) of each scene, validated the way ``scrbench check``
    validates it short of decoding pixels (``datasets.check.preflight_scene``): a scene that check
    refuses for anything but its pixels never starts a job. Two scenes of one name in one suite
    would mix their results in the tables: refused."""

    check_label("suite", suite.name)
    scenes: list[tuple[str, Path, str, str]] = []
    seen: dict[str, str] = {}
    for spec in suite.scenes:
        path = resolve_scene(spec, data_root, cache)
        name = check_label("scene", preflight_scene(path).name)
        if name in seen and seen[name] != str(path):
            raise ScrbenchError(f"suite {suite.name!r}: scenes {seen[name]} and {path} are both named {name!r}; "
                                "give one another name in its scene.json")
        seen[name] = str(path)
        scenes.append((spec, path, name, scene_fingerprint(path)))
    return scenes


def models_root(job: Job) -> Path:
    """The folder every job's model folder lies under (``<out>/models``)."""
    return Path(job.workdir) / "models"


def model_dir_of(out: str | Path, suite: str, method: str, scene: str, seed: int, config_hash: str,
                 fingerprint: str) -> Path:
    """``<out>/models/<suite>/<method>/<scene>/seed<N>-<config>-<scene content>``: one folder per
    configuration and scene content, so a changed scene never overwrites the model of its cached run
    (the one rule: the runner writes there, and ``semantic`` finds a stored run's model there)."""
    return path_under(Path(out) / "models", suite, method, scene, f"seed{int(seed)}-{config_hash}-{fingerprint}")


def model_dir(job: Job, config_hash: str, fingerprint: str) -> Path:
    return model_dir_of(job.workdir, job.suite, job.method, job.scene_name, job.seed, config_hash, fingerprint)


def _clear_attempt(folder: Path, root: Path) -> None:
    """Remove what an interrupted attempt left in ``folder``, after checking that it is a real
    folder under ``root`` (never a symbolic link, never anything outside the output folder)."""
    inside(root, folder)
    if folder.is_symlink() or not folder.is_dir():
        raise ScrbenchError(f"refusing to remove {folder}: not a folder of this runner (a link or a file)")
    shutil.rmtree(folder)


#: The summary's figures a job's result carries (``summarize_with_ci`` keys).
SUMMARY_KEYS = ("median_t_cm", "median_r_deg", "recall_5cm_5deg_pct", "localized_pct")


@dataclass(frozen=True)
class JobResult:
    """What a job sends back to its executor (through a pool worker's pipe too): which job, how it
    ended (``done``, ``cached``, ``failed``, ``skipped``), its headline figures, where it is stored
    and why it failed. ``to_row`` is the row ``scrbench run --json`` prints."""

    suite: str
    method: str
    scene: str
    seed: int
    status: str
    median_t_cm: float | None = None
    median_r_deg: float | None = None
    recall_5cm_5deg_pct: float | None = None
    localized_pct: float | None = None
    run_id: int | None = None
    mapping_s: float | None = None
    size_mib: float | None = None
    error: str | None = None
    scene_fingerprint: str | None = None
    cache_hits: int | None = None
    cache_misses: int | None = None
    #: Why a job ran again although a run of it is stored (its scene's content changed).
    note: str | None = None
    #: The store refused the write: the suite stops (``stops_suite``); ``store_cause`` says why.
    store_failed: bool = False
    store_cause: str | None = None
    #: CPU seconds per phase of the job (``scrbench.core_seconds``), when it ran here.
    core_seconds: dict[str, float] | None = None

    @classmethod
    def of(cls, job: Job, status: str, summary: dict | None = None, **fields: Any) -> JobResult:
        """The result of ``job`` with ``summary``'s figures (a stored run's row, or a fresh summary)."""
        figures: dict[str, Any] = {key: (summary or {}).get(key) for key in SUMMARY_KEYS}
        return cls(job.suite, job.method, job.scene_name, job.seed, status, **figures, **fields)

    def to_row(self) -> dict[str, Any]:
        """The result as one JSON row: the situational keys (``note``, ``store_failed``,
        ``store_cause``) only when they say something, and no infinity (a median over mostly-failed
        queries is null)."""
        row = dataclasses.asdict(self)
        for key in ("note", "store_cause", "core_seconds"):
            if row[key] is None:
                del row[key]
        if not self.store_failed:
            del row["store_failed"]
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}


def run_job(job: Job, phase: PhaseCallback | None = None) -> JobResult:
    """Run one job and record it; returns the job's result. Never raises for a failing method:
    the failure is recorded (with its reason) and reported in the row.

    Two runners given the same job (two ``scrbench run`` of one suite and output folder) take turns:
    the second waits for the first, then finds the job done. Without the lock the second would wipe
    the model folder the first is training into."""
    with _job_lock(job):
        return _run_job(job, phase)


@contextmanager
def _job_lock(job: Job) -> Iterator[None]:
    """An exclusive lock on the job's lock file (``scrbench.files.exclusive_lock``: the kernel drops it
    when the holder dies, SIGKILL included, so an interrupted runner never leaves a stale lock)."""

    lock = path_under(models_root(job), job.suite, job.method, job.scene_name, f"seed{int(job.seed)}.lock")
    with exclusive_lock(lock):
        yield


def _run_job(job: Job, phase: PhaseCallback | None = None) -> JobResult:
    """The job's steps: find its cached run, else load, map, localize and score (``_attempt``), then
    record what happened, a failure with its reason included."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.results.store import StoreError

    phase = phase or (lambda _name: None)
    fingerprint = job.scene_fingerprint or scene_fingerprint(job.scene_path)
    try:
        planned = _plan_attempt(job, fingerprint)
    except StoreError as exc:
        return _store_failure(job, exc, None)
    if isinstance(planned, JobResult):  # cached
        return planned
    started = time.time()
    account = core_seconds.open_account()  # the job's CPU time per phase (runs.extra["core_seconds"])
    try:
        # the machine's speed and load as the job starts (before seeding: its matmul draws random numbers),
        # what compare reads the job's times against (benchmark/perf/calibration.py)
        machine = calibrate()
        planned.method.use_cache(planned.cache)
        outcome = _attempt(job, planned, phase)
        outcome = dataclasses.replace(outcome, machine={**machine, "load_average_end": load_average(),
                                                        "kind": machine_kind(outcome.device, _profile(job).cpu_bf16)},
                                      core_seconds=account.split())
    finally:
        core_seconds.close_account()
    phase("record")
    return _record(job, planned, outcome, started)


@dataclass(frozen=True)
class _Planned:
    """A job about to run: its method, under which configuration hash, into which folder."""

    method: Any                 # scrbench.methods.base.Method
    config_hash: str
    fingerprint: str
    degraded: Any               # faults.Degradation or None
    cache: Any                  # methods.common.cache.ResultCache or None
    note: str | None            # why it runs although a run of it is stored
    workdir: Path


def _plan_attempt(job: Job, fingerprint: str) -> _Planned | JobResult:
    """The job's method and configuration hash; its stored run's result when one answers it."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.results.store import ResultStore

    with ResultStore(job.store) as store:
        method = create_job_method(job)
        degraded = degradation()
        # a degraded run never counts as (nor is cached as) the real one of its configuration
        config_hash = method.config_hash if degraded is None else f"{method.config_hash}+degraded"
        cached_id, note = _cache_lookup(store, job, config_hash, fingerprint)
        if cached_id is not None:
            return _cached_result(store, job, cached_id)
        origin = reusable_run(store, job, config_hash, fingerprint) if degraded is None else None
    if origin is not None:
        return _reuse(job, origin)
    return _Planned(method, config_hash, fingerprint, degraded, job_cache(job), job.scene_note or note,
                    model_dir(job, config_hash, fingerprint))


@dataclass(frozen=True)
class _Outcome:
    """What the steps produced before they ended (all of them for a done run)."""

    scene: Any = None           # datasets.scene.Scene, once loaded
    device: str = ""
    model: Any = None           # methods.base.Model, once mapped
    mapping_s: float | None = None
    model_bytes: int | None = None
    results: Any = None         # scoring.records.QueryResults, once scored
    summary: dict | None = None
    error: str | None = None
    traceback: str = ""
    machine: dict | None = None  # perf.calibration.calibrate() at the start, the load at the end
    regime: dict | None = None   # runs.extra["regime"] (methods.regime), also for a failed run
    budget: dict | None = None   # runs.extra["budget"], once mapped
    core_seconds: dict | None = None  # scrbench.core_seconds: the job's CPU seconds per phase

    @property
    def status(self) -> str:
        return "failed" if self.error is not None or self.results is None else "done"


def _attempt(job: Job, planned: _Planned, phase: PhaseCallback) -> _Outcome:
    """Load, map, measure the regime, localize, score; a method's failure (anything but an interrupt)
    ends the steps with its one-line reason, keeping what the finished steps produced for the record
    (a run that ended before it was scored is not in regime: ``regime.incomplete_record``)."""
    scene = model = mapping_s = model_bytes = figures = budget = None
    note = ""
    device = ""
    try:
        phase("load")
        scene, device = _load(job, planned.workdir)
        phase("map")
        model, mapping_s, model_bytes = _map(job, planned.method, scene, planned.workdir)
        device = model.meta.get("device", device)
        figures, budget, note = _regime_figures(job, planned.method, model, scene)
        phase("localize")
        estimates = _localize(job, planned, model, scene)
        phase("score")
        results, summary = _score(scene, estimates)
    except KeyboardInterrupt:  # Ctrl-C and SIGTERM (``signals.Terminated``) stop the suite
        raise
    except BaseException as exc:  # a method's sys.exit included: that job's failure, not the suite's end
        error = _describe_failure(exc)
        return _Outcome(scene, device, model, mapping_s, model_bytes, error=error,
                        traceback=traceback.format_exc(limit=20), budget=budget,
                        regime=incomplete_record(f"the run failed before it was scored ({error})", figures))
    query = query_figures(results.inliers, results.errors()[1])
    return _Outcome(scene, device, model, mapping_s, model_bytes, results, summary, budget=budget,
                    regime=regime_record(figures, note, query))


def _regime_figures(job: Job, method, model, scene) -> tuple[Any, dict | None, str]:
    """(the method's regime figures or None, its budget as a dict or None, a note), measured after the
    timed mapping. A hook that raises is the method's failure to report, not the run's: its regime is
    unknown and the note says why (never a pass)."""
    note = ""
    try:
        figures = method.mapping_regime(model, scene)
    except Exception as exc:  # a plugin's (or a bug's) failure to measure: recorded, never a pass
        figures, note = None, f"regime not measured: {_describe_failure(exc)}"
    if figures is not None and not isinstance(figures, RegimeFigures):
        figures, note = None, f"regime not measured: mapping_regime returned a {type(figures).__name__}, " \
                              "not RegimeFigures"
    if figures is None and not note:
        note = f"method {job.method!r} reports no regime figures (Method.mapping_regime)"
    try:
        budget = method.training_budget(model)
    except Exception as exc:
        budget, note = None, "; ".join(n for n in (note, f"budget not recorded: {_describe_failure(exc)}") if n)
    if budget is not None and not isinstance(budget, TrainingBudget):
        budget, note = None, "; ".join(n for n in (note, f"budget not recorded: training_budget returned a "
                                                   f"{type(budget).__name__}, not TrainingBudget") if n)
    return figures, (jsonable(budget.as_dict()) if budget is not None else None), note


def _load(job: Job, workdir: Path):
    """The job's scene and the device it runs on, and a clean model folder (a previous attempt that
    was interrupted left its files: removed first)."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    from scrbench.methods.device import describe_device, resolve_device

    scene = load_scene(job.scene_path)
    device = describe_device(resolve_device(job.device))
    if workdir.exists() or workdir.is_symlink():
        _clear_attempt(workdir, models_root(job))
    workdir.mkdir(parents=True)
    return scene, device


def _map(job: Job, method, scene, workdir: Path):
    """(model, mapping seconds, model bytes): the method maps the scene from the job's seed."""
    seed_everything(job.seed)
    t0 = time.perf_counter()
    model = method.map(scene, workdir, seed=job.seed)
    mapping_s = time.perf_counter() - t0
    _check_model_meta(job, model)
    return model, mapping_s, model.size_bytes()


#: The keys of a model's ``meta`` that the run's record stores as text columns (``runs.backbone``,
#: ``runs.device``): anything else there is the method's error, not a write the store refuses.
_TEXT_META = ("backbone", "device")


def _check_model_meta(job: Job, model) -> None:
    """Refuse, as this job's failure, a model whose ``meta`` the run's record cannot hold: not a
    dict, or a backbone or device that is not text (a plugin's dict as its backbone would otherwise
    fail the store's write, which stops the whole suite)."""
    meta = getattr(model, "meta", None)
    if not isinstance(meta, dict):
        raise ScrbenchError(f"method {job.method}: its model's meta is a {type(meta).__name__}, not a dict")
    for key in _TEXT_META:
        value = meta.get(key)
        if value is not None and not isinstance(value, str):
            raise ScrbenchError(f"method {job.method}: its model's meta[{key!r}] is a {type(value).__name__}, "
                                "not text")


def _localize(job: Job, planned: _Planned, model, scene) -> list:
    """The estimates of the scene's queries, one per query in their order (a deliberate
    degradation, ``faults``, applied). Only a method that declares ``reads_query_truth`` (the
    ``nearest-camera`` oracle) is handed the queries' true poses, as an argument of their own.
    Checked where they leave the method (``check_estimates``): a bad field fails this job, naming the
    method and the field, before it can fail the store's write."""

    fault_point("runner:localize")
    method = planned.method
    with core_seconds.phase("localize"):
        if method.reads_query_truth:  # an oracle reference (methods.reference): the truth as an argument of its own
            raw = method.localize_with_truth(model, scene.queries, stack_poses(scene.queries))
        else:
            raw = method.localize(model, scene.queries)
    estimates = check_estimates(job.method, raw, [f.id for f in scene.queries])
    if planned.degraded is not None:
        estimates = planned.degraded.estimates(estimates, stack_poses(scene.queries))
    return estimates


def _score(scene, estimates: list):
    """Per-query results and their summary (medians, recalls, bootstrap intervals)."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.scoring.bootstrap import summarize_with_ci

    results = QueryResults.from_estimates([f.id for f in scene.queries], stack_poses(scene.queries), estimates)
    return results, summarize_with_ci(*results.errors(), query_seconds=results.seconds, frame_ids=results.frame_ids)


def _run_record(job: Job, planned: _Planned, outcome: _Outcome, started: float):
    """The store's record of the attempt, done or failed (``store.new_run_record``: host, version and
    harness facts filled in alike for every writer)."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.results.store import new_run_record

    method, model = planned.method, outcome.model
    provenance = {"profile": _profile(job).base_name, **method.provenance()}
    if outcome.status == "done":
        extra: dict[str, Any] = {"model_meta": jsonable(model.meta),
                                 "gt_source": outcome.scene.metadata.get("gt_source")}  # the tables' scene headers
        if planned.cache is not None:
            extra["cache"] = planned.cache.summary()
        if planned.degraded is not None:
            extra["fault"] = planned.degraded.spec
        if job.indoor_recall:
            extra[INDOOR_RECALL_KEY] = job.indoor_recall
    else:
        extra = {"traceback": outcome.traceback}
    if outcome.regime is not None:
        extra["regime"] = outcome.regime
    if outcome.budget is not None:
        extra["budget"] = outcome.budget
    if outcome.machine:
        extra["machine"] = outcome.machine
    if outcome.core_seconds:
        extra["core_seconds"] = outcome.core_seconds
    return new_run_record(
        suite=job.suite, method=job.method, family=method.family,
        config={**method.describe(), "provenance": jsonable(provenance)}, config_hash=planned.config_hash,
        scene=job.scene_name, dataset=outcome.scene.dataset if outcome.scene is not None else "", seed=job.seed,
        profile=_profile(job).name, device=outcome.device,
        backbone=model.meta.get("backbone") if model is not None else None, started_at=started,
        finished_at=time.time(), status=outcome.status, error=outcome.error, mapping_s=outcome.mapping_s,
        model_bytes=outcome.model_bytes, scene_path=job.scene_path, extra=extra,
        scene_fingerprint=planned.fingerprint)


def _record(job: Job, planned: _Planned, outcome: _Outcome, started: float) -> JobResult:
    """Record the attempt in one store transaction; the job's result (a store that refuses it: the
    failure, with the model's files kept)."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.results.store import ResultStore, StoreError

    record = _run_record(job, planned, outcome, started)
    done = outcome.status == "done"
    try:
        with ResultStore(job.store) as store:
            # a cold run takes the place of a done run of its key that the cache shortened
            run_id = store.record(record, outcome.results if done else None, outcome.summary if done else None,
                                  replace=job.cold)
    except StoreError as exc:
        return _store_failure(job, exc, planned.workdir if planned.workdir.is_dir() else None)
    counts = planned.cache.summary() if planned.cache is not None else {}
    return JobResult.of(job, record.status, outcome.summary if done else None, run_id=run_id,
                        mapping_s=outcome.mapping_s,
                        size_mib=None if outcome.model_bytes is None else outcome.model_bytes / 2**20,
                        error=record.error, scene_fingerprint=planned.fingerprint, cache_hits=counts.get("hits"),
                        cache_misses=counts.get("misses"), note=planned.note, core_seconds=outcome.core_seconds)


def job_cache(job: Job):
    """The suite's cache of per-image results (``<workdir>/cache``), or None when the job has it off."""

    return ResultCache(Path(job.workdir) / "cache") if job.cache and not job.cold else None


def _cache_lookup(store, job: Job, config_hash: str, fingerprint: str) -> tuple[int | None, str | None]:
    """(the done run that answers this job, None) when one ran on this content of the scene; else
    (None, a note when an earlier done run of the job ran on other content)."""
    runs = store.done_runs(job.suite, job.method, config_hash, job.scene_name, job.seed)
    if job.cold:  # a run the cache served has a mapping time that depends on what ran before it

        shortened = [r for r in runs if cache_hits(_extra_of(r))]
        runs = [r for r in runs if not cache_hits(_extra_of(r))]
        if shortened and not any(r["scene_fingerprint"] == fingerprint for r in runs):
            return None, f"cached run {shortened[0]['run_id']} had its mapping time shortened by the cache; ran cold"
    for run in runs:
        if run["scene_fingerprint"] == fingerprint:
            return run["run_id"], None
    if not runs:
        return None, None
    latest = runs[0]
    if not latest["scene_fingerprint"]:
        return None, f"cached run {latest['run_id']} predates scene fingerprints; ran again"
    where = "" if latest["scene_path"] in (None, job.scene_path) else f" (it ran on {latest['scene_path']})"
    return None, f"scene changed since its cached run {latest['run_id']}{where}; ran again"


def _extra_of(run: dict[str, Any]) -> dict[str, Any]:
    extra = run.get("extra")
    if isinstance(extra, str):
        try:
            extra = json.loads(extra)
        except ValueError:
            return {}
    return extra if isinstance(extra, dict) else {}


def stops_suite(result: JobResult | dict[str, Any]) -> bool:
    """Whether a job's result (or its row) says the store refused it: the executors then start no
    further job."""
    return bool(result.store_failed if isinstance(result, JobResult) else result.get("store_failed"))


def not_run_row(job: Job, reason: str) -> JobResult:
    """The result of a job the suite did not start (it stopped before; a rerun runs it)."""
    return JobResult.of(job, "skipped", error=reason)


def _store_failure(job: Job, exc: BaseException, kept: Path | None) -> JobResult:
    """A job the store refused: failed, with the one line naming the store and the cause, and where
    the trained model's files are kept (nothing of it was deleted)."""
    where = f"; its model is kept in {kept}" if kept is not None else ""
    return JobResult.of(job, "failed", error=f"store: {exc}{where}", store_failed=True,
                        store_cause=getattr(exc, "cause", None))


def _describe_failure(exc: BaseException) -> str:
    name = type(exc).__name__
    if isinstance(exc, SystemExit):
        return f"the method called sys.exit({exc.code!r})"
    text = str(exc).strip().splitlines()
    if name == "OutOfMemoryError" or isinstance(exc, MemoryError):
        return f"out of memory: {exc}".strip()
    if isinstance(exc, RuntimeError) and text and "can't allocate memory" in text[0]:
        # torch's CPU allocator raises a plain RuntimeError ("[enforce fail at alloc_cpu.cpp] ...")
        return f"out of memory: {text[0]}"
    return f"{name}: {text[0]}" if text else name


#: Where a run copied from another suite's run records its origin (``extra``): ``{"run_id", "suite"}``.
REUSED_KEY = "reused_from"
#: The stored run's columns that are not a record field or a figure of its summary (``ResultStore.runs``).
_DERIVED_COLUMNS = {"run_id", "size_mib", "mapping_min"}


def reusable_run(store, job: Job, config_hash: str, fingerprint: str) -> dict[str, Any] | None:
    """A done run of another suite that answers this job: the same method, configuration hash, scene
    (name and content), seed and code (version, commit and dirty flag of the harness), latest first;
    None when there is none. A subset of a suite (``--methods X``) so reuses the runs its parent
    suite holds instead of training them again. A cold job reuses no run the cache shortened."""
    runs = store.runs(method=job.method, config_hash=config_hash, scene=job.scene_name, seed=job.seed,
                      status="done")
    here = {"version": __version__, **{k: v for k, v in harness_info().items() if k != "version"}}
    for row in reversed(runs.to_dict(orient="records")):
        extra = row["extra"] if isinstance(row["extra"], dict) else {}
        if (row["suite"] == job.suite or row["scene_fingerprint"] != fingerprint or row["family"] == "external"
                or row["code_version"] != __version__ or run_harness(extra) != here
                or (job.cold and cache_hits(extra))):
            continue
        return row
    return None


def _reuse(job: Job, origin: dict[str, Any]) -> JobResult:
    """Record ``origin`` (a done run of another suite, ``reusable_run``) in the job's suite as it ran:
    its figures, queries and times, with its origin in ``extra["reused_from"]``, so the suite's tables,
    compare and claims find it under the suite like any of its runs and the report says where it came
    from."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.results.store import ResultStore, RunRecord, StoreError

    source = int(origin["run_id"])
    names = {f.name for f in dataclasses.fields(RunRecord)}
    fields = {name: origin[name] for name in names if name in origin}
    kept = origin["extra"] if isinstance(origin["extra"], dict) else {}
    # a copy of a copy names the run that ran
    extra = {**kept, REUSED_KEY: kept.get(REUSED_KEY) or {"run_id": source, "suite": str(origin["suite"])}}
    extra.pop(INDOOR_RECALL_KEY, None)  # the recall its tables show is this suite's choice, not the origin's
    if job.indoor_recall:
        extra[INDOOR_RECALL_KEY] = job.indoor_recall
    summary = {k: v for k, v in origin.items() if k not in names | _DERIVED_COLUMNS and isinstance(v, (int, float))
               and not isinstance(v, bool) and not (isinstance(v, float) and math.isnan(v))}
    record = RunRecord(**{**fields, "suite": job.suite, "extra": extra, "seed": int(origin["seed"]),
                          "model_bytes": None if origin["model_bytes"] is None or (
                              isinstance(origin["model_bytes"], float) and math.isnan(origin["model_bytes"]))
                          else int(origin["model_bytes"]),
                          "mapping_s": None if origin["mapping_s"] is None or math.isnan(origin["mapping_s"])
                          else float(origin["mapping_s"])})
    try:
        with ResultStore(job.store) as store:
            run_id = store.record(record, store.query_results(source), summary)
    except StoreError as exc:
        return _store_failure(job, exc, None)
    return JobResult.of(job, "reused", summary, run_id=run_id, mapping_s=record.mapping_s,
                        size_mib=None if record.model_bytes is None else record.model_bytes / 2**20,
                        scene_fingerprint=record.scene_fingerprint,
                        note=f"reused run {source} of suite {origin['suite']!r} (same method, configuration, scene, "
                             "seed and code)")


def _cached_result(store, job: Job, run_id: int) -> JobResult:
    row = store.run(run_id).to_dict()
    return JobResult.of(job, "cached", row, run_id=int(row["run_id"]), mapping_s=row.get("mapping_s"),
                        size_mib=None if row.get("model_bytes") is None else row["model_bytes"] / 2**20,
                        scene_fingerprint=row.get("scene_fingerprint") or "")
