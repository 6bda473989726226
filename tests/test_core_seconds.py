"""Where a job's time goes (issue 36): ``scrbench.core_seconds`` charges CPU time to the innermost open
phase, the runner records every job's split in ``runs.extra["core_seconds"]`` and its row, and ``scrbench
run`` ends with the suite's split."""

from __future__ import annotations

import json
import time

import pytest
from helpers.profiles import TINY_FIELDS

from scrbench import core_seconds
from scrbench.benchmark.cli import main
from scrbench.benchmark.results.store import ResultStore


def _spin(seconds: float) -> None:
    """Busy the CPU for about ``seconds`` of CPU time."""
    end = time.process_time() + seconds
    while time.process_time() < end:
        pass


def test_a_nested_phase_is_charged_to_the_inner_one_only():
    account = core_seconds.open_account()
    try:
        with core_seconds.phase("fill"):
            _spin(0.05)
            with core_seconds.phase("train"):
                _spin(0.1)
            _spin(0.05)
        _spin(0.05)  # in no phase: other
        split = account.split()
    finally:
        core_seconds.close_account()
    assert list(split) == list(core_seconds.PHASES)
    assert split["fill"] == pytest.approx(0.1, abs=0.03)
    assert split["train"] == pytest.approx(0.1, abs=0.03)
    assert split["masks"] == split["localize"] == 0.0
    assert split["other"] == pytest.approx(0.05, abs=0.03)


def test_phases_outside_an_account_count_nowhere_and_an_unknown_one_is_refused():
    @core_seconds.timed_phase("masks")
    def work() -> int:
        _spin(0.01)
        return 3

    assert work() == 3  # no account open: runs, counts nothing
    account = core_seconds.open_account()
    try:
        assert work() == 3
        assert account.split()["masks"] > 0
    finally:
        core_seconds.close_account()
    with pytest.raises(ValueError, match="unknown phase 'fit'"), core_seconds.phase("fit"):
        pass


def test_split_line_and_suite_split():
    split = core_seconds.suite_split([{"fill": 1.0, "train": 3.0}, {"train": 2.0, "localize": 1.0, "other": 3.0}])
    assert split == {"fill": 1.0, "train": 5.0, "masks": 0.0, "localize": 1.0, "other": 3.0}
    assert core_seconds.split_line(split, 2) == ("core-seconds: 10 over 2 job(s): fill 1 (10 %), train 5 (50 %), "
                                                 "masks 0 (0 %), localize 1 (10 %), other 3 (30 %)")


def test_every_run_records_its_split_and_the_run_ends_with_the_suites(tiny_scene, tmp_path, capsys):
    suite = tmp_path / "suite.toml"
    overrides = "\n".join(f"{k} = {str(v).lower() if isinstance(v, bool) else v}" for k, v in TINY_FIELDS.items())
    suite.write_text(f'name = "split"\nmethods = ["ace", "egfs"]\nscenes = ["{tiny_scene.root}"]\nprofile = "cpu"\n'
                     f"[profile_overrides]\n{overrides}\n")
    store = tmp_path / "db.sqlite"
    args = ["run", "--suite", str(suite), "--store", str(store), "--out", str(tmp_path / "out"), "--jobs", "1",
            "--no-report", "--json"]
    assert main(args) == 0
    out, err = capsys.readouterr()
    rows = {r["method"]: r for r in json.loads(out)}
    with ResultStore(store) as db:
        stored = {r["method"]: r["extra"]["core_seconds"] for _, r in db.runs(suite="split").iterrows()}
    for method in ("ace", "egfs"):
        split = rows[method]["core_seconds"]
        assert split == stored[method] and list(split) == list(core_seconds.PHASES)
        assert split["fill"] > 0 and split["train"] > 0 and split["localize"] > 0 and split["other"] > 0
    assert stored["ace"]["masks"] == 0 and stored["egfs"]["masks"] > 0  # only EGFS makes masks
    line = [ln for ln in err.splitlines() if ln.startswith("core-seconds: ")]
    assert line == [core_seconds.split_line(core_seconds.suite_split(list(stored.values())), 2)]
    # a rerun finds both jobs done: nothing ran, no split, no line
    assert main(args) == 0
    out, err = capsys.readouterr()
    assert all("core_seconds" not in r for r in json.loads(out)) and "core-seconds: " not in err
