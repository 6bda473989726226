"""``scrbench claims [FILE ...]``: the paper's findings (or yours) judged on a suite's runs, with their spread.

Without FILE it judges ``results/reference/claims.toml``. Every file is validated before the store is
read: a bad claim is one line naming the file, the claim and the problem (exit status 2). How claims
are judged, and how to read a verdict: docs/claims.md.
"""

from __future__ import annotations

from pathlib import Path

import click

from scrbench import defaults
from scrbench.benchmark.commands.options import (
    bootstrap_options,
    emit_json,
    existing_store,
    exit_with,
    json_option,
    multi_option,
    store_option,
)
from scrbench.methods.registry import declared_methods


@click.command()
@click.argument("files", nargs=-1, type=click.Path(dir_okay=False, path_type=Path))
@store_option()
@click.option("--suite", default=None, help="The suite whose runs are judged (default: the store's only suite).")
@multi_option("--scenes", metavar="SCENE", help="Judge only these stored scenes (names as `scrbench runs` lists them; "
              "repeat the option or separate with commas); every claim's scenes and average are then these.")
@bootstrap_options("the differences' confidence intervals", "(pair of methods, scene)")
@click.option("--adjust", type=click.Choice(["holm", "bh", "none"]), default="holm", show_default=True,
              help="The family-wise procedure the verdicts are read under, over every judged decision of the claims "
                   "given: holm (family-wise error rate), bh (Benjamini-Hochberg, false discovery rate) or none; the "
                   "interval's own verdict is shown beside it.")
@click.option("--allow-unconverged", is_flag=True,
              help="Judge claims on runs whose regime check failed (runs.extra regime ok = false) instead of "
                   "calling them unconverged.")
@click.option("--strict", is_flag=True, help="Exit 1 when any claim is contradicted (under --adjust).")
@json_option("Print one JSON list of rows {id, scope, verdict, verdict_unadjusted, a_value, b_value, diff, ci_low, "
             "ci_high, p_value, p_adjusted, n_seeds_a, n_seeds_b, basis}.")
@click.option("--html", "html", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Also write OUT/claims.html; OUT may be a report folder.")
def claims(files: tuple[Path, ...], store: Path | None, suite: str | None, scenes: tuple[str, ...],
           confidence: float, resamples: int, bootstrap_seed: int, adjust: str, allow_unconverged: bool,
           strict: bool, as_json: bool, html: Path | None) -> None:
    """Judge the paper's claims (or FILE's) on a suite's runs; --strict exits 1 on a contradiction."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.presentation.claims import judge_store, load_claims
    from scrbench.benchmark.results.store import ResultStore

    path = defaults.store_path(store)
    stored: set[str] = set()
    if path.is_file():
        with ResultStore(path, readonly=True) as db:
            stored = {str(m) for m in db.runs()["method"]}
    # every claim is checked before anything is judged; it may name any registered method, or one the
    # store holds (a plugin's, poses imported with `scrbench score`)
    chosen = load_claims(list(files) or None, methods=set(declared_methods()) | stored)
    path = existing_store(store)
    result = judge_store(path, chosen, suite, level=confidence, n_resamples=resamples, seed=bootstrap_seed,
                         scenes=scenes or None, procedure=adjust, allow_unconverged=allow_unconverged)
    if html is not None:
        # lazy: loads matplotlib ~1.9 s, pandas ~1.3 s, jinja2 ~0.2 s (cold); not every user of this module needs it
        from scrbench.benchmark.presentation.report import write_claims_html

        click.echo(f"wrote {write_claims_html(result, html)}", err=True)
    if as_json:
        emit_json(result.to_records())
    else:
        click.echo(result.to_markdown().rstrip("\n"))
    exit_with(1 if strict and result.contradicted else 0)
