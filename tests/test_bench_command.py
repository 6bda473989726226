"""``scrbench bench``: the command runs the registered steps, prints one JSON object (or a table) with
the figures and the targets they are checked against, and stores them as a done run that
``scrbench compare`` reads. The fast tests use the ``smoke`` size (timings meaningless); running
every step, and the ``--quick`` size, is slow."""

from __future__ import annotations

import json
import math

import pytest
from click.testing import CliRunner

from scrbench.benchmark.cli import cli
from scrbench.benchmark.perf import BENCH_STEPS, active_targets
from scrbench.benchmark.results.store import ResultStore
from scrbench.defaults import DEFAULT_STORE, STORE_ENV

REQUIRED = ("trainer_vs_bare_ratio", "fill_vs_backbone_ratio", "score_1m_s", "pose_solver_queries_per_s", "device")


def _bench(tmp_path, *args: str) -> dict:
    result = CliRunner().invoke(cli, ["bench", "--json", "--store", str(tmp_path / "s.db"), *args])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_smoke_subset_json_and_store(tmp_path):
    # the cheap steps only: the full smoke run takes ~40 s on a loaded 2-core machine (see the slow test)
    out = _bench(tmp_path, "--size", "smoke", "--only", "pose", "--only", "scoring", "--only", "memory")
    assert out["device"] == "cpu" or out["device"].startswith("cuda")
    assert out["pose_solver_queries_per_s"] > 0
    assert out["pose_opencv_50pct_median_cm"] < 1.0 and out["pose_pycolmap_50pct_median_cm"] < 1.0
    assert out["buffer_bytes_per_feature_ace"] == 2 * 512 + 8 + 8
    assert 0 < out["paper_buffer_of_24gb_fraction"] < 1
    assert "score_1m_s" not in out  # the smoke size scores 10,000 estimates, not a million
    assert out["notes"]["rss"] == "not measured (smoke size)" and "pose_vs_ace_cpp" in out["notes"]
    checked = {t["figure"]: t for t in out["targets"]}
    assert list(checked) == [t.figure for t in active_targets()]
    assert checked["score_1m_s"]["met"] is None and checked["score_1m_s"]["value"] is None  # not measured
    assert all(t["measures"] for t in out["targets"])
    with ResultStore(tmp_path / "s.db") as store:
        runs = store.runs(suite="bench")
    assert len(runs) == 1 and runs.iloc[0]["status"] == "done" and runs.iloc[0]["method"] == "bench"
    assert runs.iloc[0]["pose_solver_queries_per_s"] == pytest.approx(out["pose_solver_queries_per_s"])
    # a second measurement replaces the first (same mode and code version)
    _bench(tmp_path, "--size", "smoke", "--only", "scoring")
    with ResultStore(tmp_path / "s.db") as store:
        assert len(store.runs(suite="bench")) == 1


def test_unknown_step_is_one_line_error(tmp_path, capsys):
    from scrbench.benchmark.cli import main

    assert main(["bench", "--size", "smoke", "--only", "nope", "--no-store"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: unknown bench step 'nope'; known: {', '.join(BENCH_STEPS.names())}"


def test_help_names_the_real_store_and_the_registered_steps():
    result = CliRunner().invoke(cli, ["bench", "--help"])
    assert result.exit_code == 0
    text = " ".join(result.output.split())  # click wraps the help
    assert f"${STORE_ENV} or {DEFAULT_STORE.as_posix()}" in text and "scrbench.db" not in text
    assert ", ".join(BENCH_STEPS.names()) in text


def test_table_output_lists_the_targets(tmp_path):
    result = CliRunner().invoke(cli, ["bench", "--size", "smoke", "--only", "scoring", "--no-store"])
    assert result.exit_code == 0, result.output
    assert "targets:\n" in result.stdout and "issue" not in result.stdout.lower()
    for target in active_targets():
        assert f"  {target.figure} " in result.stdout and target.measures in result.stdout
    assert "score_estimates_per_s" in result.stdout and "stored as run" not in result.stdout


def test_compare_judges_bench_figures(tmp_path):
    """A bench store against itself with one ratio halved: compare reports that figure regressed."""
    import sqlite3

    from scrbench.benchmark.cli import main

    _bench(tmp_path, "--size", "smoke", "--only", "pose")
    base, new = tmp_path / "s.db", tmp_path / "new.db"
    new.write_bytes(base.read_bytes())
    with sqlite3.connect(new) as db:
        db.execute("UPDATE summaries SET value = value / 3 WHERE key = 'pose_solver_queries_per_s'")
    assert main(["compare", str(base), str(base)]) == 0
    assert main(["compare", str(base), str(new)]) == 1


@pytest.mark.slow
@pytest.mark.parametrize("size", ["smoke", "quick"])
def test_every_step(tmp_path, size):
    # one torch thread: at most 2x slower on an idle 2-core machine, many times faster on a loaded one
    out = _bench(tmp_path, "--size", size, "--threads", "1")
    assert out["threads"] == 1
    for key in REQUIRED:
        assert key in out or (size == "smoke" and key == "score_1m_s")
    for key in ("trainer_flops_per_s", "trainer_peak_fraction", "backbone_flops_per_s", "backbone_peak_fraction",
                "mask_image_s", "tables_export_s"):
        assert math.isfinite(out[key]) and out[key] > 0, key
    if size == "quick":
        assert out["mapping_peak_rss_mib"] > 100
