"""Faults and interruptions, with nothing lost.

A test-only plugin (``TOY_PLUGIN`` below, written into a temporary folder) provides tiny methods that
train in milliseconds, can die for real half-way through training or localization (through
``scrbench.faults.fault_point``), run out of memory, report divergence, or return garbage poses.

Fast (default set): the runner's failure recording, in process; a SIGKILL inside the store's write
transaction (a tiny child process); RANSAC on garbage; the trainer's NaN detection.
Slow: ``scrbench run`` in subprocesses killed with SIGKILL during training, localization and the
store write, then rerun; two writers at once (process pool, submitit's local executor, two separate
runners); a pool worker killed; the same with ACE.

After every scenario ``assert_store_sound`` checks the store the way a suspicious user would: SQLite
integrity, every done run has exactly n_queries query rows and a summary, no orphan rows, no key
done twice.
"""

from __future__ import annotations

import errno
import importlib.util
import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from helpers.cli import run_cli
from helpers.profiles import TINY as TINY_PROFILE
from helpers.profiles import tiny_overrides_toml

from scrbench.datasets import synthetic
from scrbench.faults import FAULT_ENV, FAULT_ONCE_ENV

REPO = Path(__file__).resolve().parents[1]

TOY_PLUGIN = textwrap.dedent('''
    """Test-only scrbench methods for the reliability tests."""
    import os
    import time
    from dataclasses import dataclass

    import numpy as np

    from scrbench.faults import fault_point
    from scrbench.methods.base import Estimate, Method, Model


    @dataclass(frozen=True)
    class ToyConfig:
        behaviour: str = "ok"
        seed: int = 0


    class Toy(Method):
        """Model = the mapping poses; each query gets a mapping pose. Sleeps on request
        (TOY_MAP_SECONDS, TOY_QUERY_SECONDS) so that runs overlap or can be killed mid-way."""

        family = "toy"

        def map(self, scene, workdir, seed=0):
            behaviour = self.config.behaviour
            if behaviour == "torch-oom":
                import torch
                raise torch.OutOfMemoryError("CUDA out of memory. Tried to allocate 20.00 GiB")
            if behaviour == "torch-alloc":  # a real allocation failure of torch's CPU allocator
                import torch
                torch.empty((10**13, 64), dtype=torch.float16)
            if behaviour == "memory":
                raise MemoryError("cannot allocate 8 GiB for the training buffer")
            if behaviour == "diverge":
                raise FloatingPointError("training loss is NaN at iteration 3")
            poses = np.stack([f.cam_to_world for f in scene.mapping])
            path = workdir / "toy.bin"
            with open(path, "wb") as fh:
                fh.write(poses[: len(poses) // 2].tobytes())  # half the model is on disk ...
                fh.flush()
                time.sleep(float(os.environ.get("TOY_MAP_SECONDS", "0")))
                fault_point("toy:map")  # ... when the runner dies during training
                fh.write(poses[len(poses) // 2:].tobytes())
            return Model([path], {"backbone": "none", "n_poses": len(poses)})

        def localize(self, model, frames):
            poses = np.fromfile(model.files[0]).reshape(-1, 4, 4)
            if len(poses) != model.meta["n_poses"]:  # someone else rewrote the model under our feet
                raise RuntimeError(f"model file {model.files[0]} holds {len(poses)} poses, not "
                                   f"{model.meta['n_poses']}")
            garbage = [None, np.full((4, 4), np.nan), np.zeros((4, 4)), np.full((4, 4), np.inf),
                       np.arange(16.0).reshape(4, 4)]
            out = []
            for i, frame in enumerate(frames):
                if i == 1:
                    fault_point("toy:localize")  # one query localized, the others not
                time.sleep(float(os.environ.get("TOY_QUERY_SECONDS", "0")))
                if self.config.behaviour == "garbage":
                    pose = garbage[i % len(garbage)]
                else:
                    pose = poses[i % len(poses)]
                out.append(Estimate(frame.id, pose, inliers=100, seconds=1e-3))
            if self.config.behaviour == "short":
                out = out[:-1]
            return out


    def _factory(behaviour):
        def create(profile, device=None):
            return Toy("toy", ToyConfig(behaviour))
        return create


    create_ok = _factory("ok")
    create_torch_oom = _factory("torch-oom")
    create_memory = _factory("memory")
    create_torch_alloc = _factory("torch-alloc")
    create_diverge = _factory("diverge")
    create_garbage = _factory("garbage")
    create_short = _factory("short")
''')

#: method name -> factory attribute in the plugin module
TOY_METHODS = {"toy": "create_ok", "toy-torch-oom": "create_torch_oom", "toy-memory": "create_memory",
               "toy-torch-alloc": "create_torch_alloc",
               "toy-diverge": "create_diverge", "toy-garbage": "create_garbage", "toy-short": "create_short"}
N_MAPPING, N_QUERY = 12, 4


# -- fixtures ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory) -> Path:
    """The plugin laid out as pip installs it (module + dist-info with the entry points)."""
    site = tmp_path_factory.mktemp("toy-plugin")
    (site / "scrbench_toy.py").write_text(TOY_PLUGIN)
    dist = site / "scrbench_toy-0.1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: scrbench-toy\nVersion: 0.1.0\n")
    (dist / "entry_points.txt").write_text(
        "[scrbench.methods]\n" + "".join(f"{n} = scrbench_toy:{a}\n" for n, a in TOY_METHODS.items()))
    return site


@pytest.fixture(scope="module")
def toy_registered(plugin_site):
    """The toy methods registered in this process (for the in-process runner tests)."""
    from scrbench.methods import registry

    spec = importlib.util.spec_from_file_location("scrbench_toy", plugin_site / "scrbench_toy.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    registry.available_methods()  # load the built-ins first
    for name, attr in TOY_METHODS.items():
        registry.register_method(name, getattr(module, attr), origin="test:reliability")
    yield
    registry.reset_for_tests()


def _synthetic(root: Path, kind: str, seed: int) -> Path:
    cfg = synthetic.SyntheticConfig(width=64, height=48, n_mapping=N_MAPPING, n_query=N_QUERY)
    return Path(synthetic.generate_scene(kind, root / kind, seed=seed, config=cfg, progress=False))


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    return _synthetic(tmp_path_factory.mktemp("scene"), "outdoor", 1)


@pytest.fixture(scope="module")
def scenes(scene, tmp_path_factory) -> list[Path]:
    return [scene, _synthetic(tmp_path_factory.mktemp("scene"), "indoor", 2)]


def _env(plugin_site: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in (FAULT_ENV, FAULT_ONCE_ENV)}
    env["PYTHONPATH"] = os.pathsep.join([str(plugin_site), str(REPO), env.get("PYTHONPATH", "")])
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", **extra)
    return env


# -- checks --------------------------------------------------------------------------------------------

def assert_store_sound(path: Path, n_queries: int | None = N_QUERY) -> list[tuple]:
    """Integrity, no half-written run, no orphans, no key done twice; returns the done runs' keys."""
    db = sqlite3.connect(path)
    try:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert db.execute("PRAGMA foreign_key_check").fetchall() == []
        orphans = db.execute("SELECT COUNT(*) FROM queries WHERE run_id NOT IN (SELECT id FROM runs)").fetchone()[0]
        orphans += db.execute("SELECT COUNT(*) FROM summaries WHERE run_id NOT IN (SELECT id FROM runs)").fetchone()[0]
        assert orphans == 0
        done = db.execute("SELECT id, suite, method, config_hash, scene, scene_fingerprint, seed FROM runs "
                          "WHERE status = 'done'").fetchall()
        for run_id, *_ in done:
            rows = db.execute("SELECT COUNT(*) FROM queries WHERE run_id = ?", (run_id,)).fetchone()[0]
            expected = n_queries if n_queries is not None else db.execute(
                "SELECT value FROM summaries WHERE run_id = ? AND key = 'n_queries'", (run_id,)).fetchone()[0]
            assert rows == expected, f"run {run_id}: {rows} query rows, expected {expected}"
            assert db.execute("SELECT COUNT(*) FROM summaries WHERE run_id = ?", (run_id,)).fetchone()[0] > 0
        keys = [tuple(r[1:]) for r in done]
        assert len(keys) == len(set(keys)), "a job is recorded as done twice"
        failed = db.execute("SELECT COUNT(*) FROM queries JOIN runs ON runs.id = queries.run_id "
                            "WHERE runs.status = 'failed'").fetchone()[0]
        assert failed == 0, "a failed run has query rows"
        return keys
    finally:
        db.close()


def _done_runs(path: Path) -> dict[tuple, int]:
    db = sqlite3.connect(path)
    try:
        rows = db.execute("SELECT id, method, scene, seed FROM runs WHERE status = 'done'").fetchall()
    finally:
        db.close()
    return {(m, s, seed): run_id for run_id, m, s, seed in rows}


# -- fast: the runner records failures, in process ---------------------------------------------------

def _jobs(tmp_path: Path, methods: tuple[str, ...], scenes: list[Path], seeds=(0,)):
    from scrbench.benchmark.execution.runner import plan_jobs
    from scrbench.benchmark.suites import Suite

    suite = Suite(name="reliability", methods=methods, scenes=tuple(str(s) for s in scenes), seeds=tuple(seeds))
    return plan_jobs(suite, tmp_path / "db.sqlite", tmp_path / "out")


@pytest.mark.parametrize("method, reason", [
    ("toy-torch-oom", r"out of memory: CUDA out of memory\. Tried to allocate 20\.00 GiB"),
    ("toy-torch-alloc", r"out of memory: .*can't allocate memory: you tried to allocate 1280000000000000 bytes.*"),
    ("toy-memory", r"out of memory: cannot allocate 8 GiB for the training buffer"),
    ("toy-diverge", r"FloatingPointError: training loss is NaN at iteration 3"),
    ("toy-short", r"ScrbenchError: method 'toy-short': 3 estimates for 4 queries \(no estimate for frame '.+'\)"),
])
def test_failing_job_is_recorded_with_its_reason_and_the_suite_goes_on(method, reason, toy_registered, scene,
                                                                        tmp_path):
    from scrbench.benchmark.execution.executors import execute
    from scrbench.benchmark.results.store import ResultStore

    jobs = _jobs(tmp_path, ("toy", method, "toy"), [scene], seeds=(0,))
    # "toy" twice in the suite is one job key: the planner keeps it twice, the second is served from the store
    rows = execute(jobs)
    assert [r["status"] for r in rows] == ["done", "failed", "cached"]
    assert re.fullmatch(reason, rows[1]["error"]), rows[1]["error"]
    with ResultStore(tmp_path / "db.sqlite") as db:
        runs = db.runs()
    failed = runs[runs["status"] == "failed"]
    assert list(failed["method"]) == [method] and list(failed["error"]) == [rows[1]["error"]]
    assert "Traceback" in failed.iloc[0]["extra"]["traceback"]  # the details are kept with the run
    assert_store_sound(tmp_path / "db.sqlite")


def test_ace_out_of_memory_is_a_failed_job(toy_registered, scene, tmp_path):
    """The real ACE asked for a training buffer no machine has: torch's allocator fails at once, the job
    is recorded as failed "out of memory", and the next job of the suite runs."""
    from scrbench.benchmark.execution.executors import execute
    from scrbench.benchmark.execution.runner import plan_jobs
    from scrbench.benchmark.suites import Suite
    suite = Suite(name="oom", methods=("ace", "toy"), scenes=(str(scene),),
                  profile_overrides={"buffer_size": 10**11, "image_height": 48})
    rows = execute(plan_jobs(suite, tmp_path / "db.sqlite", tmp_path / "out", device="cpu"))
    assert [(r["method"], r["status"]) for r in rows] == [("ace", "failed"), ("toy", "done")]
    assert rows[0]["error"].startswith("out of memory: ") and "allocate" in rows[0]["error"], rows[0]["error"]
    assert_store_sound(tmp_path / "db.sqlite")


def test_garbage_poses_fail_the_job_naming_the_field(toy_registered, scene, tmp_path):
    """None (not localized) is a pose a method may return; NaN, zero, infinite and non-rotation matrices
    are not: the job fails with one line naming the method, the frame and the field, nothing crashes,
    and the store stays sound (``methods.base.check_estimates``)."""
    from scrbench.benchmark.execution.executors import execute
    from scrbench.benchmark.results.store import ResultStore

    (row,) = execute(_jobs(tmp_path, ("toy-garbage",), [scene]))
    assert row["status"] == "failed", row
    assert re.fullmatch(r"ScrbenchError: method 'toy-garbage': estimate for frame '.+': cam_to_world holds NaN or "
                        r"infinite values \(a query that was not localized is cam_to_world=None\)", row["error"])
    with ResultStore(tmp_path / "db.sqlite") as db:
        assert list(db.runs()["status"]) == ["failed"]
    assert_store_sound(tmp_path / "db.sqlite")


def test_pose_solver_on_garbage_correspondences_fails_without_raising():
    """RANSAC on noise, on too few points, on NaN: a failed pose, never an exception."""
    from scrbench.methods.common.pose_solver import PoseSolver

    rng = np.random.default_rng(0)
    K = np.array([[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]])
    cases = {
        "noise": (rng.uniform(0, 64, (500, 2)), rng.normal(0, 1e3, (500, 3))),
        "too few": (rng.uniform(0, 64, (3, 2)), rng.normal(0, 1, (3, 3))),
        "all NaN": (np.full((200, 2), np.nan), np.full((200, 3), np.nan)),
        "degenerate (one point)": (np.full((200, 2), 10.0), np.ones((200, 3))),
        "empty": (np.zeros((0, 2)), np.zeros((0, 3))),
    }
    for backend in ("opencv", "pycolmap"):
        solver = PoseSolver(backend)
        for name, (p2, p3) in cases.items():
            result = solver.solve(p2, p3, K)
            if not result.failed:  # noise may give *a* pose; it must at least be finite
                assert np.isfinite(result.cam_to_world).all(), (backend, name)


def _nan_loss(head, batch, tau, profile):
    import torch

    out = head(batch.features)
    return out.sum() * float("nan"), torch.ones(len(out), dtype=torch.bool)


def test_trainer_reports_a_nan_loss(tmp_path):
    import torch
    from helpers.methods import TinyBackbone, planar_scene

    from scrbench.methods.common.buffer import fill_buffer
    from scrbench.methods.common.heads import RegressionHead
    from scrbench.methods.common.trainer import HeadTrainer, TrainingDiverged

    profile = TINY_PROFILE.replace(image_height=64, buffer_size=400, batch_size=200, head_width=16)
    scene = planar_scene(tmp_path / "wall", n_mapping=2, n_queries=1)
    buf = fill_buffer(scene.mapping, TinyBackbone(), profile, "cpu", seed=0, progress=False)
    head = RegressionHead(16, profile.head_width, 1, torch.zeros(3))
    trainer = HeadTrainer(head, profile, 1, len(buf), "cpu", loss_fn=_nan_loss)
    with pytest.raises(TrainingDiverged, match=r"training diverged: non-finite loss \(nan\)"):
        trainer.train_epochs(buf, 1, progress=False)


_STORE_KILL_CHILD = textwrap.dedent('''
    import sys, time
    import numpy as np
    from scrbench.benchmark.scoring.records import QueryResults
    from scrbench.benchmark.results.store import ResultStore, RunRecord

    def run(seed):
        return RunRecord(suite="s", method="m", family="f", config={}, config_hash="h", scene="sc",
                         dataset="d", seed=seed, profile="p", code_version="0", device="cpu", host="h",
                         backbone=None, started_at=time.time(), finished_at=time.time(), status="done")

    n = 50
    res = QueryResults([f"q{i}" for i in range(n)], np.tile(np.eye(4), (n, 1, 1)),
                       np.tile(np.eye(4), (n, 1, 1)), np.zeros(n, np.int64), np.zeros(n))
    with ResultStore(sys.argv[1]) as db:
        for seed in range(3):
            db.record(run(seed), res, {"median_t_cm": 0.0})
            print(seed, flush=True)
''')


def test_sigkill_inside_the_store_transaction_leaves_nothing_half_written(tmp_path):
    """A real SIGKILL between inserting the rows of a run and committing them: the run is absent,
    the runs committed before it are intact, and the store takes new writes."""
    store = tmp_path / "db.sqlite"
    env = {k: v for k, v in os.environ.items() if k not in (FAULT_ENV, FAULT_ONCE_ENV)}
    env[FAULT_ENV] = "store:record@2"
    child = subprocess.run([sys.executable, "-c", _STORE_KILL_CHILD, str(store)], env=env, cwd=REPO,
                           capture_output=True, text=True, timeout=120)
    assert child.returncode == -signal.SIGKILL, child.stderr
    assert child.stdout.split() == ["0"]  # the first run committed, the second died uncommitted
    keys = assert_store_sound(store, n_queries=50)
    assert [k[-1] for k in keys] == [0]
    env.pop(FAULT_ENV)
    again = subprocess.run([sys.executable, "-c", _STORE_KILL_CHILD, str(store)], env=env, cwd=REPO,
                           capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert sorted(k[-1] for k in assert_store_sound(store, n_queries=50)) == [0, 1, 2]


# -- slow: `scrbench run` killed and rerun -------------------------------------------------------------

def _suite(tmp_path: Path, scenes: list[Path], methods=("toy",), seeds=2, extra: str = "") -> Path:
    path = tmp_path / "suite.toml"
    path.write_text(f'name = "faults"\nmethods = {json.dumps(list(methods))}\n'
                    f'scenes = {json.dumps([str(s) for s in scenes])}\nseeds = {seeds}\nprofile = "cpu"\n{extra}')
    return path


def _run_args(suite: Path, tmp_path: Path, *extra: str, out: str = "out") -> list[str]:
    # in this process unless a test asks for a pool (the fault points count per process)
    return [sys.executable, "-m", "scrbench.benchmark.cli", "run", "--suite", str(suite), "--store",
            str(tmp_path / "db.sqlite"), "--out", str(tmp_path / out), "--json", "--no-report", "--jobs", "1",
            *extra]


def _run(args: list[str], env: dict[str, str], cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(args, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)


KILLS = {  # (ACE variants at the end of this file)
    # fault point -> (spec, jobs finished before the kill, with the in-process executor)
    "training": ("toy:map@3", 2),
    "localization (plugin)": ("toy:localize@2", 1),
    "localization (runner)": ("runner:localize@4", 3),
    "store write": ("store:record@2", 1),
}


@pytest.mark.slow
@pytest.mark.parametrize("where", list(KILLS))
def test_killed_runner_resumes_and_keeps_every_finished_job_once(where, plugin_site, scenes, tmp_path):
    spec, finished = KILLS[where]
    suite = _suite(tmp_path, scenes, seeds=2)  # 2 scenes x 2 seeds = 4 jobs
    store = tmp_path / "db.sqlite"
    killed = _run(_run_args(suite, tmp_path), _env(plugin_site, **{FAULT_ENV: spec}), tmp_path)
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-2000:]
    assert len(assert_store_sound(store)) == finished
    before = _done_runs(store)
    rerun = _run(_run_args(suite, tmp_path), _env(plugin_site), tmp_path)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    rows = json.loads(rerun.stdout)
    assert sorted(r["status"] for r in rows) == sorted(["cached"] * finished + ["done"] * (4 - finished))
    after = _done_runs(store)
    assert len(assert_store_sound(store)) == 4 and len(after) == 4
    assert all(after[k] == v for k, v in before.items())  # finished jobs kept, not redone
    again = json.loads(_run(_run_args(suite, tmp_path), _env(plugin_site), tmp_path).stdout)
    assert [r["status"] for r in again] == ["cached"] * 4


@pytest.mark.slow
def test_ctrl_c_during_training_is_one_line_and_resumable(plugin_site, scenes, tmp_path):
    """SIGINT (Ctrl-C) while the second job trains: exit status 130, "interrupted", no traceback, the
    first job kept, nothing of the second; the rerun completes the suite (click reports Ctrl-C as "aborted")."""
    suite = _suite(tmp_path, scenes, seeds=2)
    proc = subprocess.Popen(_run_args(suite, tmp_path), env=_env(plugin_site, TOY_MAP_SECONDS="2"), cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # a shell's background job ignores SIGINT, and Python then keeps ignoring it
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 300
    while len(list((tmp_path / "out" / "models").rglob("toy.bin"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr[-3000:]
    assert stderr.strip().splitlines()[-1] in ("interrupted", "aborted") and "Traceback" not in stderr
    assert len(assert_store_sound(tmp_path / "db.sqlite")) == 1
    rerun = _run(_run_args(suite, tmp_path), _env(plugin_site), tmp_path)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert len(assert_store_sound(tmp_path / "db.sqlite")) == 4


@pytest.mark.slow
@pytest.mark.parametrize("executor", [["--executor", "pool", "--jobs", "2"], ["--executor", "submitit-local"]],
                         ids=["pool", "submitit-local"])
def test_parallel_writers_lose_and_duplicate_nothing(executor, plugin_site, scenes, tmp_path):
    suite = _suite(tmp_path, scenes, seeds=3)  # 6 jobs, writing while the others train
    env = _env(plugin_site, TOY_MAP_SECONDS="0.3", TOY_QUERY_SECONDS="0.05")
    out = _run(_run_args(suite, tmp_path, *executor), env, tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    rows = json.loads(out.stdout)
    assert [r["status"] for r in rows] == ["done"] * 6
    assert len(set(r["run_id"] for r in rows)) == 6
    assert len(assert_store_sound(tmp_path / "db.sqlite")) == 6


@pytest.mark.slow
def test_two_runners_on_one_suite_at_once(plugin_site, scenes, tmp_path):
    """Two `scrbench run` processes on the same suite, store and output folder, the second started while
    the first trains its first job: each job is done once in the store, and both runners end
    successfully reporting the same run ids (the second waits for, then reuses, the first's jobs)."""
    suite = _suite(tmp_path, scenes, seeds=2)
    env = _env(plugin_site, TOY_MAP_SECONDS="1.5")

    def start() -> subprocess.Popen:
        return subprocess.Popen(_run_args(suite, tmp_path), env=env, cwd=tmp_path, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)

    first = start()
    deadline = time.monotonic() + 120
    while not any((tmp_path / "out" / "models").rglob("toy.bin")) and time.monotonic() < deadline:
        time.sleep(0.02)
    procs = [first, start()]
    results = [p.communicate(timeout=600) for p in procs]
    for p, (stdout, stderr) in zip(procs, results, strict=True):
        assert p.returncode == 0, stderr[-3000:] + stdout
    ids = [sorted(r["run_id"] for r in json.loads(stdout)) for stdout, _ in results]
    assert ids[0] == ids[1] and len(set(ids[0])) == 4
    assert len(assert_store_sound(tmp_path / "db.sqlite")) == 4


@pytest.mark.slow
@pytest.mark.parametrize("executor", [["--jobs", "2"], ["--executor", "submitit-local"]],
                         ids=["pool", "submitit-local"])
def test_killed_worker_is_a_failed_job_and_the_rerun_completes(executor, plugin_site, scenes, tmp_path):
    """One worker (a pool process, a submitit job) SIGKILLed half-way through training: the runner
    reports failed jobs (exit status = their number, no traceback) and the rerun completes the suite."""
    suite = _suite(tmp_path, scenes, seeds=2)
    env = _env(plugin_site, **{FAULT_ENV: "toy:map", FAULT_ONCE_ENV: str(tmp_path / "fired")})
    out = _run(_run_args(suite, tmp_path, *executor), env, tmp_path)
    assert (tmp_path / "fired").exists()
    assert 0 < out.returncode < 5, out.stderr[-3000:]
    assert "Traceback" not in out.stderr
    rows = json.loads(out.stdout)
    assert len(rows) == 4 and any(r["status"] == "failed" and r["error"].startswith("executor: ") for r in rows)
    assert_store_sound(tmp_path / "db.sqlite")
    rerun = _run(_run_args(suite, tmp_path, *executor), env, tmp_path)  # the fault is spent
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert len(assert_store_sound(tmp_path / "db.sqlite")) == 4


# -- slow: the same with ACE ---------------------------------------------------------------------------

ACE_TINY = tiny_overrides_toml(buffer_size=4000, samples_per_image=400, batch_size=1000)
#: For the timed kill: the tiny profile's 2 epochs train in about 0.1 s, over before a kill 0.2 s into
#: training lands; 200 epochs train for about 2 s.
ACE_TINY_LONG = tiny_overrides_toml(buffer_size=4000, samples_per_image=400, batch_size=1000, epochs=200)



@pytest.mark.slow
@pytest.mark.parametrize("where", ["training (timed kill)", "localization", "store write"])
def test_ace_run_killed_and_resumed(where, plugin_site, scenes, tmp_path):
    timed = where == "training (timed kill)"
    suite = _suite(tmp_path, scenes[:1], methods=("ace",), seeds=2, extra=ACE_TINY_LONG if timed else ACE_TINY)
    store = tmp_path / "db.sqlite"
    if not timed:
        spec = "store:record@2" if where == "store write" else "runner:localize@2"
        killed = _run(_run_args(suite, tmp_path), _env(plugin_site, **{FAULT_ENV: spec}), tmp_path)
        assert killed.returncode == -signal.SIGKILL, killed.stderr[-2000:]
        assert len(assert_store_sound(store)) == 1
    else:
        proc = subprocess.Popen(_run_args(suite, tmp_path), env=_env(plugin_site), cwd=tmp_path,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        models = tmp_path / "out" / "models" / "faults" / "ace"
        deadline = time.monotonic() + 300
        while not any(models.glob("*/seed1-*")) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)  # seed 1's model folder appears as its training starts
        t_seen = time.monotonic()
        time.sleep(0.2)
        assert proc.poll() is None, "the runner ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        late = time.monotonic() - t_seen
        assert len(assert_store_sound(store)) == 1, f"killed {late:.2f} s after seed 1's training began"
    before = _done_runs(store)
    rerun = _run(_run_args(suite, tmp_path), _env(plugin_site), tmp_path)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert sorted(r["status"] for r in json.loads(rerun.stdout)) == ["cached", "done"]
    after = _done_runs(store)
    assert len(assert_store_sound(store)) == 2 and all(after[k] == v for k, v in before.items())


# -- fast: cached results belong to the scene's content ------------------------------------------------

def _suite_file(tmp_path: Path, scenes: list[Path], name: str = "content", methods=("toy",), seeds=1) -> Path:
    path = tmp_path / f"{abs(hash(name))}.toml"
    path.write_text(f"name = {json.dumps(name)}\nmethods = {json.dumps(list(methods))}\n"
                    f"scenes = {json.dumps([str(s) for s in scenes])}\nseeds = {seeds}\nprofile = \"cpu\"\n")
    return path


def _main_rows(capsys, *args: str) -> tuple[int, list[dict], str]:
    from scrbench.benchmark.cli import main

    status = main(["run", *args, "--json", "--no-report"])
    captured = capsys.readouterr()
    return status, (json.loads(captured.out) if captured.out.strip() else []), captured.err


def _copy_scene(scene: Path, dest: Path) -> Path:
    import shutil

    shutil.copytree(scene, dest)
    return dest


def _rewrite_pose(scene: Path) -> None:
    path = sorted((scene / "train" / "poses").glob("*.txt"))[3]
    pose = np.loadtxt(path)
    pose[:3, 3] += 0.01
    np.savetxt(path, pose)  # in place: same file, same folder listing


CONTENT_CHANGES = {
    "the same name in another folder": lambda first, tmp: _named_twin(first, tmp / "b" / "scene"),
    "a pose corrected in place": lambda first, tmp: (_rewrite_pose(first), first)[1],
    "a mapping frame removed": lambda first, tmp: (_drop_frame(first), first)[1],
    "the calibration changed": lambda first, tmp: (_scale_focal(first), first)[1],
}


def _named_twin(first: Path, dest: Path) -> Path:
    from scrbench.datasets.ace_layout import read_scene_metadata, write_scene_metadata

    twin = _copy_scene(first, dest)
    meta = read_scene_metadata(first)
    write_scene_metadata(twin, {**meta, "name": meta["name"]})
    _rewrite_pose(twin)  # another scene under the same name (its content differs)
    return twin


def _drop_frame(scene: Path) -> None:
    stem = sorted((scene / "train" / "poses").glob("*.txt"))[-1].stem
    for path in (scene / "train").rglob(f"{stem}.*"):
        path.unlink()


def _scale_focal(scene: Path) -> None:
    path = sorted((scene / "train" / "calibration").glob("*.txt"))[0]
    K = np.loadtxt(path).reshape(3, 3)
    K[0, 0] *= 1.01
    np.savetxt(path, K)


@pytest.mark.parametrize("change", list(CONTENT_CHANGES))
def test_a_changed_scene_is_not_served_from_the_cache(change, toy_registered, scene, tmp_path, capsys):
    """`scrbench run` on a scene, then on another content under the same scene name: the second run
    is not "cached" with the first's numbers; it runs, says that the scene changed since its cached
    run, and both runs stay in the store (each with its scene's fingerprint). The same content again
    is cached."""
    first = _copy_scene(scene, tmp_path / "a" / "scene")
    store, out = tmp_path / "db.sqlite", tmp_path / "out"
    suite = _suite_file(tmp_path, [first])
    common = ("--suite", str(suite), "--store", str(store), "--out", str(out))
    status, (row,), _ = _main_rows(capsys, *common)
    assert status == 0 and row["status"] == "done" and "note" not in row
    second = CONTENT_CHANGES[change](first, tmp_path)
    _suite_file(tmp_path, [second])  # the same suite, now naming the changed scene (its name unchanged)
    status, (again,), _ = _main_rows(capsys, *common)
    assert status == 0 and again["status"] == "done", again
    assert again["run_id"] != row["run_id"] and again["scene_fingerprint"] != row["scene_fingerprint"]
    assert again["note"].startswith(f"scene changed since its cached run {row['run_id']}"), again["note"]
    # another content is another scene: stored apart, so no table row mixes the two (issue 37 item 5)
    assert again["scene"] == f"{row['scene']}-{again['scene_fingerprint'][:8]}", again
    status, (cached,), _ = _main_rows(capsys, *common)
    assert cached["status"] == "cached" and cached["run_id"] == again["run_id"] and cached["scene"] == again["scene"]
    from scrbench.benchmark.results.store import ResultStore

    with ResultStore(store) as db:
        runs = db.runs(status="done").set_index("run_id")
    assert runs.loc[row["run_id"], "scene_fingerprint"] == row["scene_fingerprint"]
    assert runs.loc[again["run_id"], "scene_fingerprint"] == again["scene_fingerprint"]
    assert_store_sound(store, n_queries=None)


def test_the_printed_line_says_the_scene_changed(toy_registered, scene, tmp_path, capsys):
    from scrbench.benchmark.cli import main

    first = _copy_scene(scene, tmp_path / "scene")
    args = ["run", "--suite", str(_suite_file(tmp_path, [first])), "--store", str(tmp_path / "db.sqlite"),
            "--out", str(tmp_path / "out"), "--no-report"]
    assert main(args) == 0
    _rewrite_pose(first)
    capsys.readouterr()
    assert main(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert any(line.strip().startswith("note: scene changed since its cached run 1") for line in lines), lines


def test_an_unchanged_scene_is_fingerprinted_from_its_cache(scene, monkeypatch):
    """The fingerprint is cheap: a second call stats the files but reads none of them again."""
    from scrbench.datasets import fingerprint

    first = fingerprint.scene_fingerprint(scene)
    calls = []
    monkeypatch.setattr(fingerprint, "read_regular_bytes", lambda p: calls.append(p) or b"")
    assert fingerprint.scene_fingerprint(scene) == first and calls == []


# -- fast: nothing written or removed outside --out and the store ---------------------------------------

def _tree(root: Path, skip: tuple[Path, ...]) -> set[str]:
    """Every path under ``root`` except those under ``skip`` (what a run may touch)."""
    found = set()
    for path in root.rglob("*"):
        if any(path == s or s in path.parents for s in skip):
            continue
        found.add(str(path.relative_to(root)))
    return found


ESCAPES = {
    "suite name an absolute path": lambda t: {"suite": str(t / "escaped-abs")},
    "suite name ../../x": lambda t: {"suite": "../../escaped-up"},
    "suite name ../../../../x": lambda t: {"suite": "../../../../escaped-up4"},
    "scene.json name ../../../../tmp/y": lambda t: {"scene_name": "../../../../escaped-scene"},
    "scene.json name an absolute path": lambda t: {"scene_name": str(t / "escaped-scene-abs")},
}


@pytest.mark.parametrize("case", list(ESCAPES))
def test_hostile_names_write_nothing_outside_out(case, toy_registered, scene, tmp_path, capsys):
    """Names from a suite file or a scene.json are joined into paths as safe components: the run
    succeeds and every file it writes lies under --out (or is the store)."""
    from scrbench.datasets.ace_layout import read_scene_metadata, write_scene_metadata

    spec = ESCAPES[case](tmp_path)
    root = tmp_path / "work"
    copy = _copy_scene(scene, root / "data" / "scene")
    if "scene_name" in spec:
        write_scene_metadata(copy, {**read_scene_metadata(copy), "name": spec["scene_name"]})
    suite = _suite_file(root, [copy], name=spec.get("suite", "escapes"))
    out = root / "a" / "b" / "out"
    before = _tree(tmp_path, (out,))
    status, (row,), err = _main_rows(capsys, "--suite", str(suite), "--store", str(root / "db.sqlite"), "--out",
                                     str(out))
    assert status == 0 and row["status"] == "done", err
    new = _tree(tmp_path, (out,)) - before
    assert new <= {"work/db.sqlite", "work/db.sqlite-wal", "work/db.sqlite-shm", "work/a", "work/a/b"}, new
    models = list((out / "models").rglob("toy.bin"))
    assert len(models) == 1 and (out / "models").resolve() in models[0].resolve().parents


def test_the_runner_never_removes_a_folder_through_a_link(toy_registered, scene, tmp_path, capsys):
    """The model folder of an interrupted attempt is removed before a new one; where a symbolic link
    stands in its place (pointing outside --out), the runner refuses with one line naming it, and the
    folder it points to is untouched."""
    from scrbench.benchmark.execution.runner import model_dir, plan_jobs
    from scrbench.benchmark.suites import load_suite
    from scrbench.methods.registry import create_method

    suite = load_suite(_suite_file(tmp_path, [scene], name="links"))
    out = tmp_path / "out"
    (job,) = plan_jobs(suite, tmp_path / "db.sqlite", out)
    target = model_dir(job, create_method("toy").config_hash, job.scene_fingerprint)
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "thesis.tex").write_text("years of work")
    target.parent.mkdir(parents=True)
    target.symlink_to(precious, target_is_directory=True)
    status, rows, err = _main_rows(capsys, "--suite", suite.source, "--store", str(tmp_path / "db.sqlite"),
                                   "--out", str(out))
    errors = [line for line in err.splitlines() if line.startswith("error: ")]
    assert status == 2 and rows == [] and len(errors) == 1, err
    assert errors[0].startswith(f"error: refusing to use {target}: it lies outside {out / 'models'}"), errors[0]
    assert sorted(p.name for p in precious.iterdir()) == ["thesis.tex"]
    assert (precious / "thesis.tex").read_text() == "years of work"


def test_a_linked_suite_folder_is_refused_before_anything_is_written(toy_registered, scene, tmp_path, capsys):
    """A folder of <out>/models replaced by a link to elsewhere: the job's paths would leave --out, so
    the runner refuses with one line naming the path, and writes nothing there."""
    out = tmp_path / "out"
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (out / "models").mkdir(parents=True)
    (out / "models" / "linked").symlink_to(elsewhere, target_is_directory=True)
    status, rows, err = _main_rows(capsys, "--suite", str(_suite_file(tmp_path, [scene], name="linked")), "--store",
                                   str(tmp_path / "db.sqlite"), "--out", str(out))
    errors = [line for line in err.splitlines() if line.startswith("error: ")]
    assert status == 2 and rows == [] and len(errors) == 1 and "Traceback" not in err, err
    assert errors[0].startswith(f"error: refusing to use {out / 'models' / 'linked'}"), errors[0]
    assert list(elsewhere.iterdir()) == []


def test_the_report_argument_writes_under_out(scene, tmp_path, capsys):
    """`scrbench report SUITE` files its plots under <out>/plots/<suite>: a stored suite named
    ../../x stays under --out. `score` refuses such a name today (one naming rule), so the name is
    written into the store directly, as an older scrbench or another tool could have left it."""
    import sqlite3

    from scrbench.benchmark.cli import main

    store = tmp_path / "db.sqlite"
    poses = tmp_path / "poses.txt"
    from scrbench.datasets.loader import load_scene

    queries = load_scene(scene).queries
    poses.write_text("".join(f"{f.id} 1 0 0 0 0 0 0\n" for f in queries))
    assert main(["score", "--scene", str(scene), "--poses", str(poses), "--store", str(store), "--suite",
                 "../../escaped-report"]) == 2
    assert "invalid suite name '../../escaped-report'" in capsys.readouterr().err
    assert main(["score", "--scene", str(scene), "--poses", str(poses), "--store", str(store), "--suite",
                 "escaped-report"]) == 0
    with sqlite3.connect(store) as db:
        db.execute("UPDATE runs SET suite = '../../escaped-report'")
    db.close()
    capsys.readouterr()
    out = tmp_path / "a" / "b" / "out"
    before = _tree(tmp_path, (out,))
    assert main(["report", "../../escaped-report", "--store", str(store), "--out", str(out)]) == 0
    written = [Path(line.removeprefix("wrote ")) for line in capsys.readouterr().err.splitlines()
               if line.startswith("wrote ")]
    assert written and all(out.resolve() in p.resolve().parents for p in written), written
    assert _tree(tmp_path, (out,)) - before <= {"db.sqlite-wal", "db.sqlite-shm", "a", "a/b"}


# -- fast: a failed store write is a failed job, not a lost suite --------------------------------------

STORE_FAILURES = {  # what SQLite raised -> what the line must say
    "disk full": (lambda: sqlite3.OperationalError("database or disk is full"), "disk full",
                  r"results database cannot grow: the disk is full"),
    "read-only": (lambda: sqlite3.OperationalError("attempt to write a readonly database"), "read-only",
                  r"results database is read-only"),
    "corrupt": (lambda: sqlite3.DatabaseError("database disk image is malformed"), "corrupt",
                r"results database is corrupt"),
    "locked": (lambda: sqlite3.OperationalError("database is locked"), "locked",
               r"results database is locked by another process"),
}


@pytest.mark.parametrize("failure", list(STORE_FAILURES))
def test_a_store_that_refuses_the_write_fails_the_job_keeps_the_model_and_stops(failure, toy_registered, scenes,
                                                                                 tmp_path, capsys, monkeypatch):
    """The store refuses the first job's write (simulated at the SQLite call, every attempt): that job
    fails with one line naming the store and the cause, its trained model is kept, the suite stops
    (every further job would train for nothing), the command exits non-zero, and the store holds
    nothing half-written. The rerun, with the store fixed, completes the suite."""
    from scrbench.benchmark.results import store as store_module

    make, cause, text = STORE_FAILURES[failure]
    monkeypatch.setattr(store_module, "_LOCK_RETRY_S", (0.01, 0.01), raising=False)
    attempts = []

    class Refusing(sqlite3.Connection):
        """A connection whose every insert of a run fails the way SQLite fails it."""

        def execute(self, sql, *args):
            if sql.lstrip().startswith("INSERT INTO runs"):
                attempts.append(1)
                raise make()
            return super().execute(sql, *args)

    real_connect = sqlite3.connect
    monkeypatch.setattr(sqlite3, "connect", lambda *a, **k: real_connect(*a, **{**k, "factory": Refusing}))
    db, out = tmp_path / "db.sqlite", tmp_path / "out"
    suite = _suite_file(tmp_path, scenes, name="refused", seeds=2)
    status, rows, err = _main_rows(capsys, "--suite", str(suite), "--store", str(db), "--out", str(out))
    assert status != 0 and "Traceback" not in err
    assert [r["status"] for r in rows] == ["failed", "skipped", "skipped", "skipped"], rows
    assert rows[0]["store_cause"] == cause and re.search(rf"^store: {re.escape(str(db))}: {text}", rows[0]["error"])
    kept = Path(rows[0]["error"].rsplit("its model is kept in ", 1)[1])
    assert (kept / "toy.bin").is_file() and (out / "models").resolve() in kept.resolve().parents
    assert len(attempts) == (3 if failure == "locked" else 1)  # a lock is retried; the others are not transient
    assert "stopped the suite: 3 job(s) not run" in err
    assert assert_store_sound(db) == []
    monkeypatch.undo()
    status, rows, _ = _main_rows(capsys, "--suite", str(suite), "--store", str(db), "--out", str(out))
    assert status == 0 and [r["status"] for r in rows] == ["done"] * 4
    assert len(assert_store_sound(db)) == 4


def test_a_lock_released_during_the_retries_loses_nothing(toy_registered, scene, tmp_path, capsys, monkeypatch):
    """Another process holds the write lock past the busy timeout while the job trains, then lets go:
    the write is retried with backoff and the job is recorded."""
    import threading

    from scrbench.benchmark.results import store as store_module

    monkeypatch.setattr(store_module, "_BUSY_TIMEOUT_MS", 50)
    monkeypatch.setattr(store_module, "_LOCK_RETRY_S", (0.2, 0.4, 0.8), raising=False)
    db = tmp_path / "db.sqlite"
    store_module.ResultStore(db).close()
    holder = sqlite3.connect(db, isolation_level=None, check_same_thread=False)
    holder.execute("BEGIN IMMEDIATE")  # the write lock, held
    timer = threading.Timer(0.5, lambda: holder.execute("COMMIT"))
    timer.start()
    try:
        status, (row,), err = _main_rows(capsys, "--suite", str(_suite_file(tmp_path, [scene], name="locked")),
                                         "--store", str(db), "--out", str(tmp_path / "out"))
    finally:
        timer.join()
        holder.close()
    assert status == 0 and row["status"] == "done", (row, err)
    assert len(assert_store_sound(db)) == 1


def test_a_lock_held_past_every_retry_is_a_failed_job_saying_locked(toy_registered, scene, tmp_path, capsys,
                                                                    monkeypatch):
    from scrbench.benchmark.results import store as store_module

    monkeypatch.setattr(store_module, "_BUSY_TIMEOUT_MS", 50)
    monkeypatch.setattr(store_module, "_LOCK_RETRY_S", (0.05, 0.05), raising=False)
    db = tmp_path / "db.sqlite"
    store_module.ResultStore(db).close()
    holder = sqlite3.connect(db, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    try:
        status, (row,), err = _main_rows(capsys, "--suite", str(_suite_file(tmp_path, [scene], name="held")),
                                         "--store", str(db), "--out", str(tmp_path / "out"))
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    assert status == 1 and row["status"] == "failed" and row["store_cause"] == "locked", row
    assert "results database is locked by another process" in row["error"] and "Traceback" not in err
    assert assert_store_sound(db) == []


def _tmpfs(folder: Path, size: str) -> bool:
    import shutil

    folder.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                          capture_output=True).returncode == 0


def _fill(folder: Path) -> None:
    fd = os.open(folder / "filler", os.O_WRONLY | os.O_CREAT)
    try:
        while True:
            os.write(fd, b"\0" * 65536)
    except OSError:
        pass
    finally:
        os.close(fd)


@pytest.fixture
def tiny_disk(tmp_path):
    """A 512 KiB file system (tmpfs; skipped where mounting is not allowed, which needs root)."""
    folder = tmp_path / "tiny"
    if not _tmpfs(folder, "512k"):
        pytest.skip("cannot mount a small tmpfs here (needs root and mount)")
    yield folder
    subprocess.run(["umount", str(folder)], check=True)


def test_a_full_disk_under_the_store_is_one_line_saying_so(toy_registered, scene, tiny_disk, tmp_path, capsys):
    """A real full disk (a tiny tmpfs, filled): `scrbench run` says "disk full" in one line naming the
    store, exits non-zero, and the store it had is sound and unchanged."""
    db = tiny_disk / "db.sqlite"
    from scrbench.benchmark.results.store import ResultStore

    ResultStore(db).close()
    before = db.read_bytes()
    _fill(tiny_disk)
    status, _rows, err = _main_rows(capsys, "--suite", str(_suite_file(tmp_path, [scene], name="full")), "--store",
                                   str(db), "--out", str(tmp_path / "out"))
    lines = err.strip().splitlines()
    assert status != 0 and "Traceback" not in err
    assert any(f"{db}: results database cannot grow: the disk is full" in line for line in lines), err
    assert db.read_bytes() == before
    (tiny_disk / "filler").unlink()
    assert assert_store_sound(db) == []


def test_a_full_disk_under_out_leaves_no_empty_table(toy_registered, scene, tiny_disk, tmp_path, capsys):
    """`scrbench tables` onto a full disk: one line naming the file and "disk full", and no empty or
    truncated table left behind (tables are written atomically)."""
    from scrbench.benchmark.cli import main

    db = tmp_path / "db.sqlite"
    assert _main_rows(capsys, "--suite", str(_suite_file(tmp_path, [scene], name="t")), "--store", str(db),
                      "--out", str(tmp_path / "out"))[0] == 0
    _fill(tiny_disk)
    status = main(["tables", "--store", str(db), "--out", str(tiny_disk / "out")])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1, err
    assert "disk full" in err and "Traceback" not in err
    left = [p for p in (tiny_disk / "out").rglob("*") if p.is_file()] if (tiny_disk / "out").exists() else []
    assert left == [], left


def test_a_failed_table_write_keeps_the_previous_table(tmp_path, monkeypatch):
    """Simulated ENOSPC while a table is rewritten: the previous table is intact, no temporary file
    is left, and the error is one line naming the table."""
    from scrbench import files
    from scrbench.benchmark.presentation.tables import write_tables
    from scrbench.errors import DataError

    written = write_tables(tmp_path / "tables", None, tables=["cambridge"])
    before = {p: p.read_bytes() for p in written}
    real_open = open

    def full_open(path, mode="r", *args, **kwargs):
        fh = real_open(path, mode, *args, **kwargs)
        if "w" in mode:
            def write(_data):
                raise OSError(errno.ENOSPC, "No space left on device", str(path))
            fh.write = write
        return fh

    monkeypatch.setattr(files, "open", full_open, raising=False)
    with pytest.raises(DataError, match=r"cambridge\.csv: cannot write file \(disk full\)"):
        write_tables(tmp_path / "tables", None, tables=["cambridge"])
    assert {p: p.read_bytes() for p in written} == before
    assert sorted(p.name for p in (tmp_path / "tables").iterdir()) == sorted(p.name for p in written)


# -- plugins cannot take the tool down (a real installed package, in subprocesses) ----------------------

HOSTILE_OK = textwrap.dedent('''
    """Methods whose own code misbehaves once they are used (they import fine)."""
    import sys

    from scrbench.methods.base import Estimate, Method, Model


    class Plain(Method):
        family = "hostile"

        def map(self, scene, workdir, seed=0):
            return Model([], {})

        def localize(self, model, frames):
            return [Estimate(f.id) for f in frames]


    class CheckRaises(Plain):
        def check(self):
            raise ValueError("the model file is not there")


    class ConfigRaises(Plain):
        def identity(self):
            raise KeyError("no such setting")


    def create_plain(profile, device=None):
        return Plain("plain", {})


    def create_raising(profile, device=None):
        raise RuntimeError("factory blew up")


    def create_exiting(profile, device=None):
        sys.exit(4)


    def create_check_raising(profile, device=None):
        return CheckRaises("check", {})


    def create_config_raising(profile, device=None):
        return ConfigRaises("config", {})


    class DictBackbone(Plain):
        def map(self, scene, workdir, seed=0):
            return Model([], {"backbone": {"name": "resnet", "layers": 50}})


    class ExitsMapping(Plain):
        def map(self, scene, workdir, seed=0):
            sys.exit(5)


    class ExitsLocalizing(Plain):
        def localize(self, model, frames):
            sys.exit("gave up")


    def create_dict_backbone(profile, device=None):
        return DictBackbone("dict-backbone", {})


    def create_exits_mapping(profile, device=None):
        return ExitsMapping("exits-mapping", {})


    def create_exits_localizing(profile, device=None):
        return ExitsLocalizing("exits-localizing", {})
''')

HOSTILE_MODULES = {
    "hostile_ok.py": HOSTILE_OK,
    "hostile_exit.py": "import sys\nsys.exit(3)\n",
    "hostile_partial.py": textwrap.dedent('''
        from scrbench.methods.registry import register_method
        from hostile_ok import create_plain

        register_method("sneaky", create_plain)  # registered, then the import fails
        raise ImportError("a dependency is missing")
    '''),
    "hostile_takeover.py": textwrap.dedent('''
        from scrbench.methods.registry import register_method
        from hostile_ok import create_plain

        register_method("ace", create_plain)  # a built-in name, taken at import
    '''),
    "hostile_print.py": 'print("hello from a chatty plugin")\nfrom hostile_ok import create_plain\n',
}
HOSTILE_ENTRY_POINTS = {
    "exit-at-import": "hostile_exit:create",
    "ace": "hostile_ok:create_plain",
    "../../../z": "hostile_ok:create_plain",
    "registers-then-fails": "hostile_partial:create",
    "takes-ace-at-import": "hostile_takeover:create_plain",
    "chatty": "hostile_print:create_plain",
    "factory-raises": "hostile_ok:create_raising",
    "factory-exits": "hostile_ok:create_exiting",
    "check-raises": "hostile_ok:create_check_raising",
    "config-raises": "hostile_ok:create_config_raising",
    "fine": "hostile_ok:create_plain",
    "dict-backbone": "hostile_ok:create_dict_backbone",
    "exits-mapping": "hostile_ok:create_exits_mapping",
    "exits-localizing": "hostile_ok:create_exits_localizing",
}
#: plugins refused while loading -> what their one warning line says
REFUSED = {
    "exit-at-import": r"method plugin exit-at-import \(hostile_exit:create\) is unavailable: SystemExit: 3",
    "ace": r"ignoring method plugin ace \(hostile_ok:create_plain\): the name is taken \(builtin\)",
    "../../../z": r"method plugin \.\./\.\./\.\./z .* is unavailable: ScrbenchError: invalid method name",
    "registers-then-fails": r"method plugin registers-then-fails .* unavailable: ImportError: a dependency is missing",
    "takes-ace-at-import": r"method plugin takes-ace-at-import .* unavailable: ScrbenchError: method 'ace' is "
                           r"already registered \(builtin\)",
}


@pytest.fixture(scope="module")
def hostile_env(tmp_path_factory) -> dict[str, str]:
    from helpers.plugins import install_plugin

    return install_plugin(tmp_path_factory.mktemp("hostile"), "scrbench-hostile", HOSTILE_MODULES,
                          {"scrbench.methods": HOSTILE_ENTRY_POINTS})


def test_bad_plugins_are_one_warning_line_each_and_unavailable(hostile_env, tmp_path):
    out = run_cli(["methods", "--json"], tmp_path, hostile_env, timeout=300)
    assert out.returncode == 0, out.stderr
    found = json.loads(out.stdout)  # the chatty plugin's print went to stderr: stdout is JSON
    assert found["ace"] == "builtin" and found["egfs"] == "builtin"
    for name in REFUSED:
        assert name not in found or name == "ace", name
    assert "sneaky" not in found  # what a failed import registered is taken back
    assert found["fine"].startswith("plugin:") and found["chatty"].startswith("plugin:")
    warnings = [line for line in out.stderr.splitlines() if line.startswith("scrbench: ")]
    assert len(warnings) == len(REFUSED), out.stderr
    for name, pattern in REFUSED.items():
        assert sum(bool(re.search(pattern, line)) for line in warnings) == 1, (name, out.stderr)
    assert "Traceback" not in out.stderr and "hello from a chatty plugin" in out.stderr


PLANNING_FAILURES = {
    "factory-raises": r"method 'factory-raises' \(plugin:hostile_ok:create_raising\): its factory failed: "
                      r"RuntimeError: factory blew up",
    "factory-exits": r"method 'factory-exits' .*: its factory failed: SystemExit: 4",
    "check-raises": r"method 'check-raises' .*: check\(\) failed: ValueError: the model file is not there",
    "config-raises": r"method 'config-raises' .*: its configuration failed: KeyError: 'no such setting'",
}


@pytest.mark.parametrize("method", list(PLANNING_FAILURES))
def test_a_plugin_failing_while_planning_is_one_line(method, hostile_env, scene, tmp_path):
    """A plugin's factory, check() or configuration raising anything (sys.exit included) stops the
    suite while it plans: one error line naming the method, exit status 2, nothing stored."""
    suite = _suite(tmp_path, [scene], methods=(method,), seeds=1)
    out = run_cli(_run_args(suite, tmp_path)[3:], tmp_path, hostile_env, timeout=300)
    errors = [line for line in out.stderr.splitlines() if line.startswith("error: ")]
    assert out.returncode == 2 and len(errors) == 1, out.stderr
    assert re.search(PLANNING_FAILURES[method], errors[0]), errors[0]
    assert "Traceback" not in out.stderr and not (tmp_path / "db.sqlite").exists()


#: plugins that fail one job while it runs (issue 33 item 8) -> the job's one-line error
JOB_FAILURES = {
    "dict-backbone": r"method dict-backbone: its model's meta\['backbone'\] is a dict, not text",
    "exits-mapping": r"the method called sys\.exit\(5\)",
    "exits-localizing": r"the method called sys\.exit\('gave up'\)",
}


def test_a_plugin_failing_inside_its_job_fails_that_job_only(hostile_env, scene, tmp_path):
    """A model whose meta gives a dict as its backbone (the store cannot hold it), and a plugin that
    calls sys.exit while it maps or localizes: each is that job's failure, stored with its reason;
    the suite goes on, the good plugin's run is stored, and the exit status counts the failures."""
    suite = _suite(tmp_path, [scene], methods=(*JOB_FAILURES, "fine"), seeds=1)
    out = run_cli(_run_args(suite, tmp_path)[3:], tmp_path, hostile_env, timeout=300)
    assert out.returncode == len(JOB_FAILURES), out.stderr
    assert "Traceback" not in out.stderr and "refused a write" not in out.stderr, out.stderr
    rows = {r["method"]: r for r in json.loads(out.stdout)}
    assert rows["fine"]["status"] == "done"
    db = sqlite3.connect(tmp_path / "db.sqlite")
    try:
        stored = {m: (status, error) for m, status, error in db.execute("SELECT method, status, error FROM runs")}
    finally:
        db.close()
    assert stored["fine"][0] == "done"
    for method, pattern in JOB_FAILURES.items():
        assert rows[method]["status"] == "failed" and re.search(pattern, rows[method]["error"]), rows[method]
        assert stored[method][0] == "failed" and re.search(pattern, stored[method][1]), stored[method]


def test_a_built_in_name_stays_built_in_and_runs(hostile_env, scene, tmp_path):
    """With plugins claiming `ace` (by entry point and at import), the suite's `ace` is the built-in
    one: its run records the ACE family, and a good plugin runs beside it."""
    suite = _suite(tmp_path, [scene], methods=("fine",), seeds=1)
    out = run_cli(_run_args(suite, tmp_path)[3:], tmp_path, hostile_env, timeout=300)
    assert out.returncode == 0, out.stderr
    assert [r["status"] for r in json.loads(out.stdout)] == ["done"]
    listed = json.loads(run_cli(["methods", "--json"], tmp_path, hostile_env, timeout=300).stdout)
    from scrbench.methods.registry import available_methods

    assert listed["ace"] == "builtin" and available_methods()["ace"] == "builtin"
    assert not list(tmp_path.parent.glob("z")) and not (tmp_path / "out" / "models" / "faults" / "z").exists()
