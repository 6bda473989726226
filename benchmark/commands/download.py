"""``scrbench download DATASET``: fetch a dataset's release archives, verify, unpack, prepare, check.

Scenes land in the ACE layout under ``<data-root>/<dataset>/<Scene>``, the names the built-in
suites use. See docs/datasets.md for what is verified and where each dataset comes from.
"""

from __future__ import annotations

from pathlib import Path

import click

from scrbench.benchmark.commands.options import FiniteFloatRange, multi_option, quiet_option
from scrbench.datasets.download import DATASET_NAMES, DownloadOptions, download_dataset, get_dataset
from scrbench.datasets.download.archives import parse_size
from scrbench.datasets.download.catalog import PrepareOptions
from scrbench.datasets.download.http import TransferLimits
from scrbench.defaults import DATA_ENV, MIRROR_ENV
from scrbench.defaults import data_root as resolve_data_root
from scrbench.errors import ScrbenchError


def _size(ctx: click.Context, param: click.Parameter, value: str | None) -> int | None:
    """``--max-unpacked 64G`` -> bytes (units are powers of 1024)."""

    if value is None:
        return None
    try:
        return parse_size(value)
    except ValueError as exc:
        raise click.BadParameter(str(exc), ctx=ctx, param=param) from None


@click.command()
@click.argument("dataset", required=False)
@multi_option("--scenes", "scenes", metavar="NAMES", help="Scenes to get (default: all; see --list)")
@click.option("--data-root", type=click.Path(file_okay=False, path_type=Path),
              help=f"Where scenes go, as <data-root>/<dataset>/<Scene> (default: ${DATA_ENV} or ./data).")
@click.option("--mirror", metavar="URL",
              help=f"Replace the scheme and host of every download URL (default: ${MIRROR_ENV}).")
@click.option("--archive", "archives", multiple=True, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="A local copy of a release archive to use instead of downloading (repeatable).")
@click.option("--from", "from_dir", type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="A folder holding the release archives under their own names (e.g. ShopFacade.zip).")
@click.option("--force", is_flag=True, help="Prepare scenes again even when already prepared and checked.")
@click.option("--height", type=click.IntRange(min=8), default=480, show_default=True,
              help="Output image height in pixels (focal lengths scale with it).")
@click.option("--depth", is_flag=True, help="Keep the depth maps (7scenes).")
@click.option("--keep-raw", is_flag=True, help="Keep the unpacked archives (under <data-root>/.scrbench-work).")
@click.option("--max-unpacked", callback=_size, metavar="SIZE",
              help="Most bytes one archive may unpack, e.g. 64G (default: the dataset's, docs/datasets.md).")
@click.option("--max-download", callback=_size, metavar="SIZE",
              help="Most bytes one archive may download, e.g. 40G (default: the dataset's unpack cap, "
                   "docs/datasets.md).")
@click.option("--max-ratio", type=click.FloatRange(min=1.0), metavar="N",
              help="Most times a member may inflate its compressed size (default: 100).")
@click.option("--deadline", type=FiniteFloatRange(min=0, min_open=True), default=24 * 3600.0, show_default=True,
              metavar="SECONDS", help="Most seconds one archive's download may take, all retries included.")
@click.option("--min-rate", callback=_size, default="1K", show_default=True, metavar="BYTES",
              help="Slowest rate kept up, bytes/s over 60 s (e.g. 10K); a slower connection is resumed anew.")
@click.option("--list", "list_only", is_flag=True, help="List the datasets, their scenes and sources.")
@quiet_option()
def download(dataset: str | None, scenes: tuple[str, ...], data_root: Path | None, mirror: str | None,
             archives: tuple[Path, ...], from_dir: Path | None, force: bool, height: int, depth: bool,
             keep_raw: bool, max_unpacked: int | None, max_download: int | None, max_ratio: float | None,
             deadline: float, min_rate: int, list_only: bool) -> None:
    """Download DATASET (cambridge, 7scenes, 12scenes, indoor6, wayspots) and prepare its scenes."""

    if list_only:
        for name in [dataset] if dataset else DATASET_NAMES:
            spec = get_dataset(name)
            source = spec.archive(spec.scenes[0]).url or "manual download (see docs/datasets.md)"
            click.echo(f"{spec.name}: {spec.title}; scenes {', '.join(spec.scenes)}; from {source} ...")
        return
    if dataset is None:
        raise ScrbenchError(f"name a dataset: one of {', '.join(DATASET_NAMES)} (or --list)")
    options = DownloadOptions(
        data_root=resolve_data_root(data_root),
        mirror=mirror,
        archives=archives,
        from_dir=from_dir,
        force=force,
        keep_raw=keep_raw,
        max_unpacked=max_unpacked,
        max_ratio=max_ratio,
        max_download=max_download,
        transfer=TransferLimits(deadline=deadline, min_rate=float(min_rate)),
        prepare=PrepareOptions(height=height, depth=depth),
    )
    outcomes = download_dataset(dataset, list(scenes) or None, options, echo=lambda m: click.echo(m, err=True))
    done = sum(o.status == "prepared" for o in outcomes)
    click.echo(f"{len(outcomes)} scenes ready under {options.data_root} ({done} prepared, "
               f"{len(outcomes) - done} already there)", err=True)
