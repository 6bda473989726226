"""Where each dataset's archives come from, what scenes they hold, and how a scene is prepared.

Scene names are the folder names under ``<data-root>/<dataset>/`` that the built-in suites use
(``cambridge/KingsCollege``, ``7scenes/chess``, ``12scenes/apt1_kitchen``, ``indoor6/scene1``,
``wayspots/bears``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from scrbench.datasets import sevenscenes, twelvescenes, wayspots
from scrbench.datasets.ace_layout import PrepareReport, is_ace_layout
from scrbench.datasets.cambridge import is_cambridge_raw, prepare_cambridge
from scrbench.datasets.download.archives import GIB, UnpackLimits
from scrbench.datasets.indoor6 import is_indoor6_raw, prepare_indoor6
from scrbench.datasets.sevenscenes import is_7scenes_raw, prepare_7scenes
from scrbench.datasets.twelvescenes import is_12scenes_raw, prepare_12scenes
from scrbench.datasets.wayspots import prepare_wayspots
from scrbench.errors import ScrbenchError


@dataclass(frozen=True)
class Archive:
    """One file to fetch: its name (the key of the checksum manifest) and URL (None: manual only)."""

    filename: str
    url: str | None


@dataclass(frozen=True)
class PrepareOptions:
    height: int = 480
    depth: bool = False
    progress: bool = True


@dataclass(frozen=True)
class DatasetSpec:
    name: str
    title: str
    scenes: tuple[str, ...]
    license_url: str
    archive: Callable[[str], Archive]
    #: Folder names a scene may have inside its unpacked archive, in order of preference.
    folder_names: Callable[[str], tuple[str, ...]]
    is_raw: Callable[[Path], bool]
    prepare: Callable[[Path, Path, str, PrepareOptions], PrepareReport]
    #: Where a user gets the archives by hand, for a dataset without direct download links.
    manual: str | None = None
    #: The release packs each sequence as a zip inside the scene's zip (7-Scenes).
    nested_zips: bool = False
    supports_depth: bool = False
    #: The most one of its archives may unpack (see ``UNPACK_ESTIMATES``); ``--max-unpacked`` raises it.
    unpack_limits: UnpackLimits = field(default_factory=UnpackLimits)
    #: The most bytes one of its archives may download (``download_limit``); ``--max-download`` raises it.
    max_download: int = 32 * GIB


# --------------------------------------------------------------------------------------------- sources

CAMBRIDGE_IDS = {"KingsCollege": 251342, "OldHospital": 251340, "ShopFacade": 251336, "StMarysChurch": 251294,
                 "GreatCourt": 251291}
CAMBRIDGE_URL = "https://www.repository.cam.ac.uk/bitstream/handle/1810/{id}/{scene}.zip"
SEVENSCENES_URL = "http://download.microsoft.com/download/2/8/5/28564B23-0828-408F-8631-23B1EFF1DAC8/{scene}.zip"
#: 12-Scenes ships one zip per building, each holding its rooms (scenes ``<building>_<room>``).
TWELVESCENES_URL = "http://graphics.stanford.edu/projects/reloc/data/{building}.zip"
WAYSPOTS_URL = "https://storage.googleapis.com/niantic-lon-static/research/ace/wayspots.tar.gz"
INDOOR6_PAGE = "https://github.com/microsoft/SceneLandmarkLocalization"
INDOOR6_DRIVE = "https://drive.google.com/drive/folders/1nTAiDbQzhT3WI6Cvj0MdRv2MTcB0t3hw"


#: Unpacked size of each dataset's largest archive, estimated from its frame counts and file formats
#: (the releases publish no sizes, and these machines cannot fetch them), and the cap derived from it:
#: about three times the estimate, so a real archive never meets it and a bomb stops within a few
#: times the real size. docs/datasets.md lists the same numbers.
UNPACK_ESTIMATES = {
    # GreatCourt: 2292 frames as 1920x1080 PNG (~3.5 MB each) with its nvm model.
    "cambridge": (8.5 * GIB, 32 * GIB),
    # redkitchen: 12 sequences x 1000 frames, a 640x480 colour PNG (~0.5 MB) and depth PNG (~0.2 MB)
    # each; the sequence zips inside are removed as they are unpacked.
    "7scenes": (8.5 * GIB, 32 * GIB),
    # office1 / apt2: four rooms of 1000-3000 frames, a 1296x968 JPEG and a depth PNG (~0.6 MB) each.
    "12scenes": (6 * GIB, 24 * GIB),
    # the largest scene zip: ~6000 1280x720 JPEGs (~0.35 MB) with poses and intrinsics.
    "indoor6": (2.5 * GIB, 16 * GIB),
    # every scene in one tarball: 10 scenes of up to ~2000 phone JPEGs with poses and calibrations.
    "wayspots": (6 * GIB, 24 * GIB),
}


def _limits(dataset: str) -> UnpackLimits:
    return UnpackLimits(max_bytes=int(UNPACK_ESTIMATES[dataset][1]))


def download_limit(dataset: str) -> int:
    """The most bytes one archive of ``dataset`` may download: its unpack cap. The releases' archives
    hold images that barely compress (PNG, JPEG), so an archive is no larger than what it unpacks to,
    plus its headers; the unpack cap, about three times the estimated unpacked size, leaves the same
    room for a wrong estimate. (The releases publish no sizes to take instead.)"""
    return int(UNPACK_ESTIMATES[dataset][1])


def _prepare_cambridge(raw: Path, out: Path, scene: str, opts: PrepareOptions) -> PrepareReport:
    return prepare_cambridge(raw, out, height=opts.height, progress=opts.progress)


def _prepare_7scenes(raw: Path, out: Path, scene: str, opts: PrepareOptions) -> PrepareReport:
    return prepare_7scenes(raw, out, height=opts.height, depth=opts.depth, progress=opts.progress)


def _prepare_12scenes(raw: Path, out: Path, scene: str, opts: PrepareOptions) -> PrepareReport:
    return prepare_12scenes(raw, out, height=opts.height, name=scene, progress=opts.progress)


def _prepare_indoor6(raw: Path, out: Path, scene: str, opts: PrepareOptions) -> PrepareReport:
    return prepare_indoor6(raw, out, height=opts.height, progress=opts.progress)


def _prepare_wayspots(raw: Path, out: Path, scene: str, opts: PrepareOptions) -> PrepareReport:
    return prepare_wayspots(raw, out, height=opts.height, name=scene, progress=opts.progress)


def _building(scene: str) -> tuple[str, str]:
    building, _, room = scene.partition("_")
    return building, room


def _datasets() -> dict[str, DatasetSpec]:
    specs = [
        DatasetSpec(
            name="cambridge", title="Cambridge Landmarks", scenes=tuple(CAMBRIDGE_IDS),
            license_url="https://www.repository.cam.ac.uk/handle/1810/251342",
            archive=lambda s: Archive(f"{s}.zip", CAMBRIDGE_URL.format(id=CAMBRIDGE_IDS[s], scene=s)),
            folder_names=lambda s: (s, f"Cambridge_{s}"), is_raw=is_cambridge_raw, prepare=_prepare_cambridge,
            unpack_limits=_limits("cambridge"), max_download=download_limit("cambridge"),
        ),
        DatasetSpec(
            name="7scenes", title="Microsoft 7-Scenes", scenes=sevenscenes.SCENES,
            license_url="https://www.microsoft.com/en-us/research/project/rgb-d-dataset-7-scenes/",
            archive=lambda s: Archive(f"{s}.zip", SEVENSCENES_URL.format(scene=s)),
            folder_names=lambda s: (s,), is_raw=is_7scenes_raw, prepare=_prepare_7scenes,
            nested_zips=True, supports_depth=True,
            unpack_limits=_limits("7scenes"), max_download=download_limit("7scenes"),
        ),
        DatasetSpec(
            name="12scenes", title="Stanford 12-Scenes", scenes=twelvescenes.SCENES,
            license_url="http://graphics.stanford.edu/projects/reloc/",
            archive=lambda s: Archive(f"{_building(s)[0]}.zip", TWELVESCENES_URL.format(building=_building(s)[0])),
            folder_names=lambda s: (_building(s)[1], s), is_raw=is_12scenes_raw, prepare=_prepare_12scenes,
            unpack_limits=_limits("12scenes"), max_download=download_limit("12scenes"),
        ),
        DatasetSpec(
            name="indoor6", title="Indoor6", scenes=("scene1", "scene2a", "scene3", "scene4a", "scene5", "scene6"),
            license_url=INDOOR6_PAGE,
            archive=lambda s: Archive(f"{s}.zip", None),
            folder_names=lambda s: (s,), is_raw=is_indoor6_raw, prepare=_prepare_indoor6,
            manual=(f"Indoor6 has no direct download link: get the scene zips (scene1.zip, ...) from the Google "
                    f"Drive folder {INDOOR6_DRIVE} (linked from {INDOOR6_PAGE}), then pass them with "
                    "--from DIR or --archive PATH"),
            unpack_limits=_limits("indoor6"), max_download=download_limit("indoor6"),
        ),
        DatasetSpec(
            name="wayspots", title="Niantic Wayspots", scenes=wayspots.SCENES,
            license_url="https://nianticlabs.github.io/ace/wayspots.html",
            archive=lambda s: Archive("wayspots.tar.gz", WAYSPOTS_URL),
            folder_names=lambda s: (f"{wayspots.FOLDER_PREFIX}{s}", s), is_raw=is_ace_layout, prepare=_prepare_wayspots,
            unpack_limits=_limits("wayspots"), max_download=download_limit("wayspots"),
        ),
    ]
    return {spec.name: spec for spec in specs}


DATASET_NAMES = ("cambridge", "7scenes", "12scenes", "indoor6", "wayspots")


def get_dataset(name: str) -> DatasetSpec:
    specs = _datasets()
    key = name.lower().replace("-", "")
    if key not in specs:
        raise ScrbenchError(f"unknown dataset {name!r}; known: {', '.join(DATASET_NAMES)}")
    return specs[key]


def resolve_scenes(spec: DatasetSpec, requested: list[str] | tuple[str, ...] | None) -> list[str]:
    """The scenes asked for (all when none), by their canonical names; unknown names are an error."""
    if not requested:
        return list(spec.scenes)
    by_lower = {s.lower(): s for s in spec.scenes}
    scenes: list[str] = []
    for name in requested:
        canonical = by_lower.get(name.lower())
        if canonical is None:
            raise ScrbenchError(f"unknown {spec.name} scene {name!r}; known: {', '.join(spec.scenes)}")
        if canonical not in scenes:
            scenes.append(canonical)
    return scenes
