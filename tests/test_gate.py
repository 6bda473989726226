"""The regression gate end to end (``scrbench baseline update`` / ``check``): it maps heads, so it is
cheap where it can be (the tests' tiny profile on a tiny generated room) and slow where it must be
(the ``ci`` suite against its committed baseline, results/baselines/ci.json).

What the gate must do: pass a rerun of unchanged code (exactly the baseline's numbers on the machine
that wrote it), pass another set of random draws of unchanged code, fail a deliberate degradation
(``SCRBENCH_FAULT=degrade:...``, src/scrbench/faults.py).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from helpers.profiles import tiny_overrides_toml

from scrbench.benchmark.cli import main
from scrbench.defaults import FAULT_ENV, KITTI_ENV

REPO = Path(__file__).resolve().parents[1]
TINY_ROOM = "synthetic:indoor:0:width=64,height=48,n_mapping=8,n_query=16"


def _tiny_suite(tmp_path: Path, seeds: int = 2) -> Path:
    path = tmp_path / "tinygate.toml"
    path.write_text(f'name = "tinygate"\nmethods = ["ace"]\nscenes = ["{TINY_ROOM}", "kitti:seq1"]\n'
                    f'profile = "cpu"\nseeds = {seeds}\n{tiny_overrides_toml()}')
    return path


def test_tiny_gate_passes_a_rerun_and_other_draws_and_fails_a_degradation(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv(FAULT_ENV, raising=False)
    monkeypatch.setenv(KITTI_ENV, str(tmp_path / "no-kitti-here"))
    # 5 seeds: seeds pair with the baseline's, and the interval of a paired difference carries the seed
    # spread with its t factor; on 2 or 3 seeds a threefold error is inconclusive (measured: [-83, +292] cm)
    suite = _tiny_suite(tmp_path, seeds=5)
    baseline = tmp_path / "baselines" / "tinygate.json"
    common = ["--suite", str(suite), "--file", str(baseline), "--jobs", "1"]

    # a scene the suite names is absent: no baseline without saying so
    assert main(["baseline", "update", "--reason", "first", *common]) == 2
    assert "kitti:seq1" in capsys.readouterr().err
    assert main(["baseline", "update", "--reason", "first", "--allow-absent", *common]) == 0
    captured = capsys.readouterr()
    assert "scene kitti:seq1 is not present here" in captured.err and "reason: first" in captured.out
    doc = json.loads(baseline.read_text())
    assert doc["absent_scenes"] == ["kitti:seq1"] and len(doc["runs"]) == 5
    assert all(r["harness"]["version"] for r in doc["runs"])

    # the same code rerun on this machine: the baseline's numbers exactly
    assert main(["baseline", "check", "--json", *common]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    judged = [r for r in result["rows"] if r["verdict"] != "info"]
    assert judged and all(r["delta"] == 0 for r in judged), [r for r in judged if r["delta"] != 0]
    # seeds paired with the baseline's: every accuracy row identical, zero width; the gate passes
    accuracy = [r for r in judged if r["figure"].startswith(("median_", "recall_", "localized"))]
    assert accuracy and {r["verdict"] for r in accuracy} == {"identical"} and result["status"] == "pass"
    assert "gate passed" in captured.err

    # another set of random draws of the same code: not a failure; what the data cannot settle is
    # said in the headline (not "passed"), and fails the gate only with --fail-inconclusive
    assert main(["baseline", "check", "--seed-offset", "50", *common]) == 0
    err = capsys.readouterr().err
    assert "gate FAILED" not in err and ("gate passed" in err or "gate inconclusive: " in err)
    if "gate inconclusive: " in err:
        assert main(["baseline", "check", "--seed-offset", "50", "--fail-inconclusive", *common]) == 1
        assert "gate FAILED (--fail-inconclusive), inconclusive: " in capsys.readouterr().err

    # every error three times larger
    monkeypatch.setenv(FAULT_ENV, "degrade:error=3")
    assert main(["baseline", "check", *common]) == 1
    out, err = capsys.readouterr()
    assert "gate FAILED" in err and "**regressed**" in out
    assert "| ace | synthetic_indoor_n8x16_64x48px | median_t_cm |" in out


# -- the ci suite against its committed baseline ------------------------------------------------------------


CI_BASELINE = REPO / "results" / "baselines" / "ci.json"


def _ci(monkeypatch, tmp_path, *args: str) -> int:
    """``tox -e regress``'s check (the real sequence where tox looks for it, unless SCRBENCH_KITTI says)."""
    monkeypatch.chdir(REPO)
    if not (Path(os.environ.get(KITTI_ENV, "")) / "train").is_dir():
        monkeypatch.setenv(KITTI_ENV, str(REPO.parent / "shared" / "data" / "kitti_seq1"))
    return main(["baseline", "check", "--suite", "ci", "--keep", str(tmp_path / "gate"), *args])


@pytest.mark.slow
def test_ci_gate_passes_other_random_draws_of_unchanged_code(monkeypatch, tmp_path, capsys):
    """Seeds 5-7 against the baseline's 0-2. Not every other set passes: measured on eight seeds,
    about 1 in 11 sets of unchanged draws fails the gate on one figure (seeds 3-5 do, on EGFS's
    50 cm / 5 deg recall of the room; docs/compare.md, "The regression gate")."""
    assert CI_BASELINE.is_file()
    monkeypatch.delenv(FAULT_ENV, raising=False)
    status = _ci(monkeypatch, tmp_path, "--seed-offset", "5")
    out, err = capsys.readouterr()
    assert status == 0, out
    assert "gate passed" in err


@pytest.mark.slow
def test_ci_gate_fails_when_training_is_cut_in_half(monkeypatch, tmp_path, capsys):
    """Half the epochs: EGFS's KITTI median translation error 3.7x the baseline's (measured)."""
    assert CI_BASELINE.is_file()
    monkeypatch.setenv(FAULT_ENV, "degrade:iterations=0.5")
    status = _ci(monkeypatch, tmp_path)
    out, err = capsys.readouterr()
    assert status == 1, out
    assert "gate FAILED" in err and "**regressed**" in out
