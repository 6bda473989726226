"""The measurement tools that docs/measurements.md cites, on a tiny scene: what they compare is what
their documentation says they compare."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from helpers.profiles import TINY

from scrbench.benchmark.perf import mask_coverage, solver_accuracy
from scrbench.methods import registry
from scrbench.methods.egfs import create_egfs

PROFILE = TINY.replace(buffer_size=320, samples_per_image=16, batch_size=80)


def test_solver_accuracy_localizes_one_head_per_seed_with_every_solver(tiny_scene, monkeypatch):
    torch.set_num_threads(2)
    maps = []
    original = registry.create_method

    def counting(name, profile, *args, **kw):
        method = original(name, profile, *args, **kw)
        mapped = method.map
        method.map = lambda *a, **k: maps.append(profile.pose_solver) or mapped(*a, **k)
        return method

    monkeypatch.setattr(solver_accuracy, "create_method", counting)
    result = solver_accuracy.measure(tiny_scene, PROFILE, seeds=[0, 1], solvers=("opencv", "dsac"))
    assert maps == ["opencv", "opencv"]  # one head per seed, localized by both solvers
    assert result["queries"] == len(tiny_scene.queries) and set(result["solvers"]) == {"opencv", "dsac"}
    for figures in result["solvers"].values():
        assert [s["seed"] for s in figures["per_seed"]] == [0, 1]
        assert figures["pooled_median_t_cm"] >= 0 and all(0 <= s["localized_pct"] <= 100 for s in figures["per_seed"])
    json.dumps(result)


def test_mask_coverage_grows_the_first_round_of_map_for_every_tau(tiny_scene, tmp_path):
    """The round-1 head the tool trains is the one ``map`` trains, so at the method's own tau its
    coverage is the run's recorded one; with the segments expander more prompts never keep less."""
    torch.set_num_threads(2)
    profile = PROFILE.replace(mask_expander="segments")
    result = mask_coverage.measure([tiny_scene], profile, taus=(0.05, 0.1, 0.5), seed=2)
    rows = result["scenes"][tiny_scene.name]
    assert list(rows) == ["0.05", "0.1", "0.5"]
    expanded = [rows[t]["expanded"]["mean"] for t in rows]
    assert expanded == sorted(expanded) and expanded[-1] > expanded[0]
    assert all(rows[t]["refined"]["mean"] <= rows[t]["expanded"]["mean"] for t in rows)
    model = create_egfs(profile).map(tiny_scene, tmp_path / "map", seed=2, progress=False)
    recorded = model.meta["mask_coverage"][0]
    assert recorded["expanded"]["mean"] == pytest.approx(rows["0.1"]["expanded"]["mean"])
    assert recorded["refined"]["mean"] == pytest.approx(rows["0.1"]["refined"]["mean"])
    assert np.isfinite(rows["0.1"]["prompts_per_image"])


def test_png_check_times_each_step_of_one_image():
    from scrbench.benchmark.perf import png_check

    result = png_check.measure(number=1, shape=(48, 64))
    assert set(result) == {"chunks_ms", "inflate_ms", "decode_ms", "inflate_vs_decode"}
    assert all(v > 0 for v in result.values())
    assert result["inflate_vs_decode"] == pytest.approx(result["inflate_ms"] / result["decode_ms"])
