"""The paper-profile GPU check in its smoke form: toy sizes on the CPU, through the command line, so the
command cannot rot between the times someone runs it on a card."""

from __future__ import annotations

import json

import numpy as np
from helpers.methods import planar_scene, write_scene
from helpers.profiles import TINY_FIELDS

from scrbench.benchmark.cli import main
from scrbench.benchmark.perf import gpu_check
from scrbench.datasets.loader import load_scene
from scrbench.methods.base import Estimate


def _settings() -> list[str]:
    pairs = [f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in TINY_FIELDS.items()]
    return [a for s in pairs for a in ("--set", s)]


def test_gpu_check_maps_and_localizes_at_toy_sizes(tmp_path, monkeypatch, capsys):
    for name in ("SCRBENCH_SAM_ENCODER", "SCRBENCH_SAM_DECODER", "SCRBENCH_ACE_ENCODER"):
        monkeypatch.delenv(name, raising=False)
    scene = write_scene(planar_scene(tmp_path / "frames", n_mapping=6, n_queries=2, size=(48, 64)),
                        tmp_path / "wall")
    out = tmp_path / "gpu.json"
    status = main(["gpu-check", "--device", "cpu", "--scene", str(scene), "--work", str(tmp_path / "work"),
                   "--record", str(out), "--json", *_settings()])
    captured = capsys.readouterr()
    printed = captured.err  # with --json the lines are messages; stdout is one JSON document
    assert status == 0, printed
    assert json.loads(captured.out) == json.loads(out.read_text())
    assert printed.splitlines()[0].startswith("card: cpu:")
    rows = json.loads(out.read_text())["rows"]
    assert [r["method"] for r in rows] == ["ace", "egfs"]
    for row in rows:
        assert row["mapping_s"] > 0 and row["iterations"] > 0 and row["it_per_s"] > 0
        assert row["precision"] == "fp32" and row["queries"] == 2 and row["localize_ms_per_query"] > 0
        assert row["provenance"]["backbone"] == "xfeat" and "backbone" in row["provenance"]["overridden"]
        assert row["provenance"]["pose_solver"] == "dsac"  # the paper's solver, not overridden
        assert f"{row['method']:<6} mapping" in printed
    assert rows[1]["provenance"]["expander"] == "segments"  # no SAM files here: explicitly segments
    assert "expander segments" in printed  # the printed line names it (it read a key that never existed)
    assert rows[0]["buffer_features"] == TINY_FIELDS["buffer_size"]
    assert json.loads(out.read_text())["profile"] == "paper+custom"


def test_gpu_check_scores_through_scoring(tmp_path):
    """The medians are the scorer's (upper median, failures infinite), not a private formula."""
    scene = load_scene(write_scene(planar_scene(tmp_path / "frames", n_mapping=2, n_queries=3, size=(48, 64)),
                                   tmp_path / "w"))
    moved = [q.cam_to_world.copy() for q in scene.queries]
    moved[0][:3, 3] += [0.10, 0, 0]
    moved[1][:3, 3] += [0.02, 0, 0]
    estimates = [Estimate(q.id, T, 10, 0.01) for q, T in zip(scene.queries, moved, strict=True)]
    summary = gpu_check.score(scene, estimates)
    assert np.isclose(summary["median_t_cm"], 2.0)  # the median of 10, 2 and 0 cm
    estimates[2] = Estimate(scene.queries[2].id, None, 0, 0.01)
    assert np.isclose(gpu_check.score(scene, estimates)["median_t_cm"], 10.0)  # 10, 2, inf: the failure counts
    assert gpu_check.score(scene, estimates)["localized_pct"] < 100


def test_gpu_check_settings_go_through_the_profile(tmp_path, capsys):
    scene = write_scene(planar_scene(tmp_path / "frames", n_mapping=4, n_queries=1, size=(48, 64)), tmp_path / "w")
    assert main(["gpu-check", "--device", "cpu", "--scene", str(scene), "--set", "epochs"]) == 2
    assert "expected FIELD=VALUE" in capsys.readouterr().err
    assert main(["gpu-check", "--device", "cpu", "--scene", str(scene), "--set", "egfs.tau=3"]) == 2
    assert "egfs.tau must be in" in capsys.readouterr().err


def test_gpu_check_predicts_egfs_from_ace_and_skips_past_its_budget(tmp_path, capsys):
    from scrbench.methods.profiles import get_profile

    paper = get_profile("paper")  # EGFS: 20 epochs against ACE's 16, in 4 rounds of one fill each
    ace = {"method": "ace", "mapping_s": 100.0, "train_s": 60.0}
    assert gpu_check.predicted_seconds("egfs", [ace], paper) == 60.0 * 20 / 16 + 40.0 * 4
    assert gpu_check.predicted_seconds("egfs", [], paper) == 0.0
    scene = write_scene(planar_scene(tmp_path / "frames", n_mapping=4, n_queries=1, size=(48, 64)), tmp_path / "w")
    assert main(["gpu-check", "--device", "cpu", "--scene", str(scene), "--budget-s", "0"]) == 0
    assert "ace    skipped" in capsys.readouterr().out
