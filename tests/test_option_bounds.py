"""Exit statuses and bounds (issue 33 item 5): `score` exits with min(failures, 125) as `run` does,
and every option that could pass a regression, allocate without bound or overflow SQLite is refused
where it is parsed, with one line."""

from __future__ import annotations

import pytest
from helpers.store import make_results, make_run

from scrbench.benchmark.cli import main
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.metrics import summarize


@pytest.fixture
def store(tmp_path):
    path = tmp_path / "s.sqlite"
    with ResultStore(path) as db:
        for method in ("ace", "egfs"):
            res = make_results(n=8)
            db.record(make_run(method=method), res, summarize(*res.errors(), res.seconds))
    return path


def _one_error(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("n_files", [3, 256])
def test_score_exits_with_the_failures_capped_at_125(n_files, tiny_scene, tmp_path, capsys):
    folder = tmp_path / "poses"
    folder.mkdir()
    for i in range(n_files):  # each file without a single pose: a failure of that file
        (folder / f"{tiny_scene.name}_m{i:03d}.txt").write_text("")
    status = main(["score", "--scene", str(tiny_scene.root), "--poses", str(folder),
                   "--method-from", "{scene}_{method}.txt", "--no-store"])
    capsys.readouterr()
    assert status == min(n_files, 125)  # 256 failures never read as success (256 % 256 == 0)


@pytest.mark.parametrize("argv, needle", [
    (["compare", "{s}", "{s}", "--tol-median", "inf"], "not a finite number"),
    (["compare", "{s}", "{s}", "--tol-median", "nan"], "not a finite number"),
    (["compare", "{s}", "{s}", "--tol-t-cm", "-1"], "--tol-t-cm"),
    (["compare", "{s}", "{s}", "--tol-recall-pct", "inf"], "not a finite number"),
    (["compare", "{s}", "{s}", "--tol-time-ratio", "nan"], "not a finite number"),
    (["compare", "{s}", "{s}", "--tol-size-ratio", "0.5"], "--tol-size-ratio"),
    (["compare", "{s}", "{s}", "--resamples", "100000000"], "--resamples"),
    (["claims", "--store", "{s}", "--resamples", "10000000000"], "--resamples"),
    (["compare", "{s}", "{s}", "--bootstrap-seed", "-1"], "--bootstrap-seed"),
    (["claims", "--store", "{s}", "--bootstrap-seed", str(2**64)], "--bootstrap-seed"),
    (["compare", "--store", "{s}", "1", str(2**64)], "out of range"),
    (["export", "{o}/q.csv", "--store", "{s}", "--run", str(2**64)], "--run"),
    (["export", "{o}/q.csv", "--store", "{s}", "--run", "0"], "--run"),
    (["report", str(2**64), "--store", "{s}", "--out", "{o}"], "out of range"),
    (["download", "cambridge", "--deadline", "nan"], "not a finite number"),
    (["download", "cambridge", "--deadline", "inf"], "not a finite number"),
])
def test_an_option_out_of_its_bounds_is_one_line(argv, needle, store, tmp_path, capsys):
    status = main([a.format(s=store, o=tmp_path) for a in argv])
    line = _one_error(capsys)
    assert status == 2 and needle in line, line


def test_report_workers_beyond_the_cpus_are_one_line(store, tmp_path, capsys, monkeypatch):
    from scrbench.benchmark.execution.cpus import usable_cpus

    monkeypatch.setenv("SCRBENCH_REPORT_WORKERS", str(usable_cpus() + 59))
    assert main(["report", "--html", "--store", str(store), "--out", str(tmp_path)]) == 2
    assert f"must be 1..{usable_cpus()}" in _one_error(capsys)


def test_options_within_their_bounds_still_work(store, tmp_path, capsys):
    assert main(["compare", str(store), str(store), "--tol-median", "0", "--bootstrap-seed", str(2**63 - 1)]) == 0
    assert main(["export", str(tmp_path / "q.csv"), "--store", str(store), "--run", "1"]) == 0
    capsys.readouterr()
