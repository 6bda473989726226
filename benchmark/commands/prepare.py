"""``scrbench prepare {cambridge,indoor6,7scenes,12scenes,colmap}``: convert raw datasets to the ACE layout.

Every subcommand is idempotent and resumable: rerunning it skips the frames already written with
the same pose, calibration and size, and finishes what an interrupted run left.
"""

from __future__ import annotations

from pathlib import Path

import click

from scrbench.benchmark.commands.options import emit_json, json_option, quiet_option
from scrbench.datasets.ace_layout import PrepareReport
from scrbench.datasets.cambridge import prepare_cambridge
from scrbench.datasets.colmap import ColmapSplit, prepare_colmap
from scrbench.datasets.indoor6 import prepare_indoor6
from scrbench.datasets.sevenscenes import PoseVariant, prepare_7scenes
from scrbench.datasets.twelvescenes import prepare_12scenes
from scrbench.errors import ScrbenchError

_existing_dir = click.Path(exists=True, file_okay=False, path_type=Path)
_height = click.option("--height", type=click.IntRange(min=8), default=480, show_default=True,
                       help="Output image height in pixels (focal lengths scale with it).")
_quiet = quiet_option()
_pgt_poses = click.option(
    "--poses", "pose_files", multiple=True, type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Pseudo-ground-truth pose file(s) in the format of the 'Limits of Pseudo Ground Truth' release "
         "(rgb_file qw qx qy qz tx ty tz [f] per line, world-to-camera); repeat for train and test. Frames they "
         "leave out are dropped.")
_gt_source = click.option(
    "--gt-source", help="Which ground truth the poses are, recorded in scene.json and shown in the tables' scene "
                        "headers (default: D-SLAM for the shipped poses; for --poses files what their release "
                        "folder says, pgt/sfm or pgt/dslam, else SfM).")
_json = json_option()


def _report(report: PrepareReport, as_json: bool) -> None:
    """The prepared scene's counts: what the step did, so messages (stderr); the JSON document on stdout."""
    if as_json:
        emit_json({"out": str(report.out), "frames": report.frames, "written": report.written,
                   "skipped": report.skipped, "removed": report.removed, "dropped": report.dropped,
                   "notes": report.notes})
        return
    for line in report.lines():
        click.echo(line, err=True)


@click.group()
def prepare() -> None:
    """Convert a raw dataset (Cambridge, Indoor6, 7-Scenes, 12-Scenes, COLMAP) to the ACE layout."""


@prepare.command()
@click.argument("raw_scene", type=_existing_dir)
@click.argument("out", type=click.Path(path_type=Path))
@_height
@_quiet
@_json
def cambridge(raw_scene: Path, out: Path, height: int, as_json: bool) -> None:
    """Cambridge Landmarks scene RAW_SCENE (dataset_*.txt, reconstruction.nvm, seq*/) -> OUT."""

    _report(prepare_cambridge(raw_scene, out, height=height), as_json)


@prepare.command()
@click.argument("raw_scene", type=_existing_dir)
@click.argument("out", type=click.Path(path_type=Path))
@_height
@click.option("--include-val", is_flag=True, help="Map with the train and val lists (default: train).")
@_quiet
@_json
def indoor6(raw_scene: Path, out: Path, height: int, include_val: bool, as_json: bool) -> None:
    """Indoor6 scene RAW_SCENE (images/, <scene>_{train,val,test}.txt) -> OUT."""

    _report(prepare_indoor6(raw_scene, out, height=height, include_val=include_val), as_json)


@prepare.command("7scenes")
@click.argument("raw_scene", type=_existing_dir)
@click.argument("out", type=click.Path(path_type=Path))
@_height
@click.option("--depth", is_flag=True, help="Keep the depth maps (converted to 0 = no depth).")
@_pgt_poses
@click.option("--calibrated-poses", is_flag=True,
              help="Register the shipped poses (depth sensor) to the RGB sensor, as ACE's default setup does.")
@_gt_source
@click.option("--name", help="Scene name (default: the raw folder's name; with --poses, <name>-<gt>, e.g. chess-sfm).")
@_quiet
@_json
def sevenscenes(raw_scene: Path, out: Path, height: int, depth: bool, pose_files: tuple[Path, ...],
                calibrated_poses: bool, gt_source: str | None, name: str | None, as_json: bool) -> None:
    """7-Scenes scene RAW_SCENE (TrainSplit.txt, TestSplit.txt, seq-NN/) -> OUT."""

    if pose_files and calibrated_poses:
        raise ScrbenchError("choose one pose variant: --poses FILE (pseudo ground truth) or --calibrated-poses")
    variant = PoseVariant.PGT if pose_files else PoseVariant.CALIBRATED if calibrated_poses else PoseVariant.ORIGINAL
    _report(prepare_7scenes(raw_scene, out, height=height, variant=variant, pgt_files=pose_files, depth=depth,
                            name=name, gt_source=gt_source), as_json)


@prepare.command("12scenes")
@click.argument("raw_scene", type=_existing_dir)
@click.argument("out", type=click.Path(path_type=Path))
@_height
@click.option("--name", help="Scene name (default: <building>_<room>, e.g. apt1_kitchen; with --poses "
                             "<building>_<room>-<gt>, e.g. apt1_kitchen-sfm).")
@_pgt_poses
@_gt_source
@_quiet
@_json
def twelvescenes(raw_scene: Path, out: Path, height: int, name: str | None, pose_files: tuple[Path, ...],
                 gt_source: str | None, as_json: bool) -> None:
    """12-Scenes room RAW_SCENE (info.txt, split.txt, data/), e.g. apt1/kitchen -> OUT."""

    _report(prepare_12scenes(raw_scene, out, height=height, name=name, pgt_files=pose_files, gt_source=gt_source),
            as_json)


@prepare.command()
@click.argument("model", type=_existing_dir)
@click.argument("images", type=_existing_dir)
@click.argument("out", type=click.Path(path_type=Path))
@click.option("--test-list", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="File of query image names (one a line); the other images map.")
@click.option("--train-list", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="File of mapping image names (with --test-list; images in neither are left out).")
@click.option("--test-every", type=int, help="Every N-th image (sorted by name, from the first) is a query.")
@click.option("--height", type=click.IntRange(min=8), default=None,
              help="Output image height in pixels (default: keep the size).")
@click.option("--metric", is_flag=True, help="The model is in metres (SfM models usually are not).")
@click.option("--name", help="Scene name (default: OUT's folder name).")
@_quiet
@_json
def colmap(model: Path, images: Path, out: Path, test_list: Path | None, train_list: Path | None,
           test_every: int | None, height: int | None, metric: bool, name: str | None, as_json: bool) -> None:
    """COLMAP model MODEL (text or binary) with its IMAGES folder -> OUT (distorted cameras undistorted)."""

    if test_list is None and test_every is None:
        raise ScrbenchError("prepare colmap needs a split rule: --test-list FILE or --test-every N")
    split = ColmapSplit(test_list=test_list, train_list=train_list, test_every=test_every)
    _report(prepare_colmap(model, images, out, split, height=height, name=name, metric=metric),
            as_json)
