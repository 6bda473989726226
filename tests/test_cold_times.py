"""Cold mapping times: a job that measures its mapping time cold runs without the suite's cache, and a
stored run the cache shortened does not answer it (it runs again, cold)."""

from __future__ import annotations

import dataclasses

from helpers.store import make_results, make_run

from scrbench.benchmark.execution.runner import Job, _cache_lookup, job_cache
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.bootstrap import summarize_with_ci
from scrbench.methods.profiles import get_profile


def _record(store, run_id_hint: str, hits: int | None, replace: bool = False) -> int:
    res = make_results(n=5, seed=1)
    extra = {} if hits is None else {"cache": {"hits": hits, "misses": 3}}
    run = make_run(method="egfs", scene="s", config_hash="h", scene_fingerprint="fp", extra=extra,
                   host=run_id_hint)
    return store.record(run, res, summarize_with_ci(*res.errors(), res.seconds, n_resamples=1000), replace=replace)


def test_paper_measures_mapping_times_cold_and_the_cpu_profiles_share_the_cache():
    assert get_profile("paper").cold_mapping_times is True
    assert get_profile("cpu").cold_mapping_times is False and get_profile("quick").cold_mapping_times is False


def test_a_cold_job_skips_the_cache_and_reruns_a_run_the_cache_shortened(tmp_path):
    job = Job(suite="demo", method="egfs", scene_spec="s", scene_path="/data/s", scene_name="s", seed=0,
              profile="quick", store=str(tmp_path / "s.sqlite"), workdir=str(tmp_path))
    cold = dataclasses.replace(job, cold=True)
    assert job_cache(job) is not None and job_cache(cold) is None
    with ResultStore(tmp_path / "s.sqlite") as store:
        shortened = _record(store, "first", hits=12)
        assert _cache_lookup(store, job, "h", "fp") == (shortened, None)
        found, note = _cache_lookup(store, cold, "h", "fp")
        assert found is None and f"cached run {shortened}" in note and "ran cold" in note
        # what the cold rerun stores (no cache counts), in the place of the shortened run (as the runner does)
        measured_cold = _record(store, "second", hits=None, replace=cold.cold)
        assert measured_cold != shortened
        assert _cache_lookup(store, cold, "h", "fp") == (measured_cold, None)
        assert _cache_lookup(store, job, "h", "fp") == (measured_cold, None)
