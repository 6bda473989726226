"""Where jobs run: a local process pool (default), this process, or SLURM through submitit.

Every executor calls the same ``run_job``; jobs write to the one store themselves (SQLite WAL with a
busy timeout), so no executor needs to ship results back, and a job finished before a crash is kept.

The default (``auto``) fits the machine: one single-threaded pool worker per CPU this process may use
(affinity mask and cgroup quota, ``benchmark/execution/cpus.py``); this process when that is one CPU, when the
jobs run on a GPU (workers would share it), or when a method was registered in this process only (a
fresh worker process could not create it).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from scrbench import defaults
from scrbench.benchmark.execution.cpus import usable_cpus
from scrbench.benchmark.execution.pool import LocalPool, lost_row
from scrbench.benchmark.execution.runner import Job, JobResult, not_run_row, run_job, stops_suite
from scrbench.benchmark.execution.signals import sigterm_raises
from scrbench.errors import ScrbenchError
from scrbench.progress import progress_bar

EXECUTORS = ("auto", "inprocess", "pool", "slurm", "submitit-local")
#: Torch / OpenMP threads per pool worker. Measured on quick-profile jobs (docs/performance.md): two
#: workers of one thread finish a batch of jobs faster than one of two threads on two cores, idle or
#: loaded, because a small head's ops are too short to amortise a parallel region's barrier.
POOL_THREADS = 1
_STOPPED = "the suite stopped: the results store refused an earlier job's write"


def _bar(total: int, desc: str):
    return progress_bar(total=total, desc=desc, unit="job", leave=True)


def run_inprocess(jobs: Sequence[Job], desc: str = "suite") -> list[JobResult]:
    rows: list[JobResult] = []
    with _bar(len(jobs), desc) as bar:
        for i, job in enumerate(jobs):
            def phase(name: str, job: Job = job) -> None:
                bar.set_postfix_str(f"{job.label}: {name}", refresh=True)

            rows.append(run_job(job, phase))
            bar.update()
            if stops_suite(rows[-1]):  # the store refuses writes: the next jobs would train for nothing
                rows += [not_run_row(j, _STOPPED) for j in jobs[i + 1:]]
                break
    return rows


def run_pool(jobs: Sequence[Job], workers: int, desc: str = "suite", threads: int = POOL_THREADS,
             ) -> list[JobResult]:
    """``workers`` worker processes of ``threads`` threads each (``benchmark/execution/pool.py``); one bar for
    the suite, its postfix the job and phase of every worker. Rows come back in the jobs' order."""
    with _bar(len(jobs), desc) as bar:
        doing: dict[int, str] = {}

        def report(worker: int, label: str | None, phase: str) -> None:
            if label is None:
                doing.pop(worker, None)
            else:
                doing[worker] = f"{label}: {phase}"
            bar.set_postfix_str(" | ".join(f"w{w + 1} {text}" for w, text in sorted(doing.items())), refresh=True)

        pool = LocalPool(jobs, workers, threads, report=report, done=lambda _index, _row: bar.update(),
                         stop_if=lambda row: _STOPPED if stops_suite(row) else None)
        return pool.run()


def _fresh_process_can_create(jobs: Sequence[Job]) -> str | None:
    """The first method of ``jobs`` that only exists in this process (registered at run time, not
    built in nor an installed plugin), or None."""
    from scrbench.methods.registry import METHODS
    from scrbench.registry import BUILTIN

    for job in jobs:
        origin = METHODS.origin(job.method) if job.method in METHODS else BUILTIN
        if origin != BUILTIN and not origin.startswith("plugin:"):
            return f"method {job.method!r} ({origin})"
    return None


def _on_gpu(jobs: Sequence[Job]) -> bool:
    from scrbench.methods.device import resolve_device

    return any(resolve_device(d).type != "cpu" for d in {job.device for job in jobs})


def resolve_executor(jobs: Sequence[Job], executor: str | None = "auto", workers: int | None = None,
                     ) -> tuple[str, int]:
    """(executor, workers) that will run ``jobs``: ``auto`` (or None) picks as the module says;
    ``--jobs N`` > 1 is a pool of N, 1 is this process; a pool of one worker is this process."""
    executor = executor or "auto"
    if executor not in EXECUTORS:
        raise ScrbenchError(f"unknown executor {executor!r}; known: {', '.join(EXECUTORS)}")
    if workers is not None and workers < 1:
        raise ScrbenchError(f"--jobs must be at least 1, got {workers}")
    if executor in ("slurm", "submitit-local"):
        return executor, workers or 1
    local_only = _fresh_process_can_create(jobs)
    if executor == "inprocess" and not (workers and workers > 1):
        return "inprocess", 1
    if workers is None:
        if executor == "auto" and (local_only or _on_gpu(jobs)):
            return "inprocess", 1
        workers = usable_cpus()
    workers = min(workers, max(1, len(jobs)))
    if workers <= 1:
        return "inprocess", 1
    if local_only:
        raise ScrbenchError(f"{local_only} is registered in this process only: pool workers cannot create it; "
                            "run it with --jobs 1")
    return "pool", workers


def run_submitit(jobs: Sequence[Job], folder: Path, cluster: str, slurm: dict[str, Any],
                 desc: str = "suite") -> list[JobResult]:
    """SLURM via submitit (``cluster="slurm"``), or submitit's local executor (real subprocesses, the same
    code path) with ``cluster="local"``, which is how the SLURM path is tested without a cluster."""
    import submitit

    executor = submitit.AutoExecutor(folder=str(folder), cluster=cluster)
    params: dict[str, Any] = {"timeout_min": int(slurm.get("time_min", 60))}
    if cluster == "slurm":
        params.update(slurm_partition=slurm.get("partition"), gpus_per_node=int(slurm.get("gpus", 1)),
                      cpus_per_task=int(slurm.get("cpus", 8)), mem_gb=int(slurm.get("mem_gb", 32)))
        extra = {k: slurm[k] for k in ("account", "qos") if slurm.get(k)}
        if extra:
            params["slurm_additional_parameters"] = extra
    executor.update_parameters(**{k: v for k, v in params.items() if v is not None})
    submitted = executor.map_array(run_job, list(jobs))
    rows: list[JobResult] = []
    try:
        with _bar(len(jobs), desc) as bar:
            for job, handle in zip(jobs, submitted, strict=True):
                try:
                    rows.append(handle.result())
                except Exception as exc:  # the job died outside run_job's own error handling (killed, node lost)
                    rows.append(lost_row(job, exc))
                bar.update()
    except KeyboardInterrupt:
        if cluster == "local":  # local job processes are this runner's children: stop them too (SLURM
            for handle in submitted:  # jobs belong to the cluster and record themselves as they finish)
                handle.cancel(check=False)
        raise
    return rows


def execute(jobs: Sequence[Job], executor: str | None = "auto", workers: int | None = None,
            folder: Path | None = None, slurm: dict[str, Any] | None = None, desc: str = "suite",
            threads: int = POOL_THREADS,
            ) -> list[dict[str, Any]]:
    """Run ``jobs`` (see ``resolve_executor``); SIGTERM raises ``Terminated`` meanwhile, so an
    interrupted pool stops its workers before the runner exits. Returns the jobs' rows
    (``JobResult.to_row``), in the jobs' order."""
    executor, workers = resolve_executor(jobs, executor, workers)
    folder = folder or defaults.out_dir() / "slurm"
    runners: dict[str, Callable[[], list[JobResult]]] = {
        "inprocess": lambda: run_inprocess(jobs, desc),
        "pool": lambda: run_pool(jobs, workers, desc, threads),
        "slurm": lambda: run_submitit(jobs, folder, "slurm", slurm or {}, desc),
        "submitit-local": lambda: run_submitit(jobs, folder, "local", slurm or {}, desc),
    }
    with sigterm_raises():
        return [result.to_row() for result in runners[executor]()]
