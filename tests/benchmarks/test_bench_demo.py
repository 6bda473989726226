"""The README's first command, timed: the demo suite with the default executor, idle and under load; and
the two measurements behind its defaults (threads per pool worker, the suite cache's saving).

- demo on idle cores: ``python -m scrbench.benchmark.cli run`` (the demo, default executor, tables and
  HTML report included) from an empty store and output folder; target <= 660 s on 2 idle cores.
- demo under load: two CPU-bound processes started here compete for the cores while the demo runs;
  target: wall time <= 2x the idle wall time measured in this same pytest run (the idle benchmark's
  figure when it ran in this session, else measured here first).
- threads per worker: the same four quick-profile jobs (ACE and EGFS, two seeds, the demo's outdoor
  scene, cache off) run by 2 workers of 1 thread and by 1 worker of 2 threads, interleaved and
  repeated; the wall-time ratio says which default the cores prefer (``executors.POOL_THREADS``).
- the cache's saving on mask making: the mask-making seconds of EGFS quick jobs (recorded in the
  model's meta) with and without the suite cache, interleaved, after one job filled the cache.

These take many minutes: they are ``slow`` as well as ``benchmark`` (``tox -e bench-full``). On a shared
machine every figure is distorted by the others' load; the ratios, measured within one run, less so. The
targets are recorded, and checked with ``--bench-targets`` (``bench-full`` passes it;
tests/benchmarks/conftest.py); that the jobs ran and the competitors competed is asserted always.
``--demo-suite FILE`` runs a smaller suite instead of the demo (to check the code path quickly).
Run: ``pytest -m benchmark --benchmark-enable tests/benchmarks/test_bench_demo.py -s``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from scrbench.benchmark.execution.cpus import usable_cpus
from scrbench.benchmark.perf.targets import Target

pytestmark = [pytest.mark.benchmark, pytest.mark.slow]
REPO = Path(__file__).resolve().parents[2]
#: 300 s until the demo ran twice the quick epochs (demo.toml, 2026-12-21: 579 s at a calibration
#: of 91 GFLOP/s, docs/performance.md); the room's tables said nothing at half the training.
DEMO_TARGET_S = 660.0
LOAD_RATIO_TARGET = 2.0
DEMO_WALL = Target("demo_wall_s", "<=", DEMO_TARGET_S, "seconds of the demo on 2 idle cores")
DEMO_LOADED = Target("demo_loaded_vs_idle", "<=", LOAD_RATIO_TARGET,
                     "the demo's wall time beside two CPU-bound processes, in idle wall times")
#: The default threads per worker measured faster: 1 worker x 2 threads takes at least 2 x 1's wall time.
THREADS = Target("threads_1x2_over_2x1", ">=", 1.0, "1 worker x 2 threads over 2 workers x 1 thread, wall")
CACHE_SAVING = Target("mask_cache_on_vs_off", "<", 0.8, "mask-making seconds with the suite cache over without")
#: The idle demo's figures, when its benchmark ran in this session (the load benchmark reuses them).
_IDLE: dict[str, float] = {}


def _load_average() -> float:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def _run_demo(folder: Path, suite: str) -> tuple[float, list[dict], str]:
    """Wall seconds, job rows and stderr of one ``scrbench run`` from an empty store and output folder."""
    folder.mkdir(parents=True, exist_ok=False)
    args = [sys.executable, "-m", "scrbench.benchmark.cli", "run", "--suite", suite, "--store",
            str(folder / "db.sqlite"), "--out", str(folder / "out"), "--json"]
    env = {k: v for k, v in os.environ.items() if not k.startswith("SCRBENCH_FAULT")}
    start = time.perf_counter()
    done = subprocess.run(args, cwd=folder, env=env, capture_output=True, text=True, timeout=3600)
    wall = time.perf_counter() - start
    assert done.returncode == 0, done.stderr[-3000:]
    rows = json.loads(done.stdout)
    assert rows and all(r["status"] == "done" for r in rows), [r for r in rows if r["status"] != "done"]
    return wall, rows, done.stderr


def _medians(rows: list[dict]) -> dict[str, list]:
    return {f"{r['method']} @ {r['scene']}": [r["median_t_cm"], r["median_r_deg"]] for r in rows}


def test_demo_wall_time_on_idle_cores(benchmark, request, tmp_path, speed_targets):
    suite = request.config.getoption("--demo-suite")
    load_before = _load_average()
    result: dict = {}

    def demo() -> None:
        result["wall"], result["rows"], result["stderr"] = _run_demo(tmp_path / "idle", suite)

    benchmark.pedantic(demo, rounds=1, iterations=1)
    wall = result["wall"]
    _IDLE.update(wall=wall, suite=suite)
    benchmark.extra_info.update(wall_s=wall, target_s=DEMO_TARGET_S, usable_cpus=usable_cpus(), suite=suite,
                                load_average_before=load_before, load_average_after=_load_average(),
                                jobs=len(result["rows"]), medians=_medians(result["rows"]))
    cache_line = [line for line in result["stderr"].splitlines() if line.startswith("cache: ")]
    print(f"\ndemo ({suite}) on {usable_cpus()} usable CPUs: {wall:.0f} s (target {DEMO_TARGET_S:.0f} s; "
          f"load average {load_before:.1f} before); {cache_line[-1] if cache_line else 'no cache line'}")
    speed_targets({DEMO_WALL.figure: wall}, DEMO_WALL)


def _spinner() -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "while True:\n    pass\n"])


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_demo_under_two_competing_processes(benchmark, request, tmp_path, speed_targets):
    suite = request.config.getoption("--demo-suite")
    idle = _IDLE["wall"] if _IDLE.get("suite") == suite else _run_demo(tmp_path / "idle", suite)[0]
    spinners = [_spinner(), _spinner()]
    result: dict = {}
    try:
        time.sleep(1.0)  # both running before the demo starts

        def demo() -> None:
            result["wall"], result["rows"], _ = _run_demo(tmp_path / "loaded", suite)

        benchmark.pedantic(demo, rounds=1, iterations=1)
        spun = [_cpu_seconds(p.pid) for p in spinners]
    finally:
        for p in spinners:
            p.kill()
            p.wait()
    wall = result["wall"]
    ratio = wall / idle
    benchmark.extra_info.update(wall_s=wall, idle_wall_s=idle, ratio=ratio, target_ratio=LOAD_RATIO_TARGET,
                                competitor_cpu_s=spun, usable_cpus=usable_cpus(), suite=suite)
    print(f"\ndemo ({suite}) with two competing CPU-bound processes: {wall:.0f} s, idle {idle:.0f} s, "
          f"ratio {ratio:.2f} (target <= {LOAD_RATIO_TARGET}); the competitors used {spun[0]:.0f} + {spun[1]:.0f} "
          "CPU s")
    assert min(spun) > 0.25 * wall, "the competing processes did not compete"
    speed_targets({DEMO_LOADED.figure: ratio}, DEMO_LOADED)


# -- the defaults' measurements ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def outdoor(tmp_path_factory) -> Path:
    from scrbench.benchmark.execution.scenes import resolve_scene

    return resolve_scene("synthetic:outdoor", None, tmp_path_factory.mktemp("demo-scenes"))


def _jobs(folder: Path, scene: Path, methods: tuple[str, ...], seeds: tuple[int, ...], suite: str = "bench",
          cache: bool = False):
    import dataclasses

    from scrbench.benchmark.execution.runner import plan_jobs
    from scrbench.benchmark.suites import Suite

    jobs = plan_jobs(Suite(name=suite, methods=methods, scenes=(str(scene),), seeds=seeds, profile="quick"),
                     folder / "db.sqlite", folder / "out", device="cpu")
    return [dataclasses.replace(job, cache=cache) for job in jobs]


def test_threads_per_worker(benchmark, outdoor, tmp_path, speed_targets):
    """2 workers x 1 thread against 1 worker x 2 threads on the same four jobs (each batch from an empty
    store, so every job runs), in the order A B A B ...; the median of the per-pair ratios."""
    from scrbench.benchmark.execution.executors import POOL_THREADS
    from scrbench.benchmark.execution.pool import LocalPool

    if usable_cpus() < 2:
        pytest.skip("needs 2 usable CPUs")
    settings = {"2 workers x 1 thread": (2, 1), "1 worker x 2 threads": (1, 2)}
    walls: dict[str, list[float]] = {name: [] for name in settings}
    per_job: dict[str, list[float]] = {name: [] for name in settings}
    repeats = 2

    def batches() -> None:
        for r in range(repeats):
            for name, (workers, threads) in settings.items():
                folder = tmp_path / f"{name.replace(' ', '')}-{r}"
                jobs = _jobs(folder, outdoor, ("ace", "egfs"), (0, 1))
                start = time.perf_counter()
                rows = LocalPool(jobs, workers, threads).run()
                walls[name].append(time.perf_counter() - start)
                assert [row.status for row in rows] == ["done"] * len(jobs)
                per_job[name].extend(row.mapping_s for row in rows)

    benchmark.pedantic(batches, rounds=1, iterations=1)
    ratio = float(np.median(np.array(walls["1 worker x 2 threads"]) / np.array(walls["2 workers x 1 thread"])))
    benchmark.extra_info.update(walls=walls, per_job_mapping_s=per_job, ratio_1x2_over_2x1=ratio,
                                load_average=_load_average(), pool_threads=POOL_THREADS)
    print("\nthreads per worker (4 quick jobs, wall s per batch): "
          + "; ".join(f"{k}: {', '.join(f'{w:.0f}' for w in v)}" for k, v in walls.items())
          + f"; median ratio 1x2 / 2x1 = {ratio:.2f}; mean mapping s per job: "
          + ", ".join(f"{k} {np.mean(v):.1f}" for k, v in per_job.items())
          + f" (load average {_load_average():.1f})")
    assert POOL_THREADS == 1  # the target below reads "the default, one thread per worker, is the faster"
    speed_targets({THREADS.figure: ratio}, THREADS)


def test_cache_saving_on_mask_making(benchmark, outdoor, tmp_path, speed_targets):
    """Mask-making seconds (EGFS's ``mask_seconds``: error maps, expansion, refinement) of quick EGFS jobs
    with the cache (filled by one job first) and without it, alternating, in one single-threaded worker."""
    from scrbench.benchmark.execution.pool import LocalPool
    from scrbench.benchmark.results.store import ResultStore

    seeds = (1, 2, 3)
    fill = _jobs(tmp_path, outdoor, ("egfs",), (0,), suite="cache-on", cache=True)
    jobs = list(fill)
    for seed in seeds:
        jobs += _jobs(tmp_path, outdoor, ("egfs",), (seed,), suite="cache-off", cache=False)
        jobs += _jobs(tmp_path, outdoor, ("egfs",), (seed,), suite="cache-on", cache=True)
    result: dict = {}
    benchmark.pedantic(lambda: result.update(rows=LocalPool(jobs, 1, 1).run()), rounds=1, iterations=1)
    rows = result["rows"]
    assert [r.status for r in rows] == ["done"] * len(jobs)
    with ResultStore(tmp_path / "db.sqlite") as db:
        runs = db.runs(status="done")
    mask_s = {(r["suite"], int(r["seed"])): r["extra"]["model_meta"]["mask_seconds"] for _, r in runs.iterrows()}
    mapping_s = {(r["suite"], int(r["seed"])): r["mapping_s"] for _, r in runs.iterrows()}
    ratios = [mask_s[("cache-on", s)] / mask_s[("cache-off", s)] for s in seeds]
    map_ratios = [mapping_s[("cache-on", s)] / mapping_s[("cache-off", s)] for s in seeds]
    hits = [r["cache_hits"] for r in rows[1:] if r.get("cache_hits") is not None]
    benchmark.extra_info.update(mask_seconds={f"{k[0]} seed {k[1]}": v for k, v in mask_s.items()},
                                mask_ratio=float(np.median(ratios)), mapping_ratio=float(np.median(map_ratios)),
                                hits_per_cached_job=hits, load_average=_load_average())
    print("\nmask-making s, cache off / on: "
          + "; ".join(f"seed {s}: {mask_s[('cache-off', s)]:.1f} / {mask_s[('cache-on', s)]:.1f}" for s in seeds)
          + f"; median ratio on/off {np.median(ratios):.2f}; mapping s ratio on/off {np.median(map_ratios):.2f}; "
          f"first job filled {rows[0]['cache_misses']} entries (load average {_load_average():.1f})")
    assert all(h > 0 for h in hits) and rows[0]["cache_misses"] > 0
    speed_targets({CACHE_SAVING.figure: float(np.median(ratios))}, CACHE_SAVING)
