"""``scrbench synth {outdoor,indoor} OUT``: generate a procedural synthetic scene in the ACE layout
(plus depth and labels). Reuses OUT when it already holds the same scene."""

from __future__ import annotations

import time
from pathlib import Path

import click

from scrbench.benchmark.commands.options import emit_json, json_option, quiet_option
from scrbench.datasets.synthetic import KINDS, SyntheticConfig, generate_scene, is_complete, synthetic_scene_name


@click.command("synth")
@click.argument("kind", type=click.Choice(KINDS))
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@click.option("--seed", type=int, default=0, show_default=True, help="Scene seed (same seed, same files).")
@click.option("--frames", type=(int, int), default=None, metavar="MAPPING QUERY",
              help="Numbers of mapping and query frames [default: 60 20].")
@click.option("--width", type=int, default=None, help="Image width in pixels [default: 320].")
@click.option("--height", type=int, default=None, help="Image height in pixels [default: 240].")
@click.option("--focal", type=float, default=None, help="Focal length in pixels [default: 0.82 x width].")
@json_option()
@quiet_option()
def synth(kind: str, out: Path, seed: int, frames: tuple[int, int] | None, width: int | None,
          height: int | None, focal: float | None, as_json: bool) -> None:
    """Generate the KIND synthetic scene into OUT."""
    changes: dict[str, object] = {}
    if frames is not None:
        changes["n_mapping"], changes["n_query"] = frames
    if width is not None:
        changes["width"] = width
    if height is not None:
        changes["height"] = height
    if focal is not None:
        changes["focal"] = focal
    cfg = SyntheticConfig(**changes)  # type: ignore[arg-type]
    reused = is_complete(out, kind, seed, cfg)
    start = time.perf_counter()
    generate_scene(kind, out, seed=seed, config=cfg)
    seconds = time.perf_counter() - start
    if as_json:
        emit_json({"path": str(out), "name": synthetic_scene_name(kind, seed, cfg), "kind": kind, "seed": seed,
                   "mapping": cfg.n_mapping, "query": cfg.n_query, "width": cfg.width, "height": cfg.height,
                   "reused": reused, "seconds": None if reused else seconds})
        return
    took = "reused" if reused else f"{seconds:.1f} s"
    click.echo(f"{out}: synthetic {kind} scene {synthetic_scene_name(kind, seed, cfg)}, seed {seed}, {cfg.n_mapping} "
               f"mapping + {cfg.n_query} query frames, {cfg.width}x{cfg.height} px ({took})", err=True)
