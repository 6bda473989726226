"""The report is bounded by what a person looks at and incremental on an unchanged store: a fixed
number of queries (and thumbnails) per run, thumbnails shared by every run of a scene, pages and
figures kept when nothing they show changed, and a line saying which runs got no page."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from helpers.report import plot_data

from scrbench.benchmark.perf.fixtures import synthetic_store
from scrbench.benchmark.presentation.report import site
from scrbench.benchmark.presentation.report.site import SHOWN_PER_GROUP, shown_queries, write_html_report
from scrbench.benchmark.results.store import ResultStore
from scrbench.errors import ScrbenchError


@pytest.fixture()
def store(tmp_path):
    # 8 runs of 4 methods on one scene (2 seeds), 40 queries each, with query images
    return synthetic_store(tmp_path / "s.sqlite", 8, 40, n_scenes=1, scene_root=tmp_path / "scenes")


def _mtimes(folder):
    return {p.relative_to(folder).as_posix(): p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()
            and not p.name.startswith(".")}


def test_run_page_shows_worst_median_best_with_thumbnails_shared(store, tmp_path):
    out = write_html_report(store.path, tmp_path / "site").parent
    page = (out / "run-1.html").read_text()
    shown = 3 * SHOWN_PER_GROUP
    assert f"{shown} of 40 queries shown" in page
    assert page.count('class="thumb"') == shown
    for group in ("worst", "median", "best"):
        assert page.count(f"<td>{group}</td>") == SHOWN_PER_GROUP
    with ResultStore(store.path) as db:
        t = db.query_errors(1)["t_err_m"].to_numpy()
        frames = db.query_errors(1)["frame_id"].to_numpy()
    worst = frames[t.argmax()] if (t < float("inf")).all() else frames[t == float("inf")][0]
    assert f'<th scope="row">{worst}</th>' in page
    # one thumbnail per shown image, shared by the runs that show it (the same scene's files)
    thumbs = set(re.findall(r'src="(thumbs/[^"]+)"', "".join(p.read_text() for p in out.glob("run-*.html"))))
    assert {p.relative_to(out).as_posix() for p in (out / "thumbs").iterdir()} == thumbs
    assert len(thumbs) < 8 * shown  # the runs share images of their scene's frames


def test_shown_queries_short_run_shows_all_once():
    import numpy as np

    assert sorted(shown_queries(np.array([3.0, 1.0, 2.0]))["all"]) == [0, 1, 2]
    groups = shown_queries(np.r_[np.arange(30.0), np.inf])
    assert groups["worst"][0] == 30 and groups["best"][0] == 0
    assert len({int(i) for g in groups.values() for i in g}) == 3 * SHOWN_PER_GROUP


def test_unchanged_store_rewrites_nothing_and_a_new_run_only_what_it_changes(store, tmp_path):
    out = write_html_report(store.path, tmp_path / "site").parent
    before = _mtimes(out)
    write_html_report(store.path, out)
    after = _mtimes(out)
    kept = [name for name in before if name.startswith(("run-", "figures/", "thumbs/", "table-"))]
    assert kept and all(after[name] == before[name] for name in kept), [n for n in kept if after[n] != before[n]]
    # a third seed of ace: its siblings' pages and the scene's curves change, egfs's pages do not
    extra = synthetic_store(tmp_path / "more.sqlite", 1, 40, n_scenes=1, seed=5)
    with ResultStore(extra.path) as src, ResultStore(store.path) as dst:
        run = src.run(1)
        from scrbench.benchmark.results.store import RunRecord

        record = RunRecord(**{k: run[k] for k in RunRecord.__dataclass_fields__})
        record.seed = 7
        record.scene_path = dst.run(1)["scene_path"]
        record.finished_at += 10**6
        # the errors of a stored run: the scene's colour scale stays as it was
        results = dst.query_results(1)
        dst.record(record, results, {"n_queries": 40, "median_t_cm": 1.0})
    write_html_report(store.path, out)
    third = _mtimes(out)
    with ResultStore(store.path) as db:
        runs = db.runs()
    ace = runs[runs["method"] == "ace"]["run_id"].astype(int).tolist()
    egfs = runs[runs["method"] == "egfs"]["run_id"].astype(int).tolist()
    assert all(third[f"run-{r}.html"] != after.get(f"run-{r}.html") for r in ace)
    assert all(third[f"run-{r}.html"] == after[f"run-{r}.html"] for r in egfs)
    # a run with an error beyond the scene's scale widens it: every trajectory of the scene is redrawn
    est = results.est_c2w.copy()
    est[-1, :3, 3] += 1e4
    record.seed, record.finished_at = 8, record.finished_at + 1
    with ResultStore(store.path) as dst:
        dst.record(record, type(results)(results.frame_ids, est, results.gt_c2w, results.inliers, results.seconds),
                   {"n_queries": 40, "median_t_cm": 1.0})
    write_html_report(store.path, out)
    fourth = _mtimes(out)
    assert all(fourth[f"run-{r}.html"] != third[f"run-{r}.html"] for r in egfs)
    scale = plot_data((out / f"run-{egfs[0]}.html").read_text())["trajectory"]["scale"]
    assert scale[1] > 0.9e6  # cm: the new run's 10 km error


def test_store_beyond_the_page_bound_renders_with_a_line(store, tmp_path, monkeypatch):
    monkeypatch.setattr(site, "MAX_RUN_PAGES", 3)
    out = write_html_report(store.path, tmp_path / "site").parent
    assert len(list(out.glob("run-*.html"))) == 3
    index = (out / "index.html").read_text()
    assert "5 older current runs have no page of their own" in index
    # the most recent runs got the pages
    assert {p.name for p in out.glob("run-*.html")} == {"run-6.html", "run-7.html", "run-8.html"}


def _digests(folder) -> dict[str, str]:
    import hashlib

    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in folder.rglob("*") if p.is_file()}


def test_run_page_carries_its_error_cdf_as_the_scorer_counts_it(store, tmp_path):
    out = write_html_report(store.path, tmp_path / "site").parent
    page = (out / "run-1.html").read_text()
    alt = re.search(r'<figure class="plot" data-plot="cdf" role="img" aria-label="([^"]+)"', page)
    assert alt and "40 queries of run 1" in alt.group(1)
    cdf = plot_data(page)["cdf"]
    with ResultStore(store.path) as db:
        q = db.query_errors(1)
        summary = db.run(1)
    for panel, errors, median in ((cdf["panels"][0], q["t_err_m"].to_numpy() * 100, summary["median_t_cm"]),
                                  (cdf["panels"][1], q["r_err_deg"].to_numpy(), summary["median_r_deg"])):
        finite = np.sort(errors[np.isfinite(errors)])
        # 40 queries: the empirical CDF exactly, one step per localized query, 2.5 % each
        assert np.allclose(panel["x"], finite, rtol=5e-3)
        assert np.allclose(panel["y"], 100 * np.arange(len(finite) + 1) / 40)
        assert panel["median"] == pytest.approx(median, rel=5e-3)
    assert cdf["threshold"] == 5.0


def test_a_long_run_s_cdf_is_thinned_to_evenly_spaced_levels():
    from scrbench.benchmark.presentation.report.browser_plots import CDF_LEVELS, cdf_data

    t = np.r_[np.geomspace(0.1, 100.0, 4990), np.full(10, np.inf)]
    panel = cdf_data(t, t, 3.0, 3.0)["panels"][0]
    assert len(panel["x"]) == CDF_LEVELS  # the last level (99.5 %) still lies below the failures' 0.2 %
    assert np.allclose(np.diff(panel["y"]), 100 / CDF_LEVELS)
    assert np.all(np.diff(panel["x"]) >= 0) and panel["x"][CDF_LEVELS // 2] == pytest.approx(np.median(t), rel=5e-3)


def test_an_interrupted_render_leaves_the_previous_report_whole(store, tmp_path, monkeypatch):
    out = write_html_report(store.path, tmp_path / "site").parent
    (out / "compare.html").write_text("<p>a comparison written here</p>")  # not the report's: kept
    before = _digests(out)
    with ResultStore(store.path) as db:  # a change, so that the next render rewrites pages
        db._conn.execute("UPDATE runs SET finished_at = finished_at + 1")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(site, "_index_page", interrupted)  # the last page: everything else already rendered
    with pytest.raises(KeyboardInterrupt):
        write_html_report(store.path, out)
    assert _digests(out) == before  # not a page of the half-done render in it
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".site.") and p.is_dir()] == []
    monkeypatch.undo()
    write_html_report(store.path, out)
    after = _digests(out)
    assert after["compare.html"] == before["compare.html"]
    assert after["run-1.html"] != before["run-1.html"]  # the new render is in place, whole


def test_a_folder_of_other_files_is_rendered_into_never_swapped_away(store, tmp_path):
    folder = tmp_path / "results"
    folder.mkdir()
    (folder / "notes.txt").write_text("mine")
    write_html_report(store.path, folder)
    assert (folder / "notes.txt").read_text() == "mine" and (folder / "index.html").is_file()


def test_the_run_list_pages_in_the_browser(store, tmp_path, monkeypatch):
    """The overview's run list carries its page size; report.js pages it (the browser test clicks it)."""
    monkeypatch.setattr(site, "RUNS_PAGE_SIZE", 3)
    out = write_html_report(store.path, tmp_path / "site").parent
    index = (out / "index.html").read_text()
    assert re.search(r'<table class="sortable[^"]*" id="runs" data-page-size="3">', index)
    assert index.count('<tr class="') >= 8  # every run is in the page: paging is the browser's, not the site's
    script = (out / "assets" / "report.js").read_text()
    assert "table[data-page-size]" in script and "pager" in script


def test_plot_numbers_keep_three_significant_digits():
    from scrbench.benchmark.presentation.report.browser_plots import _rounded

    values = np.array([0.0, 1234.5, 0.0012345, -2.5e-7, 99.95, 5.0, np.inf, np.nan])
    assert _rounded(values) == [0.0, 1230.0, 0.00123, -2.5e-7, 100.0, 5.0, None, None]
    assert _rounded(np.array([123456.0]), 2) == [120000.0]


def test_scenes_rendered_in_worker_processes_give_the_same_site(tmp_path, monkeypatch):
    import multiprocessing

    store = synthetic_store(tmp_path / "two.sqlite", 12, 30, n_scenes=3, scene_root=tmp_path / "scenes")
    # pages print the minute they were made: both renders in one minute
    monkeypatch.setattr(site.time, "strftime", lambda fmt, *args: "2026-12-21 12:00")
    monkeypatch.setenv("SCRBENCH_REPORT_WORKERS", "1")
    serial = write_html_report(store.path, tmp_path / "serial").parent
    forks = []
    real = multiprocessing.get_context

    def counted(method=None):
        forks.append(method)
        return real(method)

    monkeypatch.setattr(site.multiprocessing, "get_context", counted)
    monkeypatch.setattr(site, "usable_cpus", lambda: 2)  # two workers, also on a machine of one CPU
    monkeypatch.setenv("SCRBENCH_REPORT_WORKERS", "2")
    parallel = write_html_report(store.path, tmp_path / "parallel").parent
    assert forks == ["fork"]
    assert _digests(parallel) == _digests(serial)  # every page, figure, thumbnail and the manifest
    # and again into the same folder: the workers keep what did not change, as one process does
    before = _mtimes(parallel)
    write_html_report(store.path, parallel)
    after = _mtimes(parallel)
    assert all(after[n] == before[n] for n in before if n.startswith(("run-", "figures/", "thumbs/", "data/")))


def test_worker_count_follows_the_override_and_refuses_nonsense(monkeypatch):
    monkeypatch.setattr(site, "usable_cpus", lambda: 4)
    monkeypatch.setenv("SCRBENCH_REPORT_WORKERS", "3")
    assert site.render_workers(5) == 3
    monkeypatch.setenv("SCRBENCH_REPORT_WORKERS", "many")
    with pytest.raises(ScrbenchError, match="SCRBENCH_REPORT_WORKERS='many': not a number"):
        site.render_workers(5)
    for beyond in ("5", "61", "0", "-2"):  # more processes than CPUs, or none (issue 33 item 5)
        monkeypatch.setenv("SCRBENCH_REPORT_WORKERS", beyond)
        with pytest.raises(ScrbenchError, match=rf"SCRBENCH_REPORT_WORKERS='{beyond}': must be 1\.\.4"):
            site.render_workers(5)
    monkeypatch.delenv("SCRBENCH_REPORT_WORKERS")
    assert site.render_workers(site.PARALLEL_MIN_RUNS - 1) == 1


def test_a_scene_s_colour_scale_is_kept_in_the_store_and_a_damaged_one_recomputed(store, tmp_path, monkeypatch):
    monkeypatch.setattr(site.time, "strftime", lambda fmt, *args: "2026-12-21 12:00")  # pages compared below
    out = write_html_report(store.path, tmp_path / "site").parent
    page = (out / "run-1.html").read_text()
    with ResultStore(store.path) as db:
        kept = db._conn.execute("SELECT key, value FROM derived WHERE key LIKE 'report-error-range:%'").fetchall()
        low, high = db.error_range(db.runs()["run_id"].astype(int).tolist())
    assert len(kept) == 1 and json.loads(kept[0][1]) == [low, high]

    def no_scan(self, run_ids):
        raise AssertionError("the kept range should have been read")

    with monkeypatch.context() as scans:
        scans.setattr(ResultStore, "error_range", no_scan)
        write_html_report(store.path, tmp_path / "again")
    assert (tmp_path / "again" / "run-1.html").read_text() == page
    for damaged in (b"[1e999, 2]", b"not json", b'["a", "b"]', b"[3.0, 1.0]"):
        with ResultStore(store.path) as db:
            db._conn.execute("UPDATE derived SET value = ? WHERE key = ?", (damaged, kept[0][0]))
        write_html_report(store.path, tmp_path / "damaged")
        assert (tmp_path / "damaged" / "run-1.html").read_text() == page
