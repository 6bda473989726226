"""The default executor: one single-threaded pool worker per usable CPU, signals that reach every worker.

Fast: usable CPUs from affinity and cgroup (v1 and v2 trees made here); the executor chosen for a
machine; a real pool (spawned workers, a test plugin found through its entry point) running every job
once, single-threaded, with the same estimates as in this process; a worker killed mid-job failing
that job alone.
Slow: ``python -m scrbench.benchmark.cli run`` in its own process group, sent SIGINT (to the group,
as a terminal's Ctrl-C, or to the runner alone) or SIGTERM while both workers map: every process is
gone within seconds, the exit status is 130 / 143, what was committed is kept and a rerun completes
the suite; SIGKILL on the runner leaves no worker behind either. The pool default is deterministic
with real EGFS and ACE, and the suite cache changes no estimate.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from helpers.plugins import install_sleeper
from helpers.processes import processes_in_group, processes_with_env
from helpers.profiles import tiny_overrides_toml

from scrbench.benchmark.execution import executors
from scrbench.benchmark.execution.cpus import cgroup_cpu_limit, usable_cpus
from scrbench.benchmark.execution.signals import SIGINT_STATUS, SIGTERM_STATUS, Terminated, interrupted_status
from scrbench.datasets import synthetic
from scrbench.defaults import FAULT_ENV, FAULT_ONCE_ENV
from scrbench.errors import ScrbenchError

REPO = Path(__file__).resolve().parents[1]
TAG_ENV = "SCRBENCH_TEST_TAG"


# -- usable CPUs ---------------------------------------------------------------------------------------

def _cgroup_tree(tmp_path: Path, proc: str, files: dict[str, str]) -> tuple[Path, Path]:
    root = tmp_path / "cgroup"
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text + "\n")
    (tmp_path / "proc_cgroup").write_text(proc)
    return root, tmp_path / "proc_cgroup"


@pytest.mark.parametrize("proc, files, limit", [
    ("0::/job\n", {"job/cpu.max": "50000 100000"}, 0.5),
    ("0::/job\n", {"job/cpu.max": "max 100000"}, None),
    ("0::/a/b\n", {"a/cpu.max": "150000 100000", "a/b/cpu.max": "max 100000"}, 1.5),  # the parent's quota
    ("0::/a/b\n", {"a/cpu.max": "300000 100000", "a/b/cpu.max": "100000 100000"}, 1.0),
    ("0::/host/path\n", {"cpu.max": "200000 100000"}, 2.0),  # a container: the path is not under the mount
    ("4:cpu,cpuacct:/docker/x\n", {"cpu,cpuacct/docker/x/cpu.cfs_quota_us": "25000",
                                   "cpu,cpuacct/docker/x/cpu.cfs_period_us": "100000"}, 0.25),
    ("4:cpu,cpuacct:/\n", {"cpu,cpuacct/cpu.cfs_quota_us": "-1", "cpu,cpuacct/cpu.cfs_period_us": "100000"}, None),
    ("3:cpuset:/\n4:cpuacct:/\n", {"cpuacct/cpu.cfs_quota_us": "1000", "cpuacct/cpu.cfs_period_us": "1000"}, None),
    ("0::/job\n5:cpu:/\n", {"job/cpu.max": "300000 100000", "cpu/cpu.cfs_quota_us": "150000",
                            "cpu/cpu.cfs_period_us": "100000"}, 1.5),  # hybrid: the smaller limit wins
    ("", {}, None),
    ("0::/job\n", {"job/cpu.max": "garbage"}, None),
])
def test_cgroup_cpu_limit(proc, files, limit, tmp_path):
    root, proc_file = _cgroup_tree(tmp_path, proc, files)
    assert cgroup_cpu_limit(root, proc_file) == limit


def test_usable_cpus_is_the_affinity_capped_by_the_quota_rounded_up(tmp_path, monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {0, 1, 2, 3}, raising=False)
    for quota, expected in (("max 100000", 4), ("150000 100000", 2), ("50000 100000", 1), ("800000 100000", 4),
                            ("200000 100000", 2)):
        root, proc = _cgroup_tree(tmp_path / quota.replace(" ", "_"), "0::/job\n", {"job/cpu.max": quota})
        assert usable_cpus(root, proc) == expected, quota
    assert usable_cpus() >= 1  # this machine's own files


# -- which executor --------------------------------------------------------------------------------------

class _Job:
    def __init__(self, method: str = "ace", device: str | None = "cpu"):
        self.method, self.device = method, device


def test_executor_chosen_for_the_machine(monkeypatch):
    monkeypatch.setattr(executors, "usable_cpus", lambda: 4)
    jobs = [_Job() for _ in range(6)]
    assert executors.resolve_executor(jobs) == ("pool", 4)
    assert executors.resolve_executor(jobs, None, None) == ("pool", 4)
    assert executors.resolve_executor(jobs[:3]) == ("pool", 3)           # no idle workers
    assert executors.resolve_executor(jobs, "auto", 1) == ("inprocess", 1)  # --jobs 1: today's behaviour
    assert executors.resolve_executor(jobs, "auto", 2) == ("pool", 2)
    assert executors.resolve_executor(jobs, "inprocess") == ("inprocess", 1)
    assert executors.resolve_executor(jobs, "inprocess", 3) == ("pool", 3)
    assert executors.resolve_executor(jobs, "pool") == ("pool", 4)
    assert executors.resolve_executor(jobs, "submitit-local") == ("submitit-local", 1)
    monkeypatch.setattr(executors, "usable_cpus", lambda: 1)
    assert executors.resolve_executor(jobs) == ("inprocess", 1)            # one CPU: this process
    assert executors.resolve_executor(jobs, "pool") == ("inprocess", 1)
    with pytest.raises(ScrbenchError, match="--jobs must be at least 1"):
        executors.resolve_executor(jobs, "auto", 0)
    with pytest.raises(ScrbenchError, match="unknown executor 'threads'"):
        executors.resolve_executor(jobs, "threads")


def test_gpu_jobs_and_methods_of_this_process_only_stay_in_process(monkeypatch):
    from scrbench.methods import registry

    monkeypatch.setattr(executors, "usable_cpus", lambda: 4)
    monkeypatch.setattr(executors, "_on_gpu", lambda jobs: True)
    assert executors.resolve_executor([_Job(), _Job()]) == ("inprocess", 1)
    assert executors.resolve_executor([_Job(), _Job()], "auto", 2) == ("pool", 2)  # asked for: a pool
    monkeypatch.setattr(executors, "_on_gpu", lambda jobs: False)
    registry.available_methods()
    registry.register_method("made-here", lambda profile, device=None: None, origin="test:executors")
    try:
        assert executors.resolve_executor([_Job("made-here"), _Job()]) == ("inprocess", 1)
        with pytest.raises(ScrbenchError, match=r"'made-here' .* registered in this process only"):
            executors.resolve_executor([_Job("made-here"), _Job()], "auto", 2)
    finally:
        registry.reset_for_tests()


def test_exit_status_of_an_interrupt():
    assert interrupted_status(KeyboardInterrupt()) == (SIGINT_STATUS, "interrupted") == (130, "interrupted")
    assert interrupted_status(Terminated()) == (SIGTERM_STATUS, "terminated") == (143, "terminated")
    try:
        try:
            raise Terminated()
        except KeyboardInterrupt as exc:
            raise RuntimeError("click's Abort") from exc
    except RuntimeError as abort:
        assert interrupted_status(abort)[0] == 143
    assert interrupted_status(None)[0] == 130


# -- a real pool -----------------------------------------------------------------------------------------

def _scene(root: Path, kind: str, seed: int) -> Path:
    cfg = synthetic.SyntheticConfig(width=64, height=48, n_mapping=12, n_query=4)
    return Path(synthetic.generate_scene(kind, root / kind, seed=seed, config=cfg, progress=False))


@pytest.fixture(scope="module")
def scenes(tmp_path_factory) -> list[Path]:
    root = tmp_path_factory.mktemp("scenes")
    return [_scene(root, "outdoor", 1), _scene(root, "indoor", 2)]


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory) -> Path:
    return install_sleeper(tmp_path_factory.mktemp("plugin") / "site")


@pytest.fixture
def sleeper(plugin_site, monkeypatch):
    """The plugin on sys.path (spawned workers get the parent's sys.path) and on PYTHONPATH."""
    from scrbench.methods import registry

    monkeypatch.syspath_prepend(str(plugin_site))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(plugin_site), os.environ.get("PYTHONPATH", "")]))
    registry.reset_for_tests()
    assert registry.available_methods()["sleeper"].startswith("plugin:")
    yield "sleeper"
    registry.reset_for_tests()


def _plan(tmp_path: Path, scenes: list[Path], seeds=(0, 1), name: str = "db"):
    from scrbench.benchmark.execution.runner import plan_jobs
    from scrbench.benchmark.suites import Suite

    suite = Suite(name="pool", methods=("sleeper",), scenes=tuple(str(s) for s in scenes), seeds=tuple(seeds))
    return plan_jobs(suite, tmp_path / f"{name}.sqlite", tmp_path / "out", device="cpu")


def _stored(store: Path) -> dict[tuple, tuple]:
    """(method, scene, seed, frame) -> (estimated pose, inliers), and the model meta of each run."""
    from scrbench.benchmark.results.store import ResultStore

    out, metas = {}, {}
    with ResultStore(store) as db:
        runs = db.runs(status="done")
        for _, run in runs.iterrows():
            metas[(run["method"], run["scene"], int(run["seed"]))] = run["extra"]["model_meta"]
            for _, q in db.queries(int(run["run_id"])).iterrows():
                out[(run["method"], run["scene"], int(run["seed"]), q["frame_id"])] = (q["est_c2w"], int(q["inliers"]))
    return out, metas


def _assert_same_estimates(a: dict, b: dict) -> None:
    assert a and a.keys() == b.keys()
    for key in a:
        assert np.array_equal(a[key][0], b[key][0], equal_nan=True) and a[key][1] == b[key][1], key


def test_default_pool_runs_every_job_once_in_single_threaded_workers(sleeper, scenes, tmp_path, monkeypatch):
    from scrbench.benchmark.execution.executors import execute

    monkeypatch.setattr(executors, "usable_cpus", lambda: 2)
    jobs = _plan(tmp_path, scenes, seeds=(0, 1, 2))
    phases: list[tuple[int, str]] = []

    class Recording(executors.LocalPool):
        def __init__(self, jobs, workers, threads=1, report=None, **rest):
            def recording(worker, label, phase):
                phases.append((worker, phase))
                report(worker, label, phase)

            super().__init__(jobs, workers, threads, report=recording, **rest)

    monkeypatch.setattr(executors, "LocalPool", Recording)
    rows = execute(jobs)  # the default: a pool of one worker per usable CPU
    assert [(r["scene"], r["seed"], r["status"]) for r in rows] == [(j.scene_name, j.seed, "done") for j in jobs]
    estimates, metas = _stored(tmp_path / "db.sqlite")
    pids = {meta["pid"] for meta in metas.values()}
    assert len(pids) == 2 and os.getpid() not in pids
    assert all(meta["threads"] == {"torch": 1, "interop": 1, "cv2": 1, "omp_env": "1"} for meta in metas.values())
    assert {w for w, _ in phases} == {0, 1} and {"map", "localize", "record"} <= {p for _, p in phases}
    # the same jobs in this process give the same estimates (two pool runs of real methods: the slow test)
    inprocess = execute(_plan(tmp_path, scenes, seeds=(0, 1, 2), name="inprocess"), executor="inprocess")
    assert [r["status"] for r in inprocess] == ["done"] * len(jobs)
    _assert_same_estimates(estimates, _stored(tmp_path / "inprocess.sqlite")[0])


@pytest.mark.slow  # two pool runs and a successor worker: about a minute on two loaded cores
def test_a_killed_worker_fails_its_job_alone(sleeper, scenes, tmp_path, monkeypatch):
    from scrbench.benchmark.execution.executors import execute

    monkeypatch.setenv(FAULT_ENV, "sleeper:map")
    monkeypatch.setenv(FAULT_ONCE_ENV, str(tmp_path / "fired"))
    jobs = _plan(tmp_path, scenes, seeds=(0, 1))
    rows = execute(jobs, executor="pool", workers=2)
    assert (tmp_path / "fired").exists()
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(failed) == 1 and failed[0]["error"] == "executor: worker process killed by SIGKILL"
    assert sorted(r["status"] for r in rows) == ["done", "done", "done", "failed"]
    _, metas = _stored(tmp_path / "db.sqlite")
    assert len({m["pid"] for m in metas.values()}) >= 2  # a successor took over the dead worker's place
    monkeypatch.delenv(FAULT_ENV)
    again = execute(jobs, executor="pool", workers=2)
    assert sorted(r["status"] for r in again) == ["cached", "cached", "cached", "done"]


def test_a_pool_starts_no_job_after_the_store_refused_one(sleeper, scenes, tmp_path):
    """The rule of every executor (``runner.stops_suite``): once a job's row says the store refused
    its write, no queued job starts; each is reported as skipped with the reason."""
    from scrbench.benchmark.execution.pool import LocalPool

    jobs = _plan(tmp_path, scenes, seeds=(0, 1))
    seen: list[dict] = []

    def stop_after_first(row):
        seen.append(row)
        return "stopped: the store refused a write" if len(seen) == 1 else None

    rows = LocalPool(jobs, 1, 1, stop_if=stop_after_first).run()
    assert [r.status for r in rows] == ["done"] + ["skipped"] * (len(jobs) - 1)
    assert all(r.error == "stopped: the store refused a write" for r in rows[1:])
    _, metas = _stored(tmp_path / "db.sqlite")
    assert len(metas) == 1  # the one job that ran; none after it


# -- slow: signals to a real `scrbench run` ----------------------------------------------------------------

def _suite_file(tmp_path: Path, scenes: list[Path], methods=("sleeper",), seeds: int = 4, extra: str = "") -> Path:
    path = tmp_path / "suite.toml"
    path.write_text(f'name = "signals"\nmethods = {json.dumps(list(methods))}\n'
                    f'scenes = {json.dumps([str(s) for s in scenes])}\nseeds = {seeds}\nprofile = "cpu"\n{extra}')
    return path


@pytest.fixture
def tag():
    """A tag in the environment of every process the test starts; whatever still carries it at the end
    (only when the test failed) is killed, so a failure does not leave sleepers running."""
    value = uuid.uuid4().hex
    yield value
    for pid in processes_with_env(TAG_ENV, value):
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)


def _runner_env(plugin_site: Path, tag: str, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in (FAULT_ENV, FAULT_ONCE_ENV)}
    env["PYTHONPATH"] = os.pathsep.join([str(plugin_site), env.get("PYTHONPATH", "")])
    env[TAG_ENV] = tag
    env.update(extra)
    return env


def _args(suite: Path, folder: Path, *extra: str, store: str = "db.sqlite", out: str = "out") -> list[str]:
    return [sys.executable, "-m", "scrbench.benchmark.cli", "run", "--suite", str(suite), "--store",
            str(folder / store), "--out", str(folder / out), "--json", "--no-report", *extra]


def _done(store: Path) -> dict[tuple, int]:
    """(scene, seed) -> run id of the done runs ({} while the runner has not made the store yet)."""
    if not store.exists():
        return {}
    db = sqlite3.connect(f"file:{store}?mode=ro", uri=True)
    try:
        return {(s, seed): run_id for run_id, s, seed in
                db.execute("SELECT id, scene, seed FROM runs WHERE status = 'done'").fetchall()}
    except sqlite3.OperationalError:  # no tables yet
        return {}
    finally:
        db.close()


def _wait_gone(tag: str, pgid: int, seconds: float) -> list[int]:
    deadline = time.monotonic() + seconds
    left = processes_with_env(TAG_ENV, tag) + processes_in_group(pgid)
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = processes_with_env(TAG_ENV, tag) + processes_in_group(pgid)
    return sorted(set(left))


def _start_and_wait_for_two_mapping(suite: Path, tmp_path: Path, env: dict[str, str]) -> subprocess.Popen:
    """The runner in a process group of its own, once both workers are inside a slow job (seed >= 1:
    the first job of the first scene, seed 0, is quick and committed by then)."""
    proc = subprocess.Popen(_args(suite, tmp_path, "--jobs", "2"), env=env, cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            # a shell's background job ignores SIGINT, and Python then keeps ignoring it
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    started = Path(env["SLEEPER_STARTED"])
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        slow = [p for p in started.glob("*") if int(p.name.rsplit("-", 2)[1]) >= 1] if started.is_dir() else []
        if len(slow) >= 2 and _done(tmp_path / "db.sqlite"):
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the runner ended before it could be signalled"
    return proc


SIGNALS = {  # case -> (signal, sent to the whole group?, exit status, last line of stderr)
    "Ctrl-C (SIGINT to the process group)": (signal.SIGINT, True, 130, ("aborted", "interrupted")),
    "kill -INT runner": (signal.SIGINT, False, 130, ("aborted", "interrupted")),
    "kill -TERM runner": (signal.SIGTERM, False, 143, ("terminated",)),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(SIGNALS))
def test_a_signal_stops_every_worker_and_the_rerun_completes(case, plugin_site, scenes, tmp_path, tag):
    sig, group, status, last_lines = SIGNALS[case]
    suite = _suite_file(tmp_path, scenes, seeds=4)  # 2 scenes x 4 seeds = 8 jobs of 60 s but the first
    env = _runner_env(plugin_site, tag, SLEEPER_MAP_SECONDS="60", SLEEPER_STARTED=str(tmp_path / "started"),
                      SLEEPER_QUICK_SEEDS="1")
    proc = _start_and_wait_for_two_mapping(suite, tmp_path, env)
    assert len(processes_in_group(proc.pid)) >= 3  # the runner and its two workers
    committed = _done(tmp_path / "db.sqlite")
    t0 = time.monotonic()
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=60)
    stopped = time.monotonic() - t0
    left = _wait_gone(tag, proc.pid, 5.0)
    assert not left, f"processes left after {case}: {left}"
    assert proc.returncode == status, stderr[-3000:]
    assert stopped < 10, f"the runner took {stopped:.1f} s to stop"
    assert stderr.strip().splitlines()[-1] in last_lines and "Traceback" not in stderr, stderr[-3000:]
    assert _done(tmp_path / "db.sqlite") == committed and len(committed) >= 1  # kept, nothing half-written
    rerun = subprocess.run(_args(suite, tmp_path, "--jobs", "2"), env=_runner_env(plugin_site, tag), cwd=tmp_path,
                           capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    rows = json.loads(rerun.stdout)
    assert sorted(r["status"] for r in rows) == sorted(["cached"] * len(committed) + ["done"] * (8 - len(committed)))
    after = _done(tmp_path / "db.sqlite")
    assert len(after) == 8 and all(after[k] == v for k, v in committed.items())
    assert not _wait_gone(tag, proc.pid, 5.0)


@pytest.mark.slow
def test_sigkill_on_the_runner_leaves_no_worker_behind(plugin_site, scenes, tmp_path, tag):
    suite = _suite_file(tmp_path, scenes, seeds=4)
    env = _runner_env(plugin_site, tag, SLEEPER_MAP_SECONDS="60", SLEEPER_STARTED=str(tmp_path / "started"),
                      SLEEPER_QUICK_SEEDS="1")
    proc = _start_and_wait_for_two_mapping(suite, tmp_path, env)
    proc.kill()
    proc.communicate(timeout=60)
    assert not _wait_gone(tag, proc.pid, 5.0)  # each worker saw its parent vanish and exited


# -- slow: determinism of the pool default with real methods, and of the cache ------------------------------

def _estimates(store: Path) -> dict:
    return _stored(store)[0]


@pytest.mark.slow
def test_pool_runs_are_bit_identical_and_the_cache_changes_no_estimate(tmp_path):
    scene = _scene(tmp_path / "scene", "outdoor", 1)
    tiny = tiny_overrides_toml(buffer_size=4000, samples_per_image=400, batch_size=1000)
    suite = _suite_file(tmp_path, [scene], methods=("egfs", "ace"), seeds=2, extra=tiny)
    env = {k: v for k, v in os.environ.items() if k not in (FAULT_ENV, FAULT_ONCE_ENV)}

    def run(*extra: str, store: str, out: str) -> list[dict]:
        done = subprocess.run(_args(suite, tmp_path, "--jobs", "2", "--device", "cpu", *extra, store=store, out=out),
                              env=env, cwd=tmp_path, capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, done.stderr[-3000:]
        return json.loads(done.stdout), done.stderr

    first, _ = run(store="a.sqlite", out="shared")           # fills shared/cache
    second, err = run(store="b.sqlite", out="shared")        # reads it back
    uncached, _ = run("--no-cache", store="c.sqlite", out="c")
    assert [r["status"] for r in first + second + uncached] == ["done"] * 12
    egfs = [r for r in second if r["method"] == "egfs"]
    assert all(r["cache_hits"] > 0 and r["cache_misses"] == 0 for r in egfs), egfs
    assert "cache: " in err and " hits, 0 misses" in err
    assert all(r.get("cache_hits") is None for r in uncached)
    a, b, c = (_estimates(tmp_path / name) for name in ("a.sqlite", "b.sqlite", "c.sqlite"))
    _assert_same_estimates(a, b)
    _assert_same_estimates(a, c)
