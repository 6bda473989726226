"""The parts of ``scrbench.benchmark.perf`` that ``scrbench bench`` is built from: the step registry and
its run order, the /proc/cpuinfo reader, the targets, the pose figures per backend, the real-scene
fallback of the peak-RSS step and its child process. Fast: no step here measures anything long."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import pytest
import torch

from scrbench.benchmark.perf import (
    BENCH_STEPS,
    SIZES,
    TARGETS,
    BenchStep,
    active_targets,
    machine,
    register_step,
    rss_child,
    run_all,
    targets,
)
from scrbench.benchmark.perf.steps import pose as pose_step
from scrbench.benchmark.perf.steps import resolve_steps
from scrbench.benchmark.perf.steps.memory import real_scene
from scrbench.benchmark.perf.steps.store import COMMANDS as STORE_COMMANDS
from scrbench.benchmark.perf.targets import Target
from scrbench.defaults import KITTI_ENV
from scrbench.errors import ScrbenchError
from scrbench.methods.common import pose_solver

#: The built-in steps in run order: stored bench runs name their figures after these.
BUILTIN_STEPS = ["peak", "backbones", "fill", "trainer", "masks", "pose", "localize", "scoring", "tables", "store",
                 "memory"]


def test_builtin_steps_in_run_order():
    assert BENCH_STEPS.names()[: len(BUILTIN_STEPS)] == BUILTIN_STEPS
    assert all(BENCH_STEPS.origin(name) == "builtin" for name in BUILTIN_STEPS)
    # --only takes any order; the steps run in registry order (peak before the trainer that reads it)
    assert [s.name for s in resolve_steps(["trainer", "peak"])] == ["peak", "trainer"]
    with pytest.raises(ScrbenchError, match=r"unknown bench step 'nope'; known: peak, backbones, fill"):
        resolve_steps(["pose", "nope"])


def test_run_all_runs_a_registered_step():
    calls = []

    def extra(size, notes):
        calls.append(size.name)
        notes["extra"] = "measured nothing"
        return {"extra_s": 1.5}

    register_step(BenchStep("extra", extra, "a step added at run time", uses_device=False, writes_notes=True))
    threads = torch.get_num_threads()
    try:
        assert BENCH_STEPS.names()[-1] == "extra" and BENCH_STEPS.origin("extra") == "runtime"
        result = run_all("smoke", "cpu", steps=["extra"], threads=1)
    finally:
        BENCH_STEPS.unregister("extra")
        torch.set_num_threads(threads)  # run_all sets the process's torch threads
    assert calls == ["smoke"]
    assert result.figures["extra_s"] == 1.5 and result.figures["step_extra_seconds"] >= 0
    assert result.notes["extra"] == "measured nothing" and result.info["threads"] == 1
    with pytest.raises(ScrbenchError, match="must be a BenchStep"):
        BENCH_STEPS.register("bad", object())
    with pytest.raises(ScrbenchError, match="is named 'other'"):
        BENCH_STEPS.register("bad", BenchStep("other", extra, ""))
    with pytest.raises(ScrbenchError, match="already registered"):
        register_step(BenchStep("pose", extra, "a second pose step"))


@pytest.fixture
def cpuinfo(tmp_path, monkeypatch):
    """Point the cpuinfo reader at a file of the test's own, and forget what it parsed."""
    path = tmp_path / "cpuinfo"
    monkeypatch.setattr(machine, "CPUINFO", path)
    machine.cpu_info.cache_clear()
    yield path
    machine.cpu_info.cache_clear()


def test_cpuinfo_parsed_once_into_model_flags_and_clock(cpuinfo):
    block = "processor\t: {i}\nmodel name\t: Test CPU {i}\ncpu MHz\t\t: {mhz}\nflags\t\t: fpu avx2 avx512f amx_bf16\n\n"
    cpuinfo.write_text(block.format(i=0, mhz="2000.000") + block.format(i=1, mhz="1000.000"))
    assert machine.cpu_model() == "Test CPU 0"  # the first processor's block
    assert machine.cpu_mhz() == 2000.0 and {"avx512f", "amx_bf16"} <= machine.cpu_flags()
    cpuinfo.write_text("")  # parsed once: later reads see the dict, not the file
    assert machine.cpu_model() == "Test CPU 0"
    peaks = machine.theoretical_peaks(2)
    assert peaks["theory_fp32_flops_per_s"] == pytest.approx(2e9 * 2 * 64)  # 2 FMA x 16 lanes x 2 per core
    assert peaks["theory_bf16_flops_per_s"] == pytest.approx(2e9 * 2 * 1024)  # AMX


def test_cpuinfo_absent_or_without_clock(cpuinfo):
    assert machine.cpu_info() == {} and machine.cpu_mhz() is None and machine.theoretical_peaks(2) == {}
    assert machine.cpu_model()  # platform.processor() or "unknown"
    machine.cpu_info.cache_clear()
    cpuinfo.write_text("model name\t: X\ncpu MHz\t: n/a\nflags\t: sse2\n")
    assert machine.cpu_mhz() is None and machine.cpu_flags() == {"sse2"}


def test_targets_name_what_they_measure():
    assert [t.figure for t in TARGETS] == ["trainer_vs_bare_ratio", "trainer_peak_fraction", "fill_vs_backbone_ratio",
                                           "fill_vs_batched_backbone_ratio",
                                           "pose_default_vs_ace_cpp_50pct_ratio",
                                           "pose_default_vs_ace_cpp_20pct_ratio", "score_1m_s",
                                           "score_vs_reference_ratio", "tables_vs_reference_ratio",
                                           "mask_vs_reference_ratio", "store_runs_1000_s",
                                           "store_tables_1000_s", "store_history_1000_s", "store_compare_1000_s",
                                           "store_tables_again_1000_s", "store_compare_again_1000_s",
                                           "store_report_1000_s", "store_report_again_1000_s",
                                           "store_report_1000_site_mib",
                                           *(f"store_{c}_growth_exponent" for c in STORE_COMMANDS)]
    assert all(t.measures and "issue" not in t.measures.lower() for t in active_targets())
    rows = {row[0]: row for row in targets({"trainer_vs_bare_ratio": 0.95, "score_1m_s": 0.5,
                                            "pose_default_vs_ace_cpp_50pct_ratio": 1 / 0.7})}
    assert rows["trainer_vs_bare_ratio"] == ("trainer_vs_bare_ratio", ">=", 0.95, 0.95, True)
    assert rows["score_1m_s"][4] is False  # strictly under 0.5 s
    assert rows["pose_default_vs_ace_cpp_50pct_ratio"][4] is True  # exactly 0.7x ACE's time is met
    assert rows["fill_vs_backbone_ratio"][3:] == (None, None)  # not measured


def test_bench_takes_one_thread_on_a_machine_busier_than_its_cores(monkeypatch):
    """Issue 37: on 2 busy cores, 2 torch threads wait at every barrier (the quick size ran past 9 minutes):
    with no --threads, a load above the usable cores means 1 thread, and a note says so."""
    from scrbench.benchmark.perf import runner

    monkeypatch.setattr(runner, "usable_cpus", lambda: 2)
    monkeypatch.setattr(runner, "load_average", lambda: 7.5)
    threads, note = runner.busy_threads(None)
    assert threads == 1 and note is not None and "load average 7.5 > 2 usable cores" in note
    assert runner.busy_threads(2) == (2, None)  # the user's choice stands
    monkeypatch.setattr(runner, "load_average", lambda: 1.5)
    assert runner.busy_threads(None) == (None, None)
    monkeypatch.setattr(runner, "load_average", lambda: None)  # no load average on this OS
    assert runner.busy_threads(None) == (None, None)


def test_speed_targets_are_recorded_by_default_and_checked_on_demand():
    """The benchmarks' ``speed_targets``: a missed target is recorded and printed, and fails the test only
    with ``--bench-targets``; a target whose figure was not measured fails either way."""
    from helpers.speed import meet_targets

    fast, slow = Target("a_ratio", ">=", 0.8, "a"), Target("b_s", "<", 1.0, "b")
    figures = {"a_ratio": 0.5, "b_s": 0.2}
    record: dict = {}
    assert meet_targets(figures, (fast, slow), enforce=False, record=record) == ["a_ratio = 0.5, target >= 0.8"]
    assert record["targets"]["a_ratio"] == {"value": 0.5, "op": ">=", "target": 0.8, "met": False}
    assert record["targets"]["b_s"]["met"] is True
    with pytest.raises(pytest.fail.Exception, match=r"speed target missed: a_ratio = 0\.5, target >= 0\.8"):
        meet_targets(figures, (fast, slow), enforce=True)
    assert meet_targets({"a_ratio": 0.9}, (fast,), enforce=True) == []
    for enforce in (False, True):
        with pytest.raises(pytest.fail.Exception, match="not measured: b_s"):
            meet_targets({"a_ratio": 0.9}, (fast, slow), enforce=enforce)


def _tox_commands() -> dict[str, str]:
    import configparser
    from pathlib import Path

    tox = configparser.ConfigParser(interpolation=None)
    tox.read(Path(__file__).resolve().parents[1] / "tox.ini")
    return {section.removeprefix("testenv:"): tox[section].get("commands", "") for section in tox.sections()}


def test_default_tox_records_speed_targets_and_the_benchmark_envs_check_them():
    """Issue 37: the default ``tox`` (its ``bench`` env) must pass on a busy machine, so it never checks a
    speed target; ``bench-targets`` and ``bench-full`` do. And no benchmark asserts a speed ratio of its
    own beside ``speed_targets``."""
    import re
    from pathlib import Path

    commands = _tox_commands()
    assert "--bench-targets" not in commands["bench"]
    assert "--bench-targets" in commands["bench-targets"] and "--bench-targets" in commands["bench-full"]
    own = re.compile(r"assert .*(_ratio|_fraction)[\"'\]]* *>= *[0-9.]+|_targets_met\(")
    for path in (Path(__file__).resolve().parent / "benchmarks").glob("*.py"):
        found = [line for line in path.read_text().splitlines() if own.search(line)]
        assert not found, (path.name, found)


def test_dsac_targets_only_with_the_dsac_backend(monkeypatch):
    others = tuple(b for b in pose_solver.BACKENDS if b != "dsac")
    monkeypatch.setattr(pose_solver, "BACKENDS", others)
    assert not any("dsac" in t.figure for t in active_targets())
    monkeypatch.setattr(pose_solver, "BACKENDS", (*others, "dsac"))
    dsac = {t.figure: t for t in active_targets() if "dsac" in t.figure}
    assert sorted(dsac) == ["pose_dsac_20pct_median_cm", "pose_dsac_50pct_median_cm",
                            "pose_dsac_vs_ace_cpp_20pct_ratio", "pose_dsac_vs_ace_cpp_50pct_ratio"]
    assert dsac["pose_dsac_vs_ace_cpp_50pct_ratio"].value == 1.0  # <= 1.0x ACE's C++ time
    assert (dsac["pose_dsac_50pct_median_cm"].op, dsac["pose_dsac_50pct_median_cm"].value) == ("<=", 0.2)


def test_pose_step_measures_every_backend_and_dsac_against_ace(monkeypatch):
    """Smoke size (one query per inlier ratio). Without a dsac backend in the pose solver, one stands
    in (the OpenCV solver under that name), so the figures dsac adds are checked either way."""
    if "dsac" not in pose_solver.BACKENDS:
        real = pose_step.pose_solver
        monkeypatch.setattr(pose_solver, "BACKENDS", (*pose_solver.BACKENDS, "dsac"))
        monkeypatch.setattr(pose_step, "pose_solver", lambda b, threads=2: real("opencv" if b == "dsac" else b,
                                                                                threads))
    notes: dict[str, str] = {}
    figures = pose_step.bench_pose(SIZES["smoke"], notes=notes)
    for pct in (50, 20):
        for b in (*pose_solver.BACKENDS, "pycolmap_defaults"):
            assert figures[f"pose_{b}_{pct}pct_ms"] > 0 and f"pose_{b}_{pct}pct_median_cm" in figures
        for label in ("default", "dsac"):
            ms = figures[f"pose_{pose_solver.DEFAULT_BACKEND if label == 'default' else 'dsac'}_{pct}pct_ms"]
            ace_ref = pose_step.ACE_CPP_MS[pct / 100]
            assert figures[f"pose_{label}_vs_ace_cpp_ref_{pct}pct_ratio"] == pytest.approx(ace_ref / ms)
            assert figures[f"pose_{label}_vs_ace_cpp_{pct}pct_ratio"] == pytest.approx(
                figures[f"pose_ace_cpp_estimated_{pct}pct_ms"] / ms)
    assert figures["pose_solver_queries_per_s"] > 0
    assert "16 / 137 ms" in notes["pose_vs_ace_cpp"]


def test_full_size_maps_the_generated_scene_without_kitti(tmp_path, monkeypatch):
    full = SIZES["full"]
    monkeypatch.delenv(KITTI_ENV, raising=False)
    scene, why = real_scene(full)
    assert scene is None and f"${KITTI_ENV} is not set" in why and "generated scene" in why
    monkeypatch.setenv(KITTI_ENV, str(tmp_path))
    scene, why = real_scene(full)
    assert scene is None and "no train/ folder" in why and str(tmp_path) in why
    (tmp_path / "train").mkdir()
    assert real_scene(full) == (tmp_path, "")
    assert real_scene(SIZES["quick"]) == (None, "")  # quick maps the generated scene by design


def test_rss_child_runs_as_a_module(tmp_path):
    """A two-frame generated scene, one epoch of a 4-view buffer: the cost is mostly importing torch."""
    cmd = [sys.executable, "-m", "scrbench.benchmark.perf.rss_child", "--work", str(tmp_path / "work"),
           "--frames", "2", "--epochs", "1", "--buffer-size", "4096", "--threads", "1"]
    proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "TQDM_DISABLE": "1"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = rss_child.parse_result(proc.stdout)
    assert result["frames"] == 2 and result["scene"] == "wall" and result["seconds"] > 0
    assert result["hwm_kib"] > 100 * 1024  # torch alone is more than 100 MiB resident
    assert (tmp_path / "work" / "model").is_dir()


def test_rss_child_bad_scene_is_one_line(tmp_path):
    missing = tmp_path / "missing"
    proc = subprocess.run([sys.executable, "-m", "scrbench.benchmark.perf.rss_child", "--work", str(tmp_path / "w"),
                           "--scene", str(missing)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and str(missing) in proc.stderr
    with pytest.raises(ValueError, match="no result line"):
        rss_child.parse_result(proc.stdout)



def test_interleaved_rounds_alternate_order_and_median_ratio_ignores_one_outlier():
    from scrbench.benchmark.perf.timing import interleaved_rounds, median_speed_ratio

    calls: list[str] = []
    seconds = {"a": iter([9.0, 1.0, 1.0, 50.0, 1.0]), "b": iter([9.0, 2.0, 2.0, 2.0, 2.0])}

    def loop(name: str):
        def run() -> float:
            calls.append(name)
            return next(seconds[name])
        return run

    rounds = interleaved_rounds({"a": loop("a"), "b": loop("b")}, 4)
    assert calls == ["a", "b", "a", "b", "b", "a", "a", "b", "b", "a"]  # warm-up, then A B, B A, A B, B A
    assert rounds == {"a": [1.0, 1.0, 50.0, 1.0], "b": [2.0, 2.0, 2.0, 2.0]}
    assert median_speed_ratio(rounds, "a", "b") == 2.0


def test_interleaved_rounds_run_on_until_their_time_floor():
    import time

    from scrbench.benchmark.perf.timing import interleaved_rounds

    def loop() -> float:
        time.sleep(0.01)
        return 0.01

    start = time.perf_counter()
    rounds = interleaved_rounds({"a": loop, "b": loop}, 1, min_seconds=0.1)
    assert time.perf_counter() - start >= 0.1
    assert len(rounds["a"]) == len(rounds["b"]) >= 4  # each round takes >= 0.02 s
    assert len(interleaved_rounds({"a": loop}, 2)["a"]) == 2  # no floor: exactly the repeats


def test_store_step_growth_exponent_and_one_command():
    from scrbench.benchmark.perf.steps.store import growth_exponent, run_command

    # the slope of log seconds against log N: a power law's exponent, exactly
    assert growth_exponent([10, 100, 1000], [0.5, 5.0, 50.0]) == pytest.approx(1.0)
    assert growth_exponent([10, 100, 1000], [2.0, 2.0, 2.0]) == pytest.approx(0.0, abs=1e-12)
    assert growth_exponent([10, 1000], [1.0, 100.0 ** 0.5]) == pytest.approx(0.5)
    assert math.isnan(growth_exponent([10], [1.0]))
    wall, cpu, peak_kib = run_command(["--version"])
    assert wall > 0 and cpu > 0 and peak_kib > 10_000  # a Python process's peak, in KiB
    with pytest.raises(RuntimeError, match="exited 2"):
        run_command(["no-such-command"])


@pytest.mark.slow
def test_store_step_at_the_smoke_size(tmp_path):
    from scrbench.benchmark.perf.steps.store import COMMANDS

    figures = BENCH_STEPS.get("store").run(SIZES["smoke"], None, tmp_path, {}, {})
    for n in SIZES["smoke"].store_runs:
        for command in COMMANDS:
            assert figures[f"store_{command}_{n}_cpu_s"] > 0
        assert figures[f"store_export_{n}_rss_mib"] > 10
        assert 0.01 < figures[f"store_report_{n}_site_mib"] < 50  # the site was written and measured
    assert all(math.isfinite(figures[f"store_{c}_growth_exponent"]) for c in COMMANDS)
    assert figures["store_bytes_per_query"] > 100
    assert not list(tmp_path.iterdir()) or all(not p.name.startswith("store") for p in tmp_path.iterdir())
