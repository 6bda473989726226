"""The local process pool: one single-threaded worker process per CPU, each running whole jobs.

Why not ``concurrent.futures.ProcessPoolExecutor``: its workers catch a KeyboardInterrupt like any
exception and take the next job, its shutdown waits for every queued job, a SIGTERM kills the parent
alone (the workers live on as orphans), and one dead worker breaks the whole pool. Here the parent
hands each worker one job at a time over its own pipe, so it always knows which job a worker holds:

- a worker that dies (killed, out of memory) fails its one job (``executor: ...``) and a fresh
  worker takes the rest;
- on SIGINT or SIGTERM the parent terminates every worker (SIGTERM, then SIGKILL after a grace
  period), waits for them, and re-raises: nothing queued starts, nothing is left running. A job
  records itself in one store transaction, so a worker killed at any point leaves its job complete
  or absent, and a rerun completes the rest. Workers ignore SIGINT (a terminal's Ctrl-C reaches the
  whole process group): the parent alone decides;
- a worker whose parent vanished (SIGKILL) notices within a second and exits.

Threads: each worker gets ``threads`` torch intra- and inter-op threads, and OpenMP / MKL / OpenBLAS
and OpenCV thread counts to match (set in the environment the worker starts with, before torch
loads). Oversubscribed OpenMP threads spin at barriers against each other: two workers of two
threads on two cores ran small heads about 10x slower than two of one thread.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from scrbench.benchmark.execution.runner import JobResult

#: Environment variables that fix the thread pools of OpenMP and the BLAS libraries at their start.
THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")
#: Seconds a worker has to exit after SIGTERM before it gets SIGKILL.
TERMINATE_GRACE_S = 3.0
#: Seconds between a worker's checks that its parent is still there.
PARENT_POLL_S = 1.0

PhaseReport = Callable[[int, str | None, str], None]


def limit_threads(threads: int) -> None:
    """This process's torch, OpenMP and OpenCV thread counts (a pool worker calls it first thing)."""
    for name in THREAD_ENV:
        os.environ[name] = str(threads)
    import torch

    torch.set_num_threads(threads)
    with suppress(RuntimeError):  # only allowed before the first inter-op parallel work
        torch.set_num_interop_threads(threads)
    try:
        import cv2

        cv2.setNumThreads(threads)
    except ImportError:  # pragma: no cover (OpenCV is a dependency)
        pass


def _watch_parent(parent: int) -> None:
    """Exit when the parent is gone (killed with SIGKILL, it could not terminate us): the worker
    would otherwise finish its job, hundreds of MB and minutes of CPU, for nobody."""
    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def worker_main(conn: Connection, threads: int, parent: int) -> None:
    """A worker's loop: receive ``(index, job)``, run it, send ``("phase", index, name)`` while it
    runs and ``("done", index, row)`` at the end; ``None`` ends the loop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _watch_parent(parent)
    limit_threads(threads)
    from scrbench.benchmark.execution.runner import run_job

    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            message = None
        if message is None:
            # Done. A spawned child would otherwise go through a full interpreter shutdown, and torch's
            # teardown alone took about 2 s here; jobs close their store and files before returning.
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(0)
        index, job = message

        def phase(name: str, index: int = index) -> None:
            with suppress(OSError):  # the parent is gone: not the job's failure (the watch ends us)
                conn.send(("phase", index, name))

        try:
            row = run_job(job, phase)
        except Exception as exc:  # the harness itself failed (run_job records a method's failures)
            row = lost_row(job, exc)
        try:
            conn.send(("done", index, row))
        except OSError:
            os._exit(1)


def lost_row(job: Any, exc: BaseException | str) -> JobResult:
    """The result (``runner.JobResult``) of a job that ended outside run_job's own error handling
    (nothing was recorded for it; a rerun runs it again)."""
    from scrbench.benchmark.execution.runner import JobResult

    if isinstance(exc, BaseException):
        text = str(exc).strip().splitlines()
        detail = text[-1] if text else type(exc).__name__
    else:
        detail = exc
    return JobResult.of(job, "failed", error=f"executor: {detail}")


def _death(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            return f"worker process killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"worker process killed by signal {-exitcode}"
    return f"worker process exited with status {exitcode}"


@contextmanager
def _child_start(threads: int) -> Iterator[None]:
    """While workers start: the thread-count variables in the environment they inherit (read by
    OpenMP before anything in the worker runs), and SIGINT ignored, a disposition that survives
    exec, so a Ctrl-C during the worker's start-up cannot give a traceback from its bootstrap."""
    saved = {name: os.environ.get(name) for name in THREAD_ENV}
    for name in THREAD_ENV:
        os.environ[name] = str(threads)
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if in_main else None
    try:
        yield
    finally:
        if in_main:
            signal.signal(signal.SIGINT, previous)
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


@dataclass
class _Worker:
    process: multiprocessing.process.BaseProcess
    conn: Connection
    job: int | None = None


class LocalPool:
    """``workers`` worker processes (spawned: no torch state inherited from the parent) running
    ``jobs``; ``report(worker, job_label or None, phase)`` is told what each worker is doing."""

    def __init__(self, jobs: Sequence[Any], workers: int, threads: int = 1,
                 report: PhaseReport | None = None, done: Callable[[int, JobResult], None] | None = None,
                 stop_if: Callable[[JobResult], str | None] | None = None):
        """``stop_if(row)``, when it returns a reason, stops the suite after that row: no queued job
        starts, each gets the runner's ``not_run_row(job, reason)`` (jobs running elsewhere finish
        and record)."""
        self.jobs = list(jobs)
        self.n_workers = max(1, min(int(workers), len(self.jobs)))
        self.threads = max(1, int(threads))
        self.report = report or (lambda _w, _label, _phase: None)
        self.done = done or (lambda _i, _row: None)
        self.stop_if = stop_if
        self.ctx = multiprocessing.get_context("spawn")
        self.rows: list[JobResult | None] = [None] * len(self.jobs)
        self.pending: deque[int] = deque(range(len(self.jobs)))
        self.workers: list[_Worker | None] = []

    # -- life cycle --------------------------------------------------------------------------------
    def _start(self) -> _Worker:
        parent_end, child_end = self.ctx.Pipe(duplex=True)
        process = self.ctx.Process(target=worker_main, args=(child_end, self.threads, os.getpid()),
                                   name="scrbench-worker", daemon=True)
        with _child_start(self.threads):
            process.start()
        child_end.close()
        return _Worker(process, parent_end)

    def _assign(self, slot: int) -> None:
        worker = self.workers[slot]
        assert worker is not None
        if not self.pending:
            worker.job = None
            self.report(slot, None, "idle")
            with suppress(OSError):
                worker.conn.send(None)
            return
        index = self.pending.popleft()
        worker.job = index
        self.report(slot, self.jobs[index].label, "queued")
        with suppress(OSError):  # died before it could take the job: handled when its sentinel fires
            worker.conn.send((index, self.jobs[index]))

    def _finish(self, index: int, row: JobResult) -> None:
        self.rows[index] = row
        self.done(index, row)
        reason = self.stop_if(row) if self.stop_if is not None and self.pending else None
        if reason:
            from scrbench.benchmark.execution.runner import not_run_row

            while self.pending:
                queued = self.pending.popleft()
                self.rows[queued] = not_run_row(self.jobs[queued], reason)
                self.done(queued, self.rows[queued])

    def _handle(self, slot: int, message: tuple) -> None:
        worker = self.workers[slot]
        assert worker is not None
        kind, index, payload = message
        if kind == "phase":
            self.report(slot, self.jobs[index].label, payload)
        elif kind == "done":
            worker.job = None
            self._finish(index, payload)

    def _drain(self, slot: int) -> bool:
        """Read every message the worker has sent; False when its end of the pipe is closed."""
        worker = self.workers[slot]
        assert worker is not None
        try:
            while worker.conn.poll():
                self._handle(slot, worker.conn.recv())
        except (EOFError, OSError):
            return False
        return True

    def _buried(self, slot: int) -> None:
        """The worker of ``slot`` is gone: fail the job it held and start a successor if work is left."""
        worker = self.workers[slot]
        assert worker is not None
        worker.process.join(timeout=1.0)
        if worker.process.is_alive():  # its pipe broke but it lives on: it cannot be reached any more
            worker.process.kill()
            worker.process.join()
        if worker.job is not None:
            self._finish(worker.job, lost_row(self.jobs[worker.job], _death(worker.process.exitcode)))
            worker.job = None
        worker.conn.close()
        self.workers[slot] = None
        if self.pending:
            self.workers[slot] = self._start()
            self._assign(slot)
        else:
            self.report(slot, None, "idle")

    def run(self) -> list[JobResult]:
        if not self.jobs:
            return []
        try:
            for _ in range(self.n_workers):  # one by one: an interrupt meanwhile stops those started
                self.workers.append(self._start())
            for slot in range(self.n_workers):
                self._assign(slot)
            while any(w is not None and w.job is not None for w in self.workers):
                waitables: dict[Any, tuple[int, _Worker]] = {}
                for slot, w in enumerate(self.workers):
                    if w is not None and w.job is not None:
                        waitables[w.conn] = waitables[w.process.sentinel] = (slot, w)
                for ready in wait(list(waitables), timeout=PARENT_POLL_S):
                    slot, worker = waitables[ready]
                    if self.workers[slot] is not worker:  # its pipe and sentinel were both ready
                        continue
                    if not self._drain(slot) or not worker.process.is_alive():
                        self._buried(slot)
                    elif worker.job is None:  # a job is done: the next one (or the order to exit)
                        self._assign(slot)
        finally:
            self.stop()
        return [row for row in self.rows if row is not None]

    def stop(self) -> None:
        """End every worker: those still holding a job (an interrupt) are terminated at once, idle ones
        read the end of their pipe and exit; any left after the grace period are killed. Always waits
        for them all."""
        workers = [w for w in self.workers if w is not None]
        for w in workers:
            if w.job is not None and w.process.is_alive():
                w.process.terminate()
            w.conn.close()
        deadline = time.monotonic() + TERMINATE_GRACE_S
        for w in workers:
            w.process.join(timeout=max(0.0, deadline - time.monotonic()))
        for w in workers:
            if w.process.is_alive():
                w.process.kill()
                w.process.join()
        self.workers = []
