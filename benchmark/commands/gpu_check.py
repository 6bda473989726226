"""``scrbench gpu-check``: the ``paper`` profile on one card (``benchmark.perf.gpu_check``)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from scrbench.benchmark.commands.options import device_option, json_option, multi_option, quiet_option
from scrbench.benchmark.perf.gpu_check import METHODS
from scrbench.benchmark.perf.gpu_check import gpu_check as run_check
from scrbench.benchmark.suites import parse_settings


@click.command("gpu-check")
@device_option("auto (default: CUDA when present), cuda, cuda:N or cpu.")
@click.option("--scene", default="synthetic:outdoor", show_default=True,
              help="A scene folder or synthetic:KIND[:SEED] (generated under --work).")
@multi_option("--methods", "methods", metavar="METHOD", help="Methods to check (default: ace, egfs).")
@click.option("--backbone", default="xfeat", show_default=True, help="Backbone override.")
@click.option("--expander", default=None,
              help="Expander override (default: sam-onnx when the SAM files are set, else segments).")
@multi_option("--set", "settings", metavar="FIELD=VALUE",
              help="Override profile fields, common or a family's (epochs=3, egfs.tau=0.2)")
@click.option("--work", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder for the scene and models (default: a temporary one).")
@click.option("--record", "json_out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the figures to this JSON file, rewritten after every method (a run stopped by a time "
                   "limit keeps the methods that finished).")
@json_option("Print the figures as one JSON document on stdout (the lines go to stderr).")
@click.option("--budget-s", type=float, default=540.0, show_default=True,
              help="Skip a method predicted to end past this many seconds.")
@quiet_option()
def gpu_check(device: str | None, scene: str, methods: tuple[str, ...], backbone: str, expander: str | None,
              settings: tuple[str, ...], work: Path | None, json_out: Path | None, as_json: bool,
              budget_s: float) -> None:
    """The paper profile on one card: map a generated scene with ace and egfs, print what it cost."""


    figures = run_check(device, scene, methods or METHODS, backbone, expander, parse_settings(settings, "--set"),
                        work, json_out, budget_s, echo=lambda line: click.echo(line, err=as_json))
    if as_json:
        click.echo(json.dumps(figures, default=str))
