"""The store-reading commands at a researcher's scale: ``runs``, ``tables``, ``history``, ``compare``,
``export`` and ``report`` (``tables``, ``compare`` and ``report`` twice: cold, then again on the
unchanged store) on synthetic stores of N runs x M queries (``fixtures.synthetic_store``), each
command a fresh ``scrbench`` process (its start-up counts, as it does for a person), and the growth
fitted.

Figures, per N of the size's ``store_runs``: ``store_<command>_<N>_s`` (wall seconds) and
``store_<command>_<N>_cpu_s`` (the child's user + system CPU seconds: on a shared machine the wall
time measures the neighbours too), ``store_export_<N>_rss_mib`` (the export's peak RSS: flat in N
when it streams), ``store_report_<N>_site_mib`` (the report site's size), and per command
``store_<command>_growth_exponent``: the slope of log CPU seconds against log N over the sizes (1 is
linear; start-up, the same at every N, pulls it below 1). ``store_bytes_per_query`` is the file's
size over its queries at the largest N."""

from __future__ import annotations

import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from scrbench.benchmark.perf.sizes import BenchSize
from scrbench.benchmark.perf.steps.base import BenchStep

#: The commands measured, in this order: name -> the arguments after ``scrbench`` (``{store}``,
#: ``{other}``, ``{out}`` filled in). ``compare`` compares the store with a copy of itself (every method
#: and scene paired); ``*_again`` is the same command a second time (warm: its kept results are read).
COMMANDS: dict[str, tuple[str, ...]] = {
    "runs": ("runs", "--store", "{store}"),
    "history": ("history", "--method", "ace", "--scene", "{scene}", "--store", "{store}"),
    "tables": ("tables", "--store", "{store}", "--out", "{out}"),
    # the same again on the unchanged store: the bootstrap samples kept by the first call are read back
    "tables_again": ("tables", "--store", "{store}", "--out", "{out}"),
    "compare": ("compare", "{store}", "{other}"),
    "compare_again": ("compare", "{store}", "{other}"),
    "export": ("export", "{out}/queries.csv", "--store", "{store}"),
    # the HTML report into a new folder (the tables' samples kept by ``tables`` above), then again
    # into the same folder on the unchanged store (incremental: nothing redrawn)
    "report": ("report", "--html", "{out}/site", "--store", "{store}"),
    "report_again": ("report", "--html", "{out}/site", "--store", "{store}"),
}
_PEAK_LINE = "store-step-peak-kib: "
#: Runs ``scrbench`` in this process and prints its peak RSS (VmHWM) when it exits, however it exits.
_WITH_PEAK = ("import atexit, sys\n"
              "from scrbench.benchmark.perf.rss_child import peak_rss_kib\n"
              f"atexit.register(lambda: print({_PEAK_LINE!r} + str(peak_rss_kib()), file=sys.stderr))\n"
              "from scrbench.benchmark.cli import main\n"
              "sys.argv = ['scrbench', *sys.argv[1:]]\n"
              "sys.exit(main())\n")


def run_command(args: list[str], timeout_s: float = 3600.0) -> tuple[float, float, int]:
    """(wall seconds, CPU seconds, peak RSS KiB) of one ``scrbench`` process with ``args``; a
    failing command raises with its last lines (a benchmark of an error is no benchmark)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", _WITH_PEAK, *args], capture_output=True, text=True,
                          timeout=timeout_s, env={**os.environ, "SCRBENCH_QUIET": "1"})
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode not in (0, 1):  # compare exits 1 on a regression, which is a result
        tail = "\n".join(done.stderr.strip().splitlines()[-3:])
        raise RuntimeError(f"scrbench {' '.join(args)} exited {done.returncode}: {tail}")
    peaks = [int(line[len(_PEAK_LINE):]) for line in done.stderr.splitlines() if line.startswith(_PEAK_LINE)]
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, peaks[-1] if peaks else 0


def growth_exponent(sizes: list[int], seconds: list[float]) -> float:
    """The least-squares slope of log seconds against log size (NaN with fewer than two sizes)."""
    if len(sizes) < 2 or min(seconds) <= 0:
        return math.nan
    return float(np.polyfit(np.log(sizes), np.log(seconds), 1)[0])


def bench_store(size: BenchSize, workdir: Path) -> dict[str, float]:
    """Each command of ``COMMANDS`` on a store of N runs x ``size.store_queries`` queries, for each N
    of ``size.store_runs`` (the stores are written first, by ``synthetic_store``; not timed)."""
    import shutil

    from scrbench.benchmark.perf.fixtures import synthetic_store

    figures: dict[str, float] = {}
    if not size.store_runs:
        return figures
    cpu: dict[str, list[float]] = {name: [] for name in COMMANDS}
    for n in size.store_runs:
        folder = workdir / f"store{n}"
        folder.mkdir(parents=True, exist_ok=True)
        made = synthetic_store(folder / "store.sqlite", n, size.store_queries)
        other = folder / "copy.sqlite"
        shutil.copyfile(made.path, other)
        values = {"store": str(made.path), "other": str(other), "scene": made.scenes[0], "out": str(folder / "out")}
        for name, template in COMMANDS.items():
            wall, cpu_s, peak_kib = run_command([part.format(**values) for part in template])
            figures[f"store_{name}_{n}_s"] = wall
            figures[f"store_{name}_{n}_cpu_s"] = cpu_s
            cpu[name].append(cpu_s)
            if name == "export":
                figures[f"store_export_{n}_rss_mib"] = peak_kib / 1024
            if name == "report":
                site = Path(values["out"]) / "site"
                figures[f"store_report_{n}_site_mib"] = sum(
                    f.stat().st_size for f in site.rglob("*") if f.is_file()) / 2**20
        figures["store_bytes_per_query"] = made.path.stat().st_size / (n * size.store_queries)
        shutil.rmtree(folder)  # a 1,000-run store is 600 MB: the next size needs the room
    for name, cpu_seconds in cpu.items():
        figures[f"store_{name}_growth_exponent"] = growth_exponent(list(size.store_runs), cpu_seconds)
    return figures


STEP = BenchStep("store", bench_store,
                 "store-reading commands (runs, history, tables, compare, export, report) at N runs",
                 uses_device=False, uses_workdir=True)
