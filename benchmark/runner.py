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

import math
import platform
import shutil
import time
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scrbench.benchmark.faults import degradation, fault_point
from scrbench.benchmark.harness import EXTRA_KEY as HARNESS_KEY
from scrbench.benchmark.harness import harness_info
from scrbench.benchmark.scenes import resolve_scene
from scrbench.benchmark.suites import Suite
from scrbench.datasets.scene import stack_poses
from scrbench.errors import ScrbenchError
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

    @property
    def label(self) -> str:
        return f"{self.method} @ {self.scene_name} (seed {self.seed})"


def _profile(job: Job):
    """The job's profile (with a deliberate degradation's schedule, ``faults.degradation``, when asked for)."""
    profile = _resolve_profile(job.profile, job.profile_overrides)
    degraded = degradation()
    return profile if degraded is None else degraded.profile(profile)


def _resolve_profile(name: str, overrides: tuple[tuple[str, Any], ...]):
    from scrbench.methods.profiles import get_profile

    # override(), not replace(): the run records which fields the user chose (its provenance)
    return get_profile(name).override(**dict(overrides))


def create_job_method(job: Job):
    """The configured method of a job, on the job's device (the seed goes to ``map``)."""
    from scrbench.methods.registry import create_method

    return create_method(job.method, profile=_profile(job), device=job.device)


def plan_jobs(suite: Suite, store: str | Path, workdir: str | Path, data_root: str | Path | None = None,
              device: str | None = None) -> list[Job]:
    """Resolve the suite's scenes (generating synthetic ones) and list its jobs in a stable order."""
    from scrbench.methods.registry import available_methods, check_method, create_method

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
    scenes = _plan_scenes(suite, data_root, cache)
    return [Job(suite=suite.name, method=m, scene_spec=spec, scene_path=str(path), scene_name=name, seed=seed,
                profile=suite.profile, store=str(store), workdir=str(workdir), device=device,
                profile_overrides=overrides, scene_fingerprint=fingerprint, cold=profile.cold_mapping_times)
            for spec, path, name, fingerprint in scenes for m in suite.methods for seed in suite.seeds]


def _plan_scenes(suite: Suite, data_root: str | Path | None, cache: Path) -> list[tuple[str, Path, str, str]]:
    """(spec, folder, name, content fingerprint) of each scene, validated the way ``scrbench check``
    validates it short of decoding pixels (``datasets.check.preflight_scene``): a scene that check
    refuses for anything but its pixels never starts a job. Two scenes of one name in one suite
    would mix their results in the tables: refused."""
    from scrbench.datasets.check import preflight_scene
    from scrbench.datasets.fingerprint import scene_fingerprint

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


def _summary_row(job: Job, status: str, summary: dict | None = None, **extra: Any) -> dict[str, Any]:
    summary = summary or {}
    row = {"suite": job.suite, "method": job.method, "scene": job.scene_name, "seed": job.seed,
           "status": status,
           "median_t_cm": summary.get("median_t_cm"), "median_r_deg": summary.get("median_r_deg"),
           "recall_5cm_5deg_pct": summary.get("recall_5cm_5deg_pct"),
           "localized_pct": summary.get("localized_pct")}
    row.update(extra)
    # JSON has no infinity: a median over mostly-failed queries is reported as null.
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}


def run_job(job: Job, phase: PhaseCallback | None = None) -> dict[str, Any]:
    """Run one job and record it; returns the job's summary row. Never raises for a failing method:
    the failure is recorded (with its reason) and reported in the row.

    Two runners given the same job (two ``scrbench run`` of one suite and output folder) take turns:
    the second waits for the first, then finds the job done. Without the lock the second would wipe
    the model folder the first is training into."""
    with _job_lock(job):
        return _run_job(job, phase)


@contextmanager
def _job_lock(job: Job) -> Iterator[None]:
    """An exclusive ``flock`` on the job's lock file; the kernel drops it when the holder dies (SIGKILL
    included), so an interrupted runner never leaves a stale lock."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover (not POSIX: no lock, runners must not share an output folder)
        yield
        return
    from scrbench.files import ensure_folder

    path = path_under(models_root(job), job.suite, job.method, job.scene_name, f"seed{int(job.seed)}.lock")
    ensure_folder(path.parent)
    with open(path, "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX)
        except OSError:  # a file system without locks (some NFS mounts): run unlocked, as before
            yield
            return
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _run_job(job: Job, phase: PhaseCallback | None = None) -> dict[str, Any]:
    from scrbench.benchmark.scoring.bootstrap import summarize_with_ci
    from scrbench.benchmark.scoring.records import QueryResults
    from scrbench.benchmark.store import ResultStore, RunRecord, StoreError
    from scrbench.datasets.fingerprint import scene_fingerprint
    from scrbench.datasets.loader import load_scene
    from scrbench.methods.base import jsonable
    from scrbench.methods.device import describe_device, resolve_device

    phase = phase or (lambda _name: None)
    fingerprint = job.scene_fingerprint or scene_fingerprint(job.scene_path)
    try:
        with ResultStore(job.store) as store:
            method = create_job_method(job)
            degraded = degradation()
            # a degraded run never counts as (nor is cached as) the real one of its configuration
            config_hash = method.config_hash if degraded is None else f"{method.config_hash}+degraded"
            cached_id, note = _cache_lookup(store, job, config_hash, fingerprint)
            if cached_id is not None:
                return _cached_row(store, job, cached_id)
    except StoreError as exc:
        return _store_failure_row(job, exc, None)
    cache = job_cache(job)
    method.use_cache(cache)
    provenance = {"profile": _profile(job).base_name, **method.provenance()}
    record = dict(suite=job.suite, method=job.method, family=method.family,
                  config={**method.describe(), "provenance": jsonable(provenance)},
                  config_hash=config_hash, scene=job.scene_name, dataset="", seed=job.seed,
                  profile=_profile(job).name, code_version=__version__, device="", host=platform.node(),
                  backbone=None, started_at=time.time(), finished_at=0.0, status="failed",
                  scene_path=job.scene_path, scene_fingerprint=fingerprint)
    workdir = model_dir(job, config_hash, fingerprint)
    results = summary = None
    mapping_s = model_bytes = None
    try:
        phase("load")
        scene = load_scene(job.scene_path)
        record["dataset"] = scene.dataset
        record["device"] = describe_device(resolve_device(job.device))
        if workdir.exists() or workdir.is_symlink():  # a previous attempt was interrupted: start clean
            _clear_attempt(workdir, models_root(job))
        workdir.mkdir(parents=True)
        seed_everything(job.seed)
        phase("map")
        t0 = time.perf_counter()
        model = method.map(scene, workdir, seed=job.seed)
        mapping_s = time.perf_counter() - t0
        model_bytes = model.size_bytes()
        record["backbone"] = model.meta.get("backbone")
        record["device"] = model.meta.get("device", record["device"])
        phase("localize")
        fault_point("runner:localize")
        estimates = method.localize(model, scene.queries)
        if [e.frame_id for e in estimates] != [f.id for f in scene.queries]:
            raise ScrbenchError(f"method {job.method!r} returned estimates that do not match the queries")
        if degraded is not None:
            estimates = degraded.estimates(estimates, stack_poses(scene.queries))
        phase("score")
        results = QueryResults.from_estimates([f.id for f in scene.queries], stack_poses(scene.queries), estimates)
        summary = summarize_with_ci(*results.errors(), query_seconds=results.seconds)
        record.update(status="done", extra={"model_meta": jsonable(model.meta), HARNESS_KEY: harness_info()})
        if cache is not None:
            record["extra"]["cache"] = cache.summary()
        if degraded is not None:
            record["extra"]["fault"] = degraded.spec
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException as exc:
        record["error"] = _describe_failure(exc)
        record["extra"] = {"traceback": traceback.format_exc(limit=20), HARNESS_KEY: harness_info()}
        results = summary = None
    record.update(finished_at=time.time(), mapping_s=mapping_s, model_bytes=model_bytes)
    phase("record")
    try:
        with ResultStore(job.store) as store:
            # a cold run takes the place of a done run of its key that the cache shortened
            run_id = store.record(RunRecord(**record), results, summary, replace=job.cold)
    except StoreError as exc:
        return _store_failure_row(job, exc, workdir if workdir.is_dir() else None)
    extra = {"note": note} if note else {}
    counts = cache.summary() if cache is not None else {}
    return _summary_row(job, record["status"], summary, run_id=run_id, mapping_s=mapping_s,
                        size_mib=None if model_bytes is None else model_bytes / 2**20, error=record.get("error"),
                        scene_fingerprint=fingerprint, cache_hits=counts.get("hits"),
                        cache_misses=counts.get("misses"), **extra)


def job_cache(job: Job):
    """The suite's cache of per-image results (``<workdir>/cache``), or None when the job has it off."""
    from scrbench.methods.common.cache import ResultCache

    return ResultCache(Path(job.workdir) / "cache") if job.cache and not job.cold else None


def _cache_lookup(store, job: Job, config_hash: str, fingerprint: str) -> tuple[int | None, str | None]:
    """(the done run that answers this job, None) when one ran on this content of the scene; else
    (None, a note when an earlier done run of the job ran on other content)."""
    runs = store.done_runs(job.suite, job.method, config_hash, job.scene_name, job.seed)
    if job.cold:  # a run the cache served has a mapping time that depends on what ran before it
        from scrbench.benchmark.provenance import cache_hits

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
        import json

        try:
            extra = json.loads(extra)
        except ValueError:
            return {}
    return extra if isinstance(extra, dict) else {}


def stops_suite(row: dict[str, Any]) -> bool:
    """Whether a job's row says the store refused it: the executors then start no further job."""
    return bool(row.get("store_failed"))


def not_run_row(job: Job, reason: str) -> dict[str, Any]:
    """The row of a job the suite did not start (it stopped before; a rerun runs it)."""
    return _summary_row(job, "skipped", None, run_id=None, mapping_s=None, size_mib=None, error=reason)


def _store_failure_row(job: Job, exc: BaseException, kept: Path | None) -> dict[str, Any]:
    """A job the store refused: failed, with the one line naming the store and the cause, and where
    the trained model's files are kept (nothing of it was deleted)."""
    where = f"; its model is kept in {kept}" if kept is not None else ""
    return _summary_row(job, "failed", None, run_id=None, mapping_s=None, size_mib=None,
                        error=f"store: {exc}{where}", store_failed=True,
                        store_cause=getattr(exc, "cause", None))


def _describe_failure(exc: BaseException) -> str:
    name = type(exc).__name__
    text = str(exc).strip().splitlines()
    if name == "OutOfMemoryError" or isinstance(exc, MemoryError):
        return f"out of memory: {exc}".strip()
    if isinstance(exc, RuntimeError) and text and "can't allocate memory" in text[0]:
        # torch's CPU allocator raises a plain RuntimeError ("[enforce fail at alloc_cpu.cpp] ...")
        return f"out of memory: {text[0]}"
    return f"{name}: {text[0]}" if text else name


def _cached_row(store, job: Job, run_id: int) -> dict[str, Any]:
    row = store.run(run_id).to_dict()
    return _summary_row(job, "cached", row, run_id=int(row["run_id"]), mapping_s=row.get("mapping_s"),
                        size_mib=None if row.get("model_bytes") is None else row["model_bytes"] / 2**20,
                        error=None, scene_fingerprint=row.get("scene_fingerprint") or "")
