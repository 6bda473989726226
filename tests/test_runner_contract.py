"""The typed contract between runner, executors and store: a job sends back a ``JobResult`` (what a
pool worker pickles through its pipe), its row is ``to_row``, and every run record is made by one
factory with one host function (``store.new_run_record``)."""

from __future__ import annotations

import math
import pickle

from helpers.toy import registered_toys

from scrbench.benchmark.execution.runner import JobResult, not_run_row, plan_jobs, run_job, stops_suite
from scrbench.benchmark.results.harness import EXTRA_KEY
from scrbench.benchmark.results.store import ResultStore, new_run_record, this_host
from scrbench.benchmark.suites import Suite
from scrbench.datasets import synthetic
from scrbench.version import __version__

ROW_KEYS = {"suite", "method", "scene", "seed", "status", "median_t_cm", "median_r_deg", "recall_5cm_5deg_pct",
            "localized_pct", "run_id", "mapping_s", "size_mib", "error", "scene_fingerprint", "cache_hits",
            "cache_misses", "core_seconds"}


def test_a_job_sends_back_a_typed_result_and_records_host_version_and_harness(tmp_path):
    scene = synthetic.generate_scene("outdoor", tmp_path / "scene", seed=1,
                                     config=synthetic.SyntheticConfig(width=64, height=48, n_mapping=6, n_query=3))
    with registered_toys("toy-contract"):
        suite = Suite(name="contract", methods=("toy-contract",), scenes=(str(scene),), seeds=(0,))
        (job,) = plan_jobs(suite, tmp_path / "db.sqlite", tmp_path / "out", device="cpu")
        result = run_job(job)
        again = run_job(job)
    assert isinstance(result, JobResult) and result.status == "done" and result.error is None
    assert (result.suite, result.method, result.seed) == ("contract", "toy-contract", 0)
    assert pickle.loads(pickle.dumps(result)) == result  # what crosses a pool worker's pipe
    assert set(result.to_row()) == ROW_KEYS  # no note, no store failure: those keys only when they say something
    assert again.status == "cached" and again.run_id == result.run_id
    run = ResultStore(tmp_path / "db.sqlite").runs().iloc[0]
    assert run["host"] == this_host() and run["code_version"] == __version__
    assert EXTRA_KEY in run["extra"] and "model_meta" in run["extra"]


def test_a_row_has_no_infinity_and_names_a_store_failure():
    failed = JobResult("s", "m", "sc", 0, "failed", median_t_cm=math.inf, error="store: read-only",
                       store_failed=True, store_cause="read-only")
    row = failed.to_row()
    assert row["median_t_cm"] is None and row["store_failed"] is True and row["store_cause"] == "read-only"
    assert stops_suite(failed) and stops_suite(row)
    assert not stops_suite(JobResult("s", "m", "sc", 0, "done"))


def test_a_job_not_started_is_skipped_with_its_reason(tmp_path):
    with registered_toys("toy-contract"):
        scene = synthetic.generate_scene("outdoor", tmp_path / "scene", seed=1,
                                         config=synthetic.SyntheticConfig(width=64, height=48, n_mapping=4,
                                                                          n_query=2))
        (job,) = plan_jobs(Suite(name="contract", methods=("toy-contract",), scenes=(str(scene),), seeds=(0,)),
                           tmp_path / "db.sqlite", tmp_path / "out")
    skipped = not_run_row(job, "the suite stopped")
    assert (skipped.status, skipped.error, skipped.run_id) == ("skipped", "the suite stopped", None)


def test_every_record_is_made_alike():
    record = new_run_record(suite="s", method="m", family="f", config={}, config_hash="h", scene="sc", dataset="d",
                            seed=0, profile="p", device="cpu", backbone=None, started_at=0.0, finished_at=1.0,
                            status="done", extra={"mine": 1})
    assert record.host == this_host() and record.code_version == __version__
    assert record.extra["mine"] == 1 and EXTRA_KEY in record.extra
