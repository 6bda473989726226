"""The regime and budget of real runs: measured by the SCR methods, stored by the runner in
``runs.extra``, listed by ``scrbench runs``; plugins that cannot report, hooks that fail and runs
that fail before they are scored are never in regime."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from helpers.methods import planar_scene
from helpers.profiles import TINY, tiny_overrides_toml
from helpers.toy import NearestConfig, NearestPose, registered_toys

from scrbench.benchmark.cli import main
from scrbench.benchmark.execution.runner import plan_jobs, run_job
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.suites import Suite
from scrbench.datasets import synthetic
from scrbench.methods import registry
from scrbench.methods.ace import create_ace
from scrbench.methods.common.trainer import HeadTrainer
from scrbench.methods.egfs import create_egfs
from scrbench.methods.regime import INCOMPLETE, RegimeFigures


@pytest.fixture(scope="module")
def wall(tmp_path_factory):
    return planar_scene(tmp_path_factory.mktemp("wall"), n_mapping=8, n_queries=2)


def test_ace_measures_its_regime_and_budget(wall, tmp_path):
    method = create_ace(TINY)
    model = method.map(wall, tmp_path / "m", progress=False)
    probes = model.meta["clamp_probes"]
    # 2 epochs of 4 steps: the mid probe after step 4, the end one after step 8
    assert probes["mid"]["iteration"] == 4 and probes["end"]["iteration"] == 8
    figures = method.mapping_regime(model, wall)
    assert isinstance(figures, RegimeFigures)
    assert figures.clamp_share_mid == probes["mid"]["share"] and 0 <= figures.clamp_share_mid <= 1
    assert figures.mapping_images == 8 and figures.mapping_cells > 0
    assert figures.inlier_threshold_px == pytest.approx(10 * TINY.image_height / 480)
    assert figures.mapping_median_cells == pytest.approx(figures.mapping_median_px / 8)
    assert figures == method.mapping_regime(model, wall)  # deterministic
    budget = method.training_budget(model)
    assert (budget.schedule, budget.epochs, budget.steps_per_head, budget.heads) == ("ace", 2, 8, 1)
    assert budget.presentations_per_frame == pytest.approx(8 * 500 / 8)
    assert budget.views_per_frame == pytest.approx(model.meta["buffer"]["views"] / 8)


def test_the_clamp_probes_leave_training_as_it_was(wall, tmp_path, monkeypatch):
    probed = create_ace(TINY).map(wall, tmp_path / "a", progress=False)
    monkeypatch.setattr(HeadTrainer, "probe_clamp", lambda self, buffer: {})
    plain = create_ace(TINY).map(wall, tmp_path / "b", progress=False)
    a, b = torch.load(probed.files[0], weights_only=False), torch.load(plain.files[0], weights_only=False)
    state_a, state_b = a.get("state_dict", a), b.get("state_dict", b)
    assert state_a.keys() == state_b.keys()
    assert all(torch.equal(state_a[k], state_b[k]) for k in state_a if isinstance(state_a[k], torch.Tensor))


def test_egfs_and_its_dual_report_regime_and_budget(tiny_scene, tmp_path):
    method = create_egfs(TINY)
    model = method.map(tiny_scene, tmp_path / "egfs", progress=False)
    budget = method.training_budget(model)
    assert (budget.schedule, budget.epochs, budget.heads) == ("egfs", 2, 1)
    assert budget.views_per_frame == pytest.approx(sum(r["buffer_views"] for r in model.meta["rounds"]) / 8)
    assert method.mapping_regime(model, tiny_scene).clamp_share_mid is not None
    dual = create_egfs(TINY, n_heads=2)
    dual_model = dual.map(tiny_scene, tmp_path / "dual")
    figures = dual.mapping_regime(dual_model, tiny_scene)
    assert figures.heads == 2 and figures.mapping_images == 8  # each head: its own cluster's frames
    assert dual.training_budget(dual_model).heads == 2


def _scene(tmp_path):
    return synthetic.generate_scene("outdoor", tmp_path / "scene", seed=1,
                                    config=synthetic.SyntheticConfig(width=64, height=48, n_mapping=6, n_query=3))


def _run(tmp_path, name, factory):
    scene = _scene(tmp_path)
    registry.available_methods()
    registry.register_method(name, factory, origin="test:regime")
    try:
        (job,) = plan_jobs(Suite(name="regime", methods=(name,), scenes=(str(scene),), seeds=(0,)),
                           tmp_path / "db.sqlite", tmp_path / "out", device="cpu")
        result = run_job(job)
    finally:
        registry.reset_for_tests()
    run = ResultStore(tmp_path / "db.sqlite").runs().iloc[0]
    return result, run["extra"]


def test_a_plugin_that_cannot_report_is_unknown_never_a_pass(tmp_path):
    with registered_toys("toy-regime"):
        scene = _scene(tmp_path)
        (job,) = plan_jobs(Suite(name="regime", methods=("toy-regime",), scenes=(str(scene),), seeds=(0,)),
                           tmp_path / "db.sqlite", tmp_path / "out", device="cpu")
        assert run_job(job).status == "done"
    extra = ResultStore(tmp_path / "db.sqlite").runs().iloc[0]["extra"]
    assert extra["regime"]["ok"] is None and "reports no regime figures" in extra["regime"]["note"]
    assert extra["regime"]["query"]["median_inliers"] == 50.0
    assert "budget" not in extra


class _Raising(NearestPose):
    def mapping_regime(self, model, scene):
        raise RuntimeError("probe broke")


class _Lying(NearestPose):
    def mapping_regime(self, model, scene):
        return {"ok": True}


class _FailsLocalize(NearestPose):
    def mapping_regime(self, model, scene):
        return RegimeFigures(clamp_share_mid=0.9, mapping_median_px=1.0, mapping_median_cells=0.125,
                             mapping_inlier_share=0.9)

    def localize(self, model, frames):
        raise RuntimeError("no poses today")


def test_a_failing_hook_is_noted_and_unknown(tmp_path):
    result, extra = _run(tmp_path, "raising", lambda profile, device=None: _Raising("raising", NearestConfig()))
    assert result.status == "done"
    assert extra["regime"]["ok"] is None and "probe broke" in extra["regime"]["note"]


def test_a_hook_returning_something_else_is_unknown(tmp_path):
    _, extra = _run(tmp_path, "lying", lambda profile, device=None: _Lying("lying", NearestConfig()))
    assert extra["regime"]["ok"] is None and "not RegimeFigures" in extra["regime"]["note"]


def test_a_run_that_fails_before_it_is_scored_is_not_in_regime(tmp_path):
    result, extra = _run(tmp_path, "fails", lambda profile, device=None: _FailsLocalize("fails", NearestConfig()))
    assert result.status == "failed"
    regime = extra["regime"]
    assert regime["ok"] is False and regime["failed"] == [INCOMPLETE] and "no poses today" in regime["note"]
    assert regime["clamp_share_mid"] == 0.9  # what was measured is kept


def test_a_real_run_stores_its_regime_and_runs_lists_it(tmp_path, capsys):
    scene = _scene(tmp_path)
    suite = tmp_path / "s.toml"
    suite.write_text(f'name = "regime-ace"\nmethods = ["ace"]\nscenes = ["{scene}"]\nprofile = "cpu"\n'
                     + tiny_overrides_toml())
    store = tmp_path / "s.sqlite"
    assert main(["run", "--suite", str(suite), "--store", str(store), "--device", "cpu", "--no-report", "-q"]) == 0
    capsys.readouterr()
    extra = ResultStore(store).runs().iloc[0]["extra"]
    assert extra["regime"]["ok"] in (True, False) and "mapping_inlier_share" in extra["regime"]
    assert extra["budget"]["schedule"] == "ace" and extra["budget"]["epochs"] == 2
    assert main(["runs", "--store", str(store), "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["regime_ok"] is extra["regime"]["ok"] and row["regime"]["failed"] == extra["regime"]["failed"]
    assert row["budget"]["steps_per_head"] == extra["budget"]["steps_per_head"]
    assert main(["runs", "--store", str(store)]) == 0
    listing = capsys.readouterr().out
    header = listing.splitlines()[0].split()
    assert "regime" in header and "budget" in header
    assert ("ok" if extra["regime"]["ok"] else "out (") in listing
    assert f"2ep {extra['budget']['steps_per_head']}x1" in listing
    assert np.isfinite(extra["regime"]["clamp_share_end"])
