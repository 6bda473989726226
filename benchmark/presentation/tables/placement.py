"""Where a measured scene goes in the paper's tables: the one placement rule (docs/tables.md).

- A scene of the paper (stored as ``KingsCollege``, ``scene2a``, ...) fills its own column.
- Any other scene *stands in* for the paper dataset it resembles: an outdoor scene for Cambridge
  Landmarks (cells: median cm / deg), an indoor scene for Indoor6 (cells: 5cm/5deg recall, %).
  Outdoor: datasets ``OUTDOOR_DATASETS`` or a name or dataset saying "outdoor" (the demo's
  ``synthetic_outdoor``, or a name naming such a dataset: ``kitti_seq1``); indoor: ``INDOOR_DATASETS``
  or "indoor" (``synthetic_indoor``). A scene the rule cannot place stands in for both.
- Every table applies the rule the same way: a table shows the scenes standing in for the datasets
  it has (Table 1 the outdoor ones, Table 2 the indoor ones, Tables 3-5 each in its dataset's
  block), in a block of their own per dataset beside the paper's columns, never mixed into them.
- A scene of a dataset published with two pseudo ground truths (7-Scenes, 12-Scenes) is headed by
  its name and the ground truth its runs recorded (``chess (D-SLAM)``, ``chess-sfm (SfM)``), so a
  suite holding the scene under both shows the same estimates once per ground truth.
- An Average is taken only over scenes of one dataset: over the paper's scenes of a paper block
  (and only for a row that has all of them), or over the scenes of one measured dataset block that
  holds two or more.
"""

from __future__ import annotations

from dataclasses import dataclass

from scrbench.benchmark.presentation.tables.reference import PAPER_SCENES, Block, recall_style, style_units

#: Datasets standing in for Cambridge Landmarks (outdoor) and for Indoor6 (indoor).
OUTDOOR_DATASETS = frozenset({"cambridge", "kitti", "wayspots"})
INDOOR_DATASETS = frozenset({"indoor6", "7scenes", "12scenes"})
#: Datasets published with two pseudo ground truths (D-SLAM and SfM, "On the Limits of Pseudo Ground
#: Truth"): a scene's column header says which one its runs were scored against.
TWO_GROUND_TRUTHS = frozenset({"7scenes", "12scenes"})
#: The paper dataset (block key) -> the cell style of its tables.
STAND_IN_STYLE = {"cambridge": "tr", "indoor6": "pct"}
MEASURED_PREFIX = "measured-"


def stand_in(scene: str, dataset: str) -> tuple[str, ...]:
    """The paper dataset(s) (``cambridge``, ``indoor6``) a scene's numbers stand beside."""
    if scene in PAPER_SCENES:
        return (PAPER_SCENES[scene][0],)
    dataset_l, hint = str(dataset).lower(), f"{scene} {dataset}".lower()
    # a scene's name may say its dataset where its scene.json does not (``kitti_seq1``, dataset "ace")
    if dataset_l in OUTDOOR_DATASETS or any(word in hint for word in ("outdoor", *OUTDOOR_DATASETS)):
        return ("cambridge",)
    if dataset_l in INDOOR_DATASETS or any(word in hint for word in ("indoor", *INDOOR_DATASETS)):
        return ("indoor6",)
    return ("cambridge", "indoor6")


@dataclass(frozen=True)
class Placement:
    """Where one stored scene's numbers go in one table: the block's key and the column label."""

    block: str
    column: str
    style: str


def measured_block_key(paper_dataset: str, dataset: str, style: str = "") -> str:
    """``measured-cambridge:synthetic``: the block of a dataset's scenes standing in for a paper dataset;
    ``measured-indoor6@50cm_5deg:synthetic`` for scenes whose runs asked for another recall (a block of
    their own: cells of two thresholds never share a column or a ranking)."""
    threshold = style.partition("@")[2]
    return f"{MEASURED_PREFIX}{paper_dataset}{'@' + threshold if threshold else ''}:{dataset}"


def is_measured_block(key: str) -> bool:
    return key.startswith(MEASURED_PREFIX)


def measured_block(key: str, scenes: tuple[str, ...] = ()) -> Block:
    """The Block of a measured-scenes key, titled by its dataset and cell style."""
    paper_dataset, dataset = key[len(MEASURED_PREFIX):].split(":", 1)
    paper_dataset, _, threshold = paper_dataset.partition("@")
    style = recall_style(threshold) if threshold else STAND_IN_STYLE[paper_dataset]
    return Block(key, f"Measured: {dataset} ({style_units(style)})", style, scenes)


def block_style(key: str, blocks: tuple[Block, ...] = ()) -> str:
    """The cell style of a block key: the paper block's, or the stand-in's for a measured block."""
    for b in blocks:
        if b.key == key:
            return b.style
    if is_measured_block(key):
        return measured_block(key).style
    return STAND_IN_STYLE[key]


def block_title(key: str, blocks: tuple[Block, ...] = ()) -> str:
    for b in blocks:
        if b.key == key:
            return b.title
    return measured_block(key).title


def column_label(scene: str, dataset: str, gt_source: str | None = None) -> str:
    """A measured scene's column header: its name, and for a dataset with two ground truths the one
    its runs were scored against (when they recorded it)."""
    if str(dataset).lower() in TWO_GROUND_TRUTHS and gt_source and gt_source != "unknown":
        return f"{scene} ({gt_source})"
    return scene


def place(scene: str, dataset: str, blocks: tuple[Block, ...], gt_source: str | None = None,
          recall: str | None = None) -> list[Placement]:
    """Every place the rule gives a scene in a table with these paper ``blocks``; ``recall`` (a threshold
    name) is the recall its runs asked an Indoor6 stand-in to show (their suite's ``indoor_recall``)."""
    by_key = {b.key: b for b in blocks}
    if scene in PAPER_SCENES:
        key, column = PAPER_SCENES[scene]
        return [Placement(key, column, by_key[key].style)] if key in by_key else []
    label = column_label(scene, dataset, gt_source)
    styles = {d: recall_style(recall) if d == "indoor6" else STAND_IN_STYLE[d] for d in stand_in(scene, dataset)}
    return [Placement(measured_block_key(d, str(dataset) or "other", style), label, style)
            for d, style in styles.items() if d in by_key]
