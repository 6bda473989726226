"""The HTML report in a real browser (headless Chromium through Selenium, entirely offline): every
page loads without console errors, every image decodes, every internal link resolves, sorting,
filtering and toggling work, measured cells lead to their runs, regressions stand out, print hides
the navigation. Full-page screenshots of the main pages are saved (the path is printed; set
``SCRBENCH_REPORT_SCREENSHOTS`` to a folder to keep a copy there).

Needs the Debian packages ``chromium chromium-driver`` (``SCRBENCH_CHROMIUM`` / ``SCRBENCH_CHROMEDRIVER``
point elsewhere); without them these tests skip.
"""

from __future__ import annotations

import base64
import os
import re
import shutil
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest
from helpers.report import build_report_store, compare_stores_with_a_regression

from scrbench.benchmark.presentation.report import write_compare_html, write_html_report
from scrbench.benchmark.results.compare import compare_stores

pytestmark = pytest.mark.browser

CHROMIUM = Path(os.environ.get("SCRBENCH_CHROMIUM", "/usr/bin/chromium"))
CHROMEDRIVER = Path(os.environ.get("SCRBENCH_CHROMEDRIVER", "/usr/bin/chromedriver"))
SKIP_REASON = (f"headless Chromium not found ({CHROMIUM}, {CHROMEDRIVER}): install the Debian packages "
               "chromium chromium-driver (apt-get install chromium chromium-driver)")
MAIN_PAGES = ("index.html", "table-cambridge.html", "scene-synthetic-outdoor.html", "compare.html", "bench.html")
WIDTH, HEIGHT = 1366, 900


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    if not (CHROMIUM.is_file() and CHROMEDRIVER.is_file()):
        pytest.skip(SKIP_REASON)
    from selenium import webdriver  # a test dependency (pyproject's [test] extra): only Chromium is optional
    from selenium.webdriver.chrome.service import Service

    with pytest.MonkeyPatch.context() as mp:
        # Selenium Manager must neither download a driver nor send usage statistics
        mp.setenv("SE_OFFLINE", "true")
        mp.setenv("SE_AVOID_STATS", "true")
        options = webdriver.ChromeOptions()
        options.binary_location = str(CHROMIUM)
        for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
                    "--disable-background-networking", "--disable-component-update", "--disable-sync",
                    "--disable-extensions", "--host-resolver-rules=MAP * ~NOTFOUND",
                    f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}",
                    f"--window-size={WIDTH},{HEIGHT}"):
            options.add_argument(arg)
        options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        browser = webdriver.Chrome(service=Service(executable_path=str(CHROMEDRIVER)), options=options)
    browser.set_page_load_timeout(30)
    yield browser
    browser.quit()


def _compare(root: Path) -> object:
    """Two one-scene stores, EGFS worse in the new one: a comparison with regressions."""
    return compare_stores(*compare_stores_with_a_regression(root))


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """A demo-sized report (15 methods, 2 scenes, EGFS mask records, a failed job, bench figures) with a
    comparison page beside it."""
    root = tmp_path_factory.mktemp("browser-report")
    store = build_report_store(root)
    folder = root / "site"
    write_compare_html(_compare(root), folder)
    write_html_report(store, folder)
    return folder


def _open(driver, path: Path):
    driver.get(path.resolve().as_uri())
    driver.get_log("browser")  # (read by the caller through _console)
    return driver


def _console_errors(driver) -> list[dict]:
    return [e for e in driver.get_log("browser") if e.get("level") == "SEVERE"]


def _page_ids(path: Path) -> set[str]:
    return set(re.findall(r'\bid="([^"]+)"', path.read_text(encoding="utf-8")))


def test_the_console_check_sees_errors(driver, tmp_path):
    """The checks below read the browser's log: make sure it reports a broken page at all."""
    page = tmp_path / "broken.html"
    page.write_text('<!doctype html><title>x</title><img src="missing.png" alt="x"><script>console.error("boom")'
                    "</script>")
    driver.get(page.as_uri())
    messages = " ".join(e["message"] for e in _console_errors(driver))
    assert "boom" in messages and "missing.png" in messages


def test_every_page_loads_cleanly_images_decode_links_resolve(driver, site):
    pages = sorted(site.glob("*.html"))
    assert len(pages) > 40
    ids = {p.name: _page_ids(p) for p in pages}
    n_images = n_links = 0
    for page in pages:
        driver.get(page.resolve().as_uri())
        errors = _console_errors(driver)
        assert not errors, f"{page.name}: console errors {errors}"
        # thumbnails load lazily (off-screen ones only when scrolled to): load and decode every image first
        driver.execute_async_script(
            "const done = arguments[arguments.length - 1]; const images = Array.from(document.images);"
            "images.forEach(i => { i.loading = 'eager'; });"
            "Promise.all(images.map(i => i.decode().catch(() => null))).then(() => done());")
        images = driver.execute_script(
            "return Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, i.naturalWidth, i.alt]);")
        for src, complete, width, alt in images:
            assert complete and width > 0, f"{page.name}: image {src} did not decode"
            assert alt.strip(), f"{page.name}: image {src} has no alt text"
        links = driver.execute_script("return Array.from(document.querySelectorAll('a[href]')).map(a => a.href);")
        for href in links:
            parts = urlsplit(href)
            assert parts.scheme == "file", f"{page.name}: {href} leaves the site"
            target = Path(unquote(parts.path))
            assert target.is_file(), f"{page.name}: {href} does not exist"
            if parts.fragment:
                assert parts.fragment in ids[target.name], f"{page.name}: {href}: no element with that id"
        n_images += len(images)
        n_links += len(links)
    assert n_images > 100 and n_links > 200


def test_run_pages_draw_their_trajectory_and_error_curves(driver, site):
    """The plots a run page draws in the browser (``assets/plots.js``): a mark per query (failures
    as crosses), coloured on the scene's scale, and one curve per error with its median."""
    from helpers.report import plot_data

    drawn = 0
    for page in sorted(site.glob("run-*.html"))[:6]:
        data = plot_data(page.read_text())
        if "trajectory" not in data:
            continue
        _open(driver, page)
        assert not _console_errors(driver), page.name
        marks = driver.execute_script(
            "const t = document.querySelector('figure[data-plot=trajectory] svg');"
            "return t && [t.querySelectorAll('circle.query').length, t.querySelectorAll('path.failed').length,"
            " Array.from(t.querySelectorAll('circle.query')).map(c => c.getAttribute('fill')),"
            " t.querySelectorAll('circle.query title').length];")
        t_cm = data["trajectory"]["t_cm"]
        n_failed = sum(v is None for v in t_cm)
        assert marks[:2] == [len(t_cm) - n_failed, n_failed], page.name
        assert marks[3] == len(t_cm) - n_failed  # each point names its frame and error on hover
        assert set(marks[2]) <= set(data["trajectory"]["palette"]) and len(set(marks[2])) > 1
        curves = driver.execute_script(
            "const c = document.querySelector('figure[data-plot=cdf] svg');"
            "return [c.querySelectorAll('polyline.curve').length, c.querySelectorAll('circle.median').length,"
            " c.querySelector('polyline.curve').getAttribute('points').split(' ').length];")
        steps = len(data["cdf"]["panels"][0]["x"])
        assert curves[:2] == [2, 2] and curves[2] == 3 * steps - 1, page.name
        drawn += 1
    assert drawn >= 3


def test_sortable_table_reorders_on_header_click(driver, site):
    _open(driver, site / "run-1.html")
    column = 3  # t error (cm), after the frame, which of worst/median/best it shows, and its image

    def keys():
        return driver.execute_script("return Array.from(document.querySelectorAll('#queries tbody tr'))"
                                     f".map(r => r.cells[{column}].dataset.sort);")

    def frames():
        return driver.execute_script(
            "return Array.from(document.querySelectorAll('#queries tbody tr')).map(r => r.cells[0].textContent);")

    original = frames()
    header = driver.find_elements("css selector", "#queries thead th")[column]
    header.find_element("css selector", "button").click()
    up = [float(k) for k in keys()]
    assert up == sorted(up) and header.get_attribute("aria-sort") == "ascending"
    assert frames() != original  # the rows moved
    assert up[-1] == float("inf")  # failed queries sort last
    header.find_element("css selector", "button").click()
    down = [float(k) for k in keys()]
    assert down == sorted(down, reverse=True) and header.get_attribute("aria-sort") == "descending"
    assert not _console_errors(driver)


def test_filter_hides_rows(driver, site):
    _open(driver, site / "scene-synthetic-outdoor.html")
    box = driver.find_element("css selector", "input[data-filter='scene-methods']")
    box.send_keys("quantile")
    shown = driver.execute_script(
        "return Array.from(document.querySelectorAll('#scene-methods tbody tr')).filter(r => !r.hidden)"
        ".map(r => Array.from(r.cells[0].childNodes).filter(n => n.nodeType === Node.TEXT_NODE)"
        ".map(n => n.textContent).join('').trim());")  # the name, without the row's "profile ..." note
    assert shown == [f"quantile-q0.{q}" for q in range(3, 8)]


def test_measured_cell_links_to_its_run_page(driver, site):
    _open(driver, site / "table-cambridge.html")
    cell = driver.find_element("css selector", "tbody.measured td.measured a")
    title = cell.find_element("xpath", "..").get_attribute("title")
    method, scene = re.match(r"(\S+) on (\S+) \(", title).groups()
    cell.click()
    assert re.search(r"/run-\d+\.html$", driver.current_url)
    heading = driver.find_element("css selector", "h1").text
    assert method in heading and scene in heading
    assert not _console_errors(driver)


def test_measured_rows_only_toggle(driver, site):
    _open(driver, site / "table-cambridge.html")
    reported = "return Array.from(document.querySelectorAll('tbody.reported tr')).filter(r => r.offsetParent).length;"
    assert driver.execute_script(reported) > 10
    driver.find_element("css selector", "input[data-toggle='paper-cambridge-1']").click()
    assert driver.execute_script(reported) == 0
    assert driver.execute_script("return document.querySelectorAll('tbody.measured tr').length;") > 4


def test_regression_rows_are_highlighted_on_the_compare_page(driver, site):
    _open(driver, site / "compare.html")
    bad = driver.find_elements("css selector", "tr.regression")
    ok = driver.find_elements("css selector", "tr.verdict-ok")
    assert bad and ok
    colour = "return getComputedStyle(arguments[0].cells[1]).backgroundColor;"
    bad_bg, ok_bg = driver.execute_script(colour, bad[0]), driver.execute_script(colour, ok[0])
    assert bad_bg != ok_bg
    r, g, b = (int(v) for v in re.findall(r"\d+", bad_bg)[:3])
    assert r > g and r > b  # reddish
    assert "egfs" in bad[0].text
    # "changes only" hides the rows that are fine
    driver.find_element("css selector", "input[data-toggle='compare-rows']").click()
    assert not ok[0].is_displayed() and bad[0].is_displayed()


def test_print_hides_navigation(driver, site):
    _open(driver, site / "index.html")
    driver.execute_cdp_cmd("Emulation.setEmulatedMedia", {"media": "print"})
    try:
        nav = driver.execute_script("return getComputedStyle(document.querySelector('header.site')).display;")
        assert nav == "none"
    finally:
        driver.execute_cdp_cmd("Emulation.setEmulatedMedia", {"media": ""})


def _full_page_png(driver, path: Path) -> Path:
    size = driver.execute_script("const e = document.documentElement; return [e.scrollWidth, e.scrollHeight];")
    width, height = max(WIDTH, int(size[0])), min(int(size[1]), 16000)
    shot = driver.execute_cdp_cmd("Page.captureScreenshot", {
        "format": "png", "captureBeyondViewport": True,
        "clip": {"x": 0, "y": 0, "width": width, "height": height, "scale": 1}})
    path.write_bytes(base64.b64decode(shot["data"]))
    return path


def test_screenshots_of_the_main_pages(driver, site, tmp_path_factory):
    folder = tmp_path_factory.mktemp("screenshots")
    egfs_run = next(p for p in sorted(site.glob("run-*.html")) if "EGFS masks" in p.read_text())
    written = []
    for name in (*MAIN_PAGES, egfs_run.name):
        _open(driver, site / name)
        png = _full_page_png(driver, folder / f"{Path(name).stem}.png")
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
        written.append(png)
    print(f"\nscreenshots of the report: {folder}")
    keep = os.environ.get("SCRBENCH_REPORT_SCREENSHOTS")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        for png in written:
            shutil.copyfile(png, Path(keep) / png.name)


#: Headers that hold a page's key figures: a median and the 5cm/5deg recall of every method table.
KEY_HEADERS = ("median t (cm)", "median r (°)", "5cm/5deg (%)", "5cm/5° (%)")


def test_key_columns_are_visible_at_1280x800_without_scrolling_the_page(driver, site):
    """At 1280 x 800 no page scrolls sideways (a wide table scrolls inside its box, its row names
    sticky), and on the overview and every scene page the median and 5cm/5deg columns of each method
    table lie inside the window as the page opens; paper tables fit or scroll within their box."""
    driver.set_window_size(1280, 800)
    try:
        width = driver.execute_script("return window.innerWidth;")
        pages = ["index.html", *sorted(p.name for p in site.glob("scene-*.html")),
                 *sorted(p.name for p in site.glob("table-*.html"))]
        for name in pages:
            _open(driver, site / name)
            page_width = driver.execute_script("return document.documentElement.scrollWidth;")
            assert page_width <= width, f"{name}: the page is {page_width} px wide at a {width} px window"
            boxes = driver.execute_script(
                "return Array.from(document.querySelectorAll('table')).map(t => [t.id, "
                "t.parentElement.classList.contains('scroll')]);")
            assert all(in_box for _, in_box in boxes), f"{name}: a table outside a scrolling box: {boxes}"
            if not name.startswith(("index", "scene-")):
                continue
            cells = driver.execute_script(
                "const keys = arguments[0];"
                "return Array.from(document.querySelectorAll('table.sticky-names thead th'))"
                ".filter(th => keys.includes(th.textContent.trim()))"
                ".map(th => { const r = th.getBoundingClientRect();"
                " return [th.textContent.trim(), r.left, r.right]; });",
                list(KEY_HEADERS))
            assert {c[0] for c in cells} >= {"median t (cm)", "median r (°)"}, f"{name}: {cells}"
            assert any(c[0].startswith("5cm/5") for c in cells), f"{name}: no 5cm/5deg column: {cells}"
            for header, left, right in cells:
                assert left >= 0 and right <= width, f"{name}: column {header!r} at {left:.0f}-{right:.0f} px"
        # a wide table scrolled inside its box keeps its names in view
        _open(driver, site / "index.html")
        left = driver.execute_script(
            "const box = document.querySelector('#runs').parentElement; box.scrollLeft = 400;"
            "return document.querySelector('#runs tbody th[scope=row]').getBoundingClientRect().left"
            " - box.getBoundingClientRect().left;")
        assert abs(left) < 2, f"the run column scrolled away ({left:.0f} px)"
    finally:
        driver.set_window_size(WIDTH, HEIGHT)


def test_paper_tables_and_the_compare_page_fit_1280_px_without_scrolling(driver, site):
    """Issue 37 item 9: at a 1,280 px window the paper-table pages (their measured blocks) and the compare
    page (its basis, in each row's collapsible details) fit their box: nothing to scroll sideways, no
    column clipped; a row's details open on a click."""
    driver.set_window_size(1280, 800)
    try:
        for name in ["compare.html", *sorted(p.name for p in site.glob("table-*.html"))]:
            _open(driver, site / name)
            boxes = driver.execute_script(
                "return Array.from(document.querySelectorAll('div.scroll')).map(b => "
                "[b.firstElementChild.id, b.clientWidth, b.scrollWidth]);")
            assert boxes, name
            for table, shown, needed in boxes:
                assert needed <= shown, f"{name}: table {table} needs {needed} px, its box is {shown} px"
        _open(driver, site / "compare.html")
        opened = driver.execute_script(
            "const d = document.querySelector('td.details details'); d.querySelector('summary').click();"
            "return [d.open, d.textContent.includes('basis')];")
        assert opened == [True, True]
    finally:
        driver.set_window_size(WIDTH, HEIGHT)


@pytest.fixture(scope="module")
def paged_site(tmp_path_factory) -> Path:
    """A report of 8 runs whose run list shows 3 rows a page."""
    from scrbench.benchmark.perf.fixtures import synthetic_store
    from scrbench.benchmark.presentation.report import site as site_module

    root = tmp_path_factory.mktemp("paged-report")
    store = synthetic_store(root / "s.sqlite", 8, 20, n_scenes=1)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(site_module, "RUNS_PAGE_SIZE", 3)
        write_html_report(store.path, root / "site")
    return root / "site"


def _shown_runs(driver) -> list[str]:
    return driver.execute_script("return Array.from(document.querySelectorAll('#runs tbody tr'))"
                                 ".filter(r => !r.hidden).map(r => r.cells[0].textContent.trim());")


def test_run_list_pages_and_filters_client_side(driver, paged_site):
    _open(driver, paged_site / "index.html")
    everything = driver.execute_script("return Array.from(document.querySelectorAll('#runs tbody tr'))"
                                       ".map(r => r.cells[0].textContent.trim());")
    assert len(everything) == 8
    status = driver.find_element("css selector", ".pager .pager-status")
    assert _shown_runs(driver) == everything[:3] and status.text == "rows 1–3 of 8, page 1 of 3"
    prev, nxt = (driver.find_element("css selector", f".pager .pager-{d}") for d in ("prev", "next"))
    assert not prev.is_enabled()
    nxt.click()
    assert _shown_runs(driver) == everything[3:6] and status.text == "rows 4–6 of 8, page 2 of 3"
    nxt.click()
    assert _shown_runs(driver) == everything[6:] and not nxt.is_enabled()
    # a filter pages over the matching rows, from the first page
    box = driver.find_element("css selector", "input[data-filter='runs']")
    box.send_keys("egfs")  # egfs and egfs-dual: 4 of the 8 runs
    shown = _shown_runs(driver)
    assert len(shown) == 3 and status.text == "rows 1–3 of 4 matching (8 in all), page 1 of 2"
    nxt.click()
    assert len(_shown_runs(driver)) == 1
    box.clear()
    box.send_keys(" ")  # an empty query: every row again, from page 1
    assert _shown_runs(driver) == everything[:3]
    # sorting reorders the whole list and shows its first page
    header = driver.find_element("css selector", "#runs thead th:first-child button")
    header.click()
    header.click()  # descending run ids
    assert _shown_runs(driver) == sorted(everything, key=int, reverse=True)[:3]
    assert not _console_errors(driver)
