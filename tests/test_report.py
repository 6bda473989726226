"""The HTML report without a browser: which pages a demo-sized store gets, what they link and show,
that they are self-contained (no network, alt text, real table headers), its size, reuse of drawn
figures, the commands (`report --html`, `compare --html`) and bad input."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import numpy as np
import pandas as pd
import pytest
from helpers.report import (
    DEMO_METHODS,
    SCENES,
    build_report_store,
    compare_stores_with_a_regression,
    plot_data,
    positions,
)
from helpers.store import make_results, make_run
from helpers.toy import registered_toys

from scrbench.benchmark.cli import main
from scrbench.benchmark.presentation import plots
from scrbench.benchmark.presentation.report import write_compare_html, write_html_report
from scrbench.benchmark.presentation.report.site import COMPARE_DETAIL_COLUMNS, mask_coverage_rows
from scrbench.benchmark.results.compare import compare_stores
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.metrics import summarize
from scrbench.datasets import synthetic
from scrbench.errors import ScrbenchError

MAX_SITE_BYTES = 20 * 2**20


class Page(HTMLParser):
    """Links, images, ids, table cells and text of one page."""

    def __init__(self, path: Path):
        super().__init__()
        self.path = path
        self.links: list[str] = []
        self.images: list[dict] = []
        self.ids: set[str] = set()
        self.scripts: list[str] = []
        self.styles: list[str] = []
        self.tables = 0
        self.th_tables = 0
        self._in_table: list[bool] = []
        self.cells: list[tuple[dict, list[str]]] = []  # (td attributes, hrefs inside)
        self._td: tuple[dict, list[str]] | None = None
        self.feed(path.read_text(encoding="utf-8"))

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "a" and "href" in a:
            self.links.append(a["href"])
            if self._td is not None:
                self._td[1].append(a["href"])
        if tag == "img":
            self.images.append(a)
        if tag == "script" and "src" in a:  # an inline script (a plot's data) points nowhere
            self.scripts.append(a["src"])
        if tag == "link":
            self.styles.append(a.get("href", ""))
        if tag == "table":
            self.tables += 1
            self._in_table.append(False)
        if tag == "th" and self._in_table:
            self._in_table[-1] = True
        if tag == "td":
            self._td = (a, [])

    def handle_endtag(self, tag):
        if tag == "table" and self._in_table:
            self.th_tables += self._in_table.pop()
        if tag == "td" and self._td is not None:
            self.cells.append(self._td)
            self._td = None


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    store = build_report_store(root)
    index = write_html_report(store, root / "site")
    return store, index.parent


def _pages(folder: Path) -> dict[str, Page]:
    return {p.name: Page(p) for p in sorted(folder.glob("*.html"))}


def test_pages_of_a_demo_sized_store(site):
    store, folder = site
    names = {p.name for p in folder.glob("*.html")}
    with ResultStore(store) as db:
        latest = db.latest_runs(scored=True)
        failed = db.runs(status="failed")
    assert len(latest) == len(DEMO_METHODS) * len(SCENES) + 2 * len(SCENES)  # two methods ran two seeds
    expected = {"index.html", "bench.html", "history.html", "claims.html", *(f"table-{t}.html" for t in
                                              ("cambridge", "indoor6", "error_mask", "ablation", "prompts")),
                *(f"scene-{s}.html" for s in SCENES), *(f"run-{i}.html" for i in latest["run_id"]),
                *(f"run-{i}.html" for i in failed["run_id"])}
    assert names == expected
    # the one failed job is on the overview with its one-line reason, not the rest of its message
    index = (folder / "index.html").read_text()
    assert "RuntimeError: mapping diverged (loss is NaN)" in index and "second line of detail" not in index


def test_site_is_self_contained_accessible_and_linked(site):
    _, folder = site
    pages = _pages(folder)
    for name, page in pages.items():
        for href in page.links + [i.get("src", "") for i in page.images] + page.scripts + page.styles:
            parts = urlsplit(href)
            assert parts.scheme in ("", "data"), f"{name}: {href} leaves the site"
            if parts.scheme == "data" or (not parts.path and parts.fragment):
                if parts.fragment:
                    assert parts.fragment in page.ids, f"{name}: no anchor #{parts.fragment}"
                continue
            target = folder / unquote(parts.path)
            assert target.is_file(), f"{name}: {href} does not exist"
            if parts.fragment:
                assert parts.fragment in pages[target.name].ids, f"{name}: {href}: no such anchor"
        for img in page.images:
            assert img.get("alt", "").strip(), f"{name}: image {img.get('src')} without alt text"
        assert page.th_tables == page.tables, f"{name}: a table without <th> headers"
    css = (folder / "assets" / "report.css").read_text()
    assert "@media print" in css and "url(" not in css and "@import" not in css
    assert "http" not in (folder / "assets" / "report.js").read_text()


def test_figures_are_svg_and_pictures_jpeg(site):
    store, folder = site
    figures = list((folder / "figures").glob("*"))
    assert figures and all(f.suffix == ".svg" for f in figures)
    for f in figures:
        assert "<image" not in f.read_text()  # plots stay vectors
    # a run's trajectory is drawn by the browser from its own errors and its scene's positions, one
    # file per scene's queries, shared by every run of that scene
    assert not [f for f in figures if f.name.startswith(("trajectory-", "cdf-"))]
    with ResultStore(store) as db:
        runs = db.latest_runs()
        for run_id in runs["run_id"].head(6):
            page = (folder / f"run-{run_id}.html").read_text()
            data = plot_data(page)["trajectory"]
            where = positions(folder, page, data)
            t = db.query_errors(int(run_id))["t_err_m"].to_numpy() * 100
            frames, centres = db.query_centres(int(run_id))
            assert where["frames"] == frames == db.query_errors(int(run_id))["frame_id"].tolist()
            assert [v is None for v in data["t_cm"]] == (~np.isfinite(t)).tolist()
            assert np.allclose([v for v in data["t_cm"] if v is not None], t[np.isfinite(t)], rtol=5e-3)
            # the centres on their two main axes (as ``scrbench plot`` draws them), to the millimetre
            xy = np.column_stack([where["x"], where["y"]])
            assert np.abs(xy - (centres - centres.mean(0)) @ plots.plane_axes(centres).T).max() <= 5e-4
        # one file per distinct set of positions (this store's runs each have their own ground truth)
        centres = [db.query_centres(int(r))[1] for r in runs["run_id"]]
        distinct = {c.tobytes() for c in centres if len(c)}
    assert len(list((folder / "data").glob("positions-*.js"))) == len(distinct) < len(runs)
    thumbs = list((folder / "thumbs").glob("*.jpg"))
    assert len(thumbs) == 2 * 20  # one per query image of each scene, shared by every run on it
    assert all(t.read_bytes()[:3] == b"\xff\xd8\xff" for t in thumbs)


def test_a_run_page_shows_each_interval_beside_its_figure(tmp_path):
    """The summary's bootstrap bounds are a column of their figure's row, never rows of their own."""
    from scrbench.benchmark.scoring.bootstrap import summarize_with_ci

    store = build_report_store(tmp_path, methods=("ace",), scenes=("synthetic-outdoor",), n_queries=8)
    with ResultStore(store) as db:
        res = make_results(n=8, seed=3)
        run_id = db.record(make_run(method="ace", scene="synthetic-outdoor", seed=7, scene_path=str(tmp_path)), res,
                           summarize_with_ci(*res.errors()))
    write_html_report(store, tmp_path / "site")
    text = (tmp_path / "site" / f"run-{run_id}.html").read_text()
    body = text[text.index('id="h-summary"'):]
    body = body[:body.index("</table>")]
    assert "_ci_low" not in body and "_ci_high" not in body and "ci_level" not in body
    row = re.search(r'<th scope="row">median_t_cm</th><td class="num">[^<]+</td><td class="num">([^<]*)</td>', body)
    assert row and " – " in row.group(1), body[:500]
    assert "95 % CI, 2000 resamples" in body


def test_measured_cells_link_to_their_runs_and_show_the_seed_spread(site):
    store, folder = site
    with ResultStore(store) as db:
        runs = db.latest_runs(scored=True).set_index("run_id")
    # the outdoor scene stands beside Cambridge (Table 1), the indoor one beside Indoor6 (Table 2)
    for table, scene in (("cambridge", "synthetic-outdoor"), ("indoor6", "synthetic-indoor")):
        page = Page(folder / f"table-{table}.html")
        measured = [(a, hrefs) for a, hrefs in page.cells if "measured" in a.get("class", "") and hrefs]
        assert len(measured) == 4  # ACE, ACE (quad.), EGFS, EGFS (dual)
        for attrs, hrefs in measured:
            run_id = int(re.fullmatch(r"run-(\d+)\.html", hrefs[0]).group(1))
            assert runs.loc[run_id, "method"] in attrs["title"] and runs.loc[run_id, "scene"] == scene
            assert scene in attrs["title"]
        html = (folder / f"table-{table}.html").read_text()
        # ace and egfs ran two seeds: their cells carry "± std"; reported rows never link anywhere
        assert html.count('class="spread"') >= 2
        assert "backbone xfeat" in html  # each measured row says what made it
        reported = [hrefs for a, hrefs in page.cells if "measured" not in a.get("class", "")]
        assert not any(reported)


def test_egfs_pages_show_mask_rounds_and_confidence(site):
    store, folder = site
    with ResultStore(store) as db:
        egfs = db.latest_runs(method="egfs").sort_values("run_id")
    with_record = [int(r) for r, e in zip(egfs["run_id"], egfs["extra"], strict=True) if e.get("model_meta")]
    assert len(with_record) == 2
    page = Page(folder / f"run-{with_record[0]}.html")
    pictures = [i for i in page.images if "pictures/" in i["src"] and "scale-" not in i["src"]]
    assert len(pictures) == 2 * 3 + 2 * 2  # 2 rounds x (error map, expanded, refined) + confidence per round
    assert all(i["src"].endswith(".jpg") for i in pictures)
    assert any("reprojection error, 5 prompts" in i["alt"] for i in pictures)
    # the masks' coverage the run recorded: kept share of cells, mean ± spread, grown and refined
    text = page.path.read_text(encoding="utf-8")
    assert "Mask coverage" in text and "41.2 ± 5.0 % (30-50 %)" in text and "20.6 ± 3.0 % (10-30 %)" in text


def test_mask_coverage_rows_read_single_heads_and_ensembles():
    cov = [{"round": 1, "expanded": {"mean": 0.5}, "refined": {"mean": 0.25}}]
    single = pd.Series({"extra": {"model_meta": {"mask_coverage": cov}}})
    dual = pd.Series({"extra": {"model_meta": {"heads": [{"meta": {"mask_coverage": cov}}, {"meta": {}}]}}})
    assert mask_coverage_rows(single) == [{"head": "", **cov[0]}]
    assert mask_coverage_rows(dual) == [{"head": "head 1", **cov[0]}]
    assert mask_coverage_rows(pd.Series({"extra": None})) == []


def test_second_render_reuses_figures_and_prunes_only_its_own_stale_files(tmp_path):
    store = build_report_store(tmp_path, methods=("ace", "egfs"), scenes=("synthetic-outdoor",), n_queries=8,
                               egfs_records=1)
    out = tmp_path / "site"
    write_html_report(store, out)
    before = {p: p.stat().st_mtime_ns for p in (out / "figures").glob("*")}
    foreign = out / "figures" / "mine.svg"  # a file the report did not make is never deleted
    foreign.write_text("<svg/>")
    write_html_report(store, out)
    after = {p: p.stat().st_mtime_ns for p in (out / "figures").glob("*") if p != foreign}
    assert after == before and foreign.exists()
    # a new run changes its scene's curves: that figure is drawn anew (the old one removed), the others stay
    with ResultStore(store) as db:
        res = make_results(n=8, seed=99)
        db.record(make_run(method="ace", scene="synthetic-outdoor", seed=5, scene_path=str(tmp_path)), res,
                  summarize(*res.errors()))
    write_html_report(store, out)
    names = {p.name for p in (out / "figures").glob("*")} - {foreign.name}
    old = {p.name for p in before}
    # the scene's cumulative curves and its history plot (a run's own plots are drawn by its page)
    assert {n.split("-")[0] for n in names - old} == {"cumulative", "history"}
    assert [n for n in old - names if n.startswith("cumulative")] and not any(
        n.startswith("cumulative") for n in old & names)
    assert foreign.exists()


def test_site_size_stays_under_20_mb(site):
    _, folder = site
    total = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
    print(f"\nreport of a demo-sized store: {total / 2**20:.2f} MiB in {sum(1 for _ in folder.rglob('*'))} files")
    assert total < MAX_SITE_BYTES


def test_report_command(tmp_path, capsys):
    store = build_report_store(tmp_path, methods=("ace", "egfs"), scenes=("synthetic-outdoor",), n_queries=5,
                               egfs_records=0)
    out = tmp_path / "cli"
    assert main(["report", "--store", str(store), "--html", str(out)]) == 0
    assert capsys.readouterr().err.strip() == f"wrote {out / 'index.html'}"  # written files are messages
    assert main(["report", "demo", "--store", str(store), "--out", str(tmp_path / "r"), "--html"]) == 0
    assert capsys.readouterr().err.strip() == f"wrote {tmp_path / 'r' / 'report' / 'index.html'}"
    assert main(["report", "3", "--store", str(store), "--html", str(out)]) == 0
    assert capsys.readouterr().err.strip() == f"wrote {out / 'run-3.html'}"
    assert main(["report", "3", "--store", str(store), "--html", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["page"] == str(out / "run-3.html")
    assert main(["report", "999", "--store", str(store), "--html", str(out)]) == 2
    assert "no run with id 999" in capsys.readouterr().err
    assert main(["report", "--store", str(tmp_path / "none.sqlite"), "--html", str(out)]) == 2
    assert "results database not found" in capsys.readouterr().err


def test_missing_mask_record_is_said_not_fatal(tmp_path):
    store = build_report_store(tmp_path, methods=("egfs",), scenes=("synthetic-outdoor",), n_queries=6,
                               two_seeds=(), egfs_records=1, failed=False, bench=False)
    record = next((tmp_path / "models").rglob("egfs_rounds.npz"))
    record.write_bytes(b"PK\x03\x04 truncated")
    out = write_html_report(store, tmp_path / "site").parent
    assert "cannot be read" in (out / "run-1.html").read_text()
    record.unlink()
    out = write_html_report(store, tmp_path / "site").parent
    assert "mask record" in (out / "run-1.html").read_text() and "not found" in (out / "run-1.html").read_text()
    assert "No <code>scrbench bench</code> figures" in (out / "bench.html").read_text()


def test_bad_store_is_one_line_error(tmp_path):
    with pytest.raises(ScrbenchError, match="results database not found"):
        write_html_report(tmp_path / "missing.sqlite", tmp_path / "site")
    bad = tmp_path / "bad.sqlite"
    bad.write_bytes(b"not a database at all")
    with pytest.raises(ScrbenchError, match="not a SQLite database"):
        write_html_report(bad, tmp_path / "site")


def _compare_fixture(tmp_path) -> tuple[Path, Path]:
    return compare_stores_with_a_regression(tmp_path, n=40, seed=1)


def test_compare_page_renders_every_column_and_highlights_regressions(tmp_path, capsys):
    base, new = _compare_fixture(tmp_path)
    result = compare_stores(base, new)
    page_path = write_compare_html(result, tmp_path / "cmp")
    html = page_path.read_text()
    for column in result.rows.columns:  # a column, or a fact in each row's collapsible details (where it has one)
        if column not in COMPARE_DETAIL_COLUMNS:
            assert f">{column}</th>" in html, column
        elif not (result.rows[column].isna() | result.rows[column].astype(str).isin(["", "-"])).all():
            assert f"<dt>{column}</dt>" in html, column
    assert "<dt>basis</dt>" in html and ">basis</th>" not in html
    verdict = "verdict" if "verdict" in result.rows.columns else "status"
    n_bad = int(result.rows[verdict].isin(["regressed", "missing", "failed"]).sum())
    n_regressed = int((result.rows[verdict] == "regressed").sum())
    assert n_bad > 0 and html.count('class="verdict-regressed regression"') == n_regressed
    assert (tmp_path / "cmp" / "assets" / "report.css").is_file()
    # and from the command line, next to an existing report (whose overview it then links back to)
    assert main(["compare", str(base), str(new), "--html", str(tmp_path / "cli")]) == 1
    assert f"wrote {tmp_path / 'cli' / 'compare.html'}" in capsys.readouterr().err
    assert (tmp_path / "cli" / "compare.html").is_file()


def test_the_compare_page_names_no_host_but_the_label_given(tmp_path, capsys):
    """Issue 37 item 9: a comparison's basis names the host its times ran on ("same host (testhost)");
    the page, made to be shared, shows no host name, and the label the user chose where one is given."""
    base, new = _compare_fixture(tmp_path)
    result = compare_stores(base, new)
    assert result.rows["basis"].str.contains("same host (testhost)", regex=False).any()
    html = write_compare_html(result, tmp_path / "plain").read_text()
    assert "testhost" not in html and "same host, machine state unknown" in html
    assert str(tmp_path) not in html  # the stores' absolute paths neither
    assert main(["compare", str(base), str(new), "--html", str(tmp_path / "labelled"), "--host-label",
                 "lab-box"]) == 1
    capsys.readouterr()
    html = (tmp_path / "labelled" / "compare.html").read_text()
    assert "testhost" not in html and "same host (lab-box)" in html and "<dt>machine</dt><dd>lab-box</dd>" in html


def test_a_paper_table_page_states_the_machine_state_of_its_times(tmp_path):
    """Issue 37 item 6: the table page says the calibration and load its measured times were taken at."""
    store = tmp_path / "s.sqlite"
    with ResultStore(store) as db:
        res = make_results(n=12)
        db.record(make_run(method="ace", scene="synthetic_outdoor", extra={"machine": {
            "calibration_gflops": 88.0, "load_average": 1.5, "load_average_end": 2.5}}), res,
            summarize(*res.errors(), res.seconds))
    write_html_report(store, tmp_path / "site")
    page = (tmp_path / "site" / "table-cambridge.html").read_text()
    assert "Mapping times measured at a calibration of 88 GFLOP/s (single-thread fp32 matmul) and a load " \
           "average of at most 2.5." in page


@pytest.fixture
def nearest_pose():
    with registered_toys("nearest-pose-report", origin="test:report") as names:
        yield names[0]


def test_run_writes_the_html_report_at_the_end(nearest_pose, tmp_path, capsys):
    scene = synthetic.generate_scene("outdoor", tmp_path / "scene", seed=1, progress=False,
                                     config=synthetic.SyntheticConfig(width=64, height=48, n_mapping=8, n_query=4))
    suite = tmp_path / "suite.toml"
    suite.write_text(f'name = "report-check"\nmethods = ["{nearest_pose}"]\nscenes = ["{scene}"]\nprofile = "cpu"\n'
                     f'seeds = [0, 1]\n')
    out = tmp_path / "out"
    assert main(["run", "--suite", str(suite), "--store", str(tmp_path / "db.sqlite"), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    index = out / "report" / "index.html"
    assert f"wrote {index}" in err and index.is_file()
    assert not (out / "plots").exists()  # the plots live in the report now, not as loose files
    runs = sorted((out / "report").glob("run-*.html"))
    assert len(runs) == 2
    page = Page(runs[0])
    thumbs = [i for i in page.images if i["src"].startswith("thumbs/")]
    assert len(thumbs) == 4 and all((out / "report" / i["src"]).is_file() for i in thumbs)  # the real query images


# -- one suite per section, what differs from the profile, consistent decimals (issue 26, items 4-5) ----------


def _two_suite_store(root: Path) -> Path:
    """The demo's ace and egfs on two scenes, and a plugin-style suite whose ace ran 40 epochs (the quick
    profile has 20): the case where the report used to show both suites' rows side by side."""
    from scrbench.methods.profiles import get_profile

    quick = get_profile("quick")
    store_path = root / "s.sqlite"
    with ResultStore(store_path) as store:
        for suite, profile, epochs in (("demo", "quick", quick.epochs), ("mine", "quick+custom", 40)):
            for method in ("ace", "egfs"):
                for scene in ("synthetic-outdoor", "synthetic-indoor"):
                    res = make_results(n=20, seed=len(suite + method + scene))
                    values = {"epochs": epochs, "head_width": quick.head_width}
                    config = {"name": method, "family": method, "config": {"profile": values}}
                    store.record(make_run(method=method, scene=scene, suite=suite, profile=profile, config=config),
                                 res, summarize(*res.errors(), res.seconds))
    return store_path


def test_table_and_scene_pages_have_one_section_per_suite_and_say_what_differs(tmp_path):
    site = write_html_report(_two_suite_store(tmp_path), tmp_path / "site").parent
    table = (site / "table-cambridge.html").read_text()
    assert "<h2>Suite demo</h2>" in table and "<h2>Suite mine</h2>" in table
    demo_part, mine_part = table.split("<h2>Suite mine</h2>")
    assert "epochs 40" in mine_part and "epochs" not in demo_part.split("<h2>Suite demo</h2>")[1]
    scene = (site / "scene-synthetic-indoor.html").read_text()
    sections = re.findall(r'<section class="suite" id="(suite-[^"]+)"', scene)
    assert sections == ["suite-demo", "suite-mine"]
    mine = scene[scene.index('id="suite-mine"'):]
    assert "not the profile&#39;s: epochs 40" in mine and "profile quick+custom" in mine
    # each section's table holds its own suite's runs: two methods each, not four
    assert scene.count('<th scope="row">') >= 4 and mine.count("seed 0</a>") == 2
    # key figures first: the medians and the 5cm/5deg recall before seeds, size and times
    header = re.search(r"<thead><tr>(.*?)</tr></thead>", scene, re.S).group(1)
    columns = re.findall(r'<th scope="col">([^<]*)</th>', header)
    assert columns[:4] == ["method", "median t (cm)", "median r (°)", "5cm/5deg (%)"], columns
    index = (site / "index.html").read_text()
    runs_header = index[index.index('id="runs"'):]
    columns = re.findall(r'<th scope="col">([^<]*)</th>', runs_header[:runs_header.index("</thead>")])
    assert columns.index("median t (cm)") < columns.index("status") and columns.index("5cm/5° (%)") == 7


def test_profile_changes_are_read_from_a_real_methods_record():
    """The recorded configuration of a method made with an overridden profile names what changed."""
    from scrbench.benchmark.results.provenance import profile_changes
    from scrbench.methods.profiles import get_profile
    from scrbench.methods.registry import create_method

    profile = get_profile("quick").override(epochs=40)
    config = create_method("ace", profile=profile).describe()
    assert profile_changes({"config": config, "profile": profile.name}) == {"epochs": 40}
    plain = create_method("ace", profile=get_profile("quick")).describe()
    assert profile_changes({"config": plain, "profile": "quick"}) == {}


def test_numbers_keep_their_decimals(tmp_path):
    """A recall of 15.0 reads 15.0 on a run page, as in the tables, not 15."""
    from scrbench.benchmark.presentation.report.site import _figure

    assert _figure(15.0, "recall_5cm_5deg_pct") == "15.0" and _figure(15.0, "localized_pct") == "15.0"
    assert _figure(12.345, "median_t_cm") == "12" and _figure(0.25, "median_r_deg") == "0.3"
    assert _figure(2.0, "mapping_s") == "2"
    store = build_report_store(tmp_path, methods=("ace",), scenes=("synthetic-outdoor",), n_queries=20,
                               two_seeds=(), failed=False, bench=False)
    site = write_html_report(store, tmp_path / "site").parent
    with ResultStore(store) as db:
        run = db.latest_runs(scored=True).iloc[0]
    page = (site / f"run-{int(run['run_id'])}.html").read_text()
    recall = re.search(r'<th scope="row">recall_5cm_5deg_pct</th><td class="num">([^<]+)</td>', page).group(1)
    assert recall == f"{run['recall_5cm_5deg_pct']:.1f}"


def test_a_run_page_shows_its_error_beside_the_reference_rows_of_its_scene(tmp_path):
    """A method's run page sets its medians beside the retrieval and nearest-camera runs of the same
    scene and suite, linked, with the references' footnote; a scene without reference runs gets no
    such section."""
    from scrbench.benchmark.scoring.bootstrap import summarize_with_ci

    store = build_report_store(tmp_path, methods=("ace",), scenes=("synthetic-outdoor", "synthetic-indoor"),
                               n_queries=12, two_seeds=(), failed=False, bench=False)
    ids = {}
    with ResultStore(store) as db:
        for method, noise in (("retrieval", 0.4), ("nearest-camera", 0.3)):
            res = make_results(n=12, seed=len(method), t_noise_m=noise, n_failed=0)
            summary = summarize_with_ci(*res.errors(), n_resamples=1000)
            ids[method] = db.record(make_run(method=method, scene="synthetic-outdoor", family="reference"), res,
                                    summary)
            ids[method + "_t"] = summary["median_t_cm"]
        runs = db.latest_runs(scored=True)
    site = write_html_report(store, tmp_path / "site").parent
    ace = runs[(runs["method"] == "ace") & (runs["scene"] == "synthetic-outdoor")].iloc[0]
    page = (site / f"run-{int(ace['run_id'])}.html").read_text()
    body = page[page.index('id="h-references"'):]
    body = body[:body.index("</section>")]
    assert "this run (ace)" in body and "Reference rows, never ranked" in body
    for method, label in (("retrieval", "Retrieval‡"), ("nearest-camera", "Nearest camera (oracle)‡")):
        link = rf'<a href="run-{ids[method]}.html">{re.escape(label)}</a>'
        row = re.search(link + r'.*?<td class="num">([^<]+)</td>', body)
        assert row and row.group(1) == f"{ids[method + '_t']:.0f}", (method, body[:800])
    indoor = runs[(runs["method"] == "ace") & (runs["scene"] == "synthetic-indoor")].iloc[0]
    assert 'id="h-references"' not in (site / f"run-{int(indoor['run_id'])}.html").read_text()
    retrieval_page = (site / f"run-{ids['retrieval']}.html").read_text()
    assert "this run (retrieval)" in retrieval_page and f'run-{ids["nearest-camera"]}.html' in retrieval_page
