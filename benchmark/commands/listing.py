"""``scrbench methods``, ``scrbench suites``, ``scrbench runs``: what can run and what has run."""

from __future__ import annotations

import json
from pathlib import Path

import click

from scrbench.benchmark.commands.options import (
    data_root_option,
    emit_json,
    existing_store,
    json_option,
    multi_option,
    store_option,
)
from scrbench.benchmark.results.regime import regime_text, run_budget, run_regime

#: The columns ``scrbench runs`` lists (those the store has), in this order.
_LISTED = ("run_id", "suite", "method", "scene", "seed", "status", "median_t_cm", "median_r_deg",
           "recall_5cm_5deg_pct", "mapping_s", "model_bytes", "profile", "backbone", "device", "code_version",
           "error")


@click.command()
@json_option()
def methods(as_json: bool) -> None:
    """List the registered methods: built-in ones and those of installed plugins (entry-point group
    ``scrbench.methods``)."""

    from scrbench.methods.registry import available_methods  # lazy: `runs` needs no registry

    found = available_methods()
    if as_json:
        emit_json(found)
        return
    for name, origin in found.items():
        click.echo(f"{name:<22} {origin}")


@click.command()
@json_option()
def suites(as_json: bool) -> None:
    """List the built-in suites."""

    from scrbench.benchmark.suites import builtin_suites, load_suite  # lazy: `runs` reads no suite

    rows = []
    for name in sorted(builtin_suites()):
        s = load_suite(name)
        rows.append({"name": s.name, "methods": len(s.methods), "scenes": len(s.scenes), "profile": s.profile,
                     "tables": list(s.tables), "description": s.description})
    if as_json:
        emit_json(rows)
        return
    for r in rows:
        click.echo(f"{r['name']:<11} {r['methods']:>2} methods x {r['scenes']:>2} scenes  profile={r['profile']:<6}"
                   f" {r['description']}")


@click.command()
@store_option()
@multi_option("--suite", "suites", metavar="SUITE", help="Only these suites (error-mask and error_mask alike)")
@multi_option("--method", "methods", metavar="METHOD", help="Only these methods")
@multi_option("--scene", "scenes", metavar="SCENE",
              help="Only these scenes: the stored names, or any scene spec (synthetic:indoor, a path, a name under "
                   "the data root), mapped to the name the store shows")
@click.option("--status", type=click.Choice(["done", "failed"]), default=None)
@data_root_option()
@json_option()
def runs(store: Path, suites: tuple[str, ...], methods: tuple[str, ...], scenes: tuple[str, ...], status,
         data_root: Path | None, as_json: bool) -> None:
    """List the runs the store holds."""
    # lazy: the store module imports neither pandas nor NumPy; the text listing below needs neither
    # (--json keeps pandas' conversion of the frame, so its numbers are written as before)
    from scrbench.benchmark.results.store import ResultStore

    store = existing_store(store)
    with ResultStore(store, migrate=False) as db:
        everything = db.run_rows()
        filters: dict = {"status": status, "method": list(methods) or None}
        if suites:
            from scrbench.benchmark.suites import suite_key  # lazy: loads YAML and the method profiles

            wanted = {suite_key(s) for s in suites}
            known_suites = sorted({r["suite"] for r in everything})
            filters["suite"] = sorted({s for s in known_suites if suite_key(s) in wanted}) or list(suites)
        if scenes:
            from scrbench.benchmark.execution.scenes import stored_scene_names  # lazy: loads the scene readers

            filters["scene"] = stored_scene_names(scenes, known={r["scene"] for r in everything}, root=data_root)
        chosen = {k: v for k, v in filters.items() if v}
        if as_json:
            table = db.runs(**chosen)
        rows = db.run_rows(**chosen) if chosen else everything  # no filter: the listing already read
    if as_json:
        stored = [{"extra": e, "status": s} for e, s in zip(table["extra"], table["status"], strict=True)] \
            if "extra" in table else [{}] * len(table)
        table = table[[c for c in _LISTED if c in table]]
        if "error" in table:  # a done run has no error: a blank cell, not "None"
            table = table.assign(error=table["error"].fillna("").astype(str))
        records = json.loads(table.to_json(orient="records"))
        for record, run in zip(records, stored, strict=True):
            regime = run_regime(run)  # a failed run is never in regime
            record.update(regime_ok=regime["ok"], regime=regime, budget=run_budget(run.get("extra")))
        emit_json(records)
    elif not rows:
        click.echo("no runs", err=True)
    else:
        from scrbench.benchmark.presentation.text_table import text_table

        cols = [c for c in _LISTED if c in rows[0]]  # every row has the same keys
        cols[cols.index("status") + 1:cols.index("status") + 1] = ["regime"]
        cols[cols.index("mapping_s"):cols.index("mapping_s")] = ["budget"]
        shown = [{**r, "error": "" if r.get("error") is None else str(r["error"]),
                  "regime": regime_text(run_regime(r)), "budget": _budget_cell(r.get("extra"))}
                 for r in rows]
        click.echo(text_table(shown, cols, float_format=lambda v: f"{v:.3g}"))


def _budget_cell(extra) -> str:
    """``20ep 580x1``: epochs, steps per head and heads, short enough for the listing's width."""
    budget = run_budget(extra)
    return "-" if budget is None else f"{budget['epochs']}ep {budget['steps_per_head']}x{budget['heads']}"
