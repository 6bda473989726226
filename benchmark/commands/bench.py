"""``scrbench bench``: measure the hot paths (``scrbench.benchmark.perf``), print them as a table (or one JSON
object) and store them as a done run (suite ``bench``, method ``bench``, scene = the host name), so
``scrbench compare OLD.db NEW.db --suite bench`` flags timing regressions. Within-run ratios
(``*_ratio``) are the figures to gate on where the machine is shared; absolute times are stored too.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from scrbench.benchmark.commands.options import device_option, json_option, multi_option, quiet_option, store_option
from scrbench.benchmark.perf import BENCH_STEPS, SIZES, active_targets, run_all
from scrbench.benchmark.perf.steps import resolve_steps
from scrbench.defaults import store_path
from scrbench.methods.base import config_hash
from scrbench.progress import is_quiet


def _format(value: float) -> str:
    if isinstance(value, int) or (isinstance(value, float) and value.is_integer() and abs(value) < 1e6):
        return f"{int(value)}"
    a = abs(value)
    if a >= 1e9:
        return f"{value:.3e}"
    if a >= 100:
        return f"{value:,.0f}"
    if a >= 1:
        return f"{value:.2f}"
    return f"{value:.4g}"


def _record(store_path: Path, result, started: float, finished: float) -> int:
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.results.store import ResultStore, new_run_record

    config = {"bench_size": result.size, "threads": result.info["threads"]}
    run = new_run_record(
        suite="bench", method="bench", family="bench", config=config,
        config_hash=config_hash(config), scene=str(result.info.get("host") or "machine"),
        dataset="machine", seed=0, profile=result.size, device=str(result.info["device"]), backbone="xfeat",
        started_at=started, finished_at=finished, status="done", extra={"info": result.info, "notes": result.notes})
    with ResultStore(store_path) as store:
        # the latest measurement of this mode replaces the previous one: compare two stores to track it
        return store.record(run, None, result.figures, replace=True)


@click.command()
@click.option("--quick", is_flag=True, help="The CI size: a few minutes on 2 cores, busy ones included "
              "(docs/performance.md).")
@click.option("--size", type=click.Choice(list(SIZES)), default=None,
              help="Explicit size (smoke: seconds, for tests; default full, or quick with --quick).")
@json_option("Print one JSON object instead of the table.")
@store_option()
@click.option("--no-store", is_flag=True, help="Measure and print only.")
@device_option()
@click.option("--threads", type=click.IntRange(min=1), default=None,
              help="torch threads (default: the usable cores; 1 is often faster on a machine loaded by others). "
              "RANSAC always runs 2 threads, the condition of the ACE C++ reference times.")
@multi_option("--only", metavar="STEP", help=f"Only these steps (they run in this order: "
              f"{', '.join(BENCH_STEPS.names())})")
@quiet_option()
def bench(quick: bool, size: str | None, as_json: bool, store: Path | None, no_store: bool, device: str | None,
          threads: int | None, only: tuple[str, ...]) -> None:
    """Benchmark the hot paths and store the figures."""

    name = size or ("quick" if quick else "full")
    steps = [step.name for step in resolve_steps(only or None)]  # unknown names: one line, before any work
    path = store_path(store)
    started = time.time()
    result = run_all(name, device, progress=None if is_quiet() else lambda step: click.echo(f"bench: {step}", err=True),
                     steps=steps, threads=threads)
    finished = time.time()
    run_id = None if no_store else _record(path, result, started, finished)
    checked = [(t, result.figures.get(t.figure), t.met(result.figures)) for t in active_targets()]
    if as_json:
        payload = result.as_json()
        payload["run_id"] = run_id
        payload["targets"] = [{"figure": t.figure, "op": t.op, "target": t.value, "value": v, "met": m,
                               "measures": t.measures} for t, v, m in checked]
        click.echo(json.dumps(payload, default=str))
        return
    info = result.info
    click.echo(f"scrbench bench ({name}) on {info['host']}: {info['cpu']}, {info['threads']} threads, "
               f"device {info['device']}, torch {info['torch']}, load {info.get('load_avg_1min', float('nan')):.1f}")
    width = max(len(k) for k in result.figures)
    for key, value in result.figures.items():
        click.echo(f"  {key:<{width}}  {_format(value)}")
    click.echo("targets:")
    for t, measured, met in checked:
        state = "not measured" if met is None else ("met" if met else "MISSED")
        shown = "-" if measured is None else _format(measured)
        click.echo(f"  {t.figure:<{width}}  {shown} {t.op} {t.value:.3g}: {state} ({t.measures})")
    for key, note in result.notes.items():
        if key != "size":
            click.echo(f"note ({key}): {note}")
    if run_id is not None:
        click.echo(f"stored as run {run_id} in {path}", err=True)
