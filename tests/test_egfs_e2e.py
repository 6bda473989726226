"""End to end: EGFS (``cpu`` profile, three rounds so a mask follows round 2) on the synthetic
indoor scene (moving objects, texture-less walls, a lighting change for the queries).

The outdoor scene is not used here because at the ``cpu`` profile neither ACE nor EGFS localizes it
(medians of metres: about 300 training iterations are far too few for the street's depth range);
the indoor room is localized to decimetres by both.

- the masks made after round 2 exclude most dynamic pixels, measured against the rendered labels
  (pooled over every mapping image), and keep a larger share of the textured pixels;
- EGFS localizes the queries far better than its own untrained head (measured here).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers.methods import estimate_errors as errors

from scrbench.benchmark.scoring.metrics import upper_median
from scrbench.datasets import synthetic
from scrbench.methods.base import Model
from scrbench.methods.egfs import create_egfs
from scrbench.methods.egfs.confidence import save_confidence_head
from scrbench.methods.egfs.method import load_round_record
from scrbench.methods.egfs.pictures import plot_mask_rounds

pytestmark = pytest.mark.slow


def test_egfs_masks_exclude_dynamic_pixels_and_localize(tmp_path):
    from scrbench.datasets.loader import load_scene

    torch.set_num_threads(2)
    root = synthetic.generate_scene("indoor", tmp_path / "indoor", seed=0,
                                    config=synthetic.SyntheticConfig(), progress=False)
    scene = load_scene(root)
    method = create_egfs("cpu", epochs=10, round_epochs=4)  # rounds of 4, 4, 2: masks after 1 and 2
    untrained = save_confidence_head(method.new_head(scene.mapping), tmp_path / "untrained" / "head.pt")
    t0, _ = errors(method.localize(Model([untrained]), scene.queries), scene.queries)
    model = method.map(scene, tmp_path / "egfs", progress=False)
    rounds = model.meta["rounds"]
    assert [r["masks_used"] for r in rounds] == [False, True, True]
    keep = rounds[1]["mask"]["label_keep"]["refined"]       # the masks made after round 2
    print("after round 2, kept per label:", keep)
    assert keep["dynamic"] < 0.5
    assert keep["dynamic"] < keep["textured"]
    plot_mask_rounds(load_round_record(model.meta["picture_record"]), tmp_path / "masks.png")

    t, r = errors(method.localize(model, scene.queries), scene.queries)
    print(f"median {upper_median(t):.3f} m / {upper_median(r):.2f} deg (untrained {upper_median(t0):.2f} m)")
    # Measured (cpu profile at 368 px, 10 epochs, seeds 0-2, fill batches of 4 and of 1): 0.30 to
    # 0.50 m and 3.4 to 9.8 deg, against 1.20 m untrained (an untrained head predicts near the scene
    # mean, already close in a 6 x 5 m room). Seed 0 is the worst of the six: 0.50 m / 9.75 deg.
    # Bounds ~1.5x that worst run (one run, at 0.24 m, had set tighter ones that seed 0 now misses).
    assert np.isfinite(t).mean() >= 0.8
    assert upper_median(t) < 0.6 * upper_median(t0)
    assert upper_median(t) < 0.75
    assert upper_median(r) < 15.0
