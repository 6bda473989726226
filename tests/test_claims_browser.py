"""The report's claims page in headless Chromium (``tests/test_report_browser.py``'s driver): it shows each
claim's own words and fits a 1,280 px window, its details collapsed until opened."""

from __future__ import annotations

import pytest
from helpers.store import make_results, make_run
from test_report_browser import driver  # noqa: F401  (the module's fixture: one browser for these tests)

from scrbench.benchmark.presentation.report import write_html_report
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.metrics import summarize

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def claims_site(tmp_path_factory):
    root = tmp_path_factory.mktemp("claims-site")
    with ResultStore(root / "s.sqlite") as store:
        for scene in ("synthetic_outdoor", "synthetic_indoor"):
            for method, noise, size in (("ace", 0.5, 4.0), ("egfs", 0.05, 4.5), ("ace-quad", 0.05, 16.0),
                                        ("egfs-dual", 0.06, 9.0)):
                for seed in range(2):
                    res = make_results(30, seed=seed, t_noise_m=noise, r_noise_deg=noise * 20, n_failed=0)
                    store.record(make_run(method, scene, seed, suite="claims", model_bytes=int(size * 2**20)), res,
                                 summarize(*res.errors(), res.seconds))
    write_html_report(root / "s.sqlite", root / "site")
    return root / "site"


def test_the_claims_page_shows_the_claims_words_and_fits_1280_px(driver, claims_site):  # noqa: F811
    driver.set_window_size(1280, 800)
    try:
        driver.get((claims_site / "claims.html").resolve().as_uri())
        width = driver.execute_script("return window.innerWidth;")
        page = driver.execute_script("return document.documentElement.scrollWidth;")
        assert page <= width, f"claims.html is {page} px wide at a {width} px window"
        table = driver.execute_script("const t = document.querySelector('table.claims'); "
                                      "return [t.getBoundingClientRect().right, t.parentElement.scrollWidth, "
                                      "t.parentElement.clientWidth];")
        assert table[0] <= width and table[1] <= table[2], f"the claims table overflows: {table}"
        text = driver.execute_script("return document.querySelector('table.claims .claim-text').innerText;")
        assert text.startswith("EGFS beats ACE on the average median translation error")
        closed = driver.execute_script("const d = document.querySelector('tr.claim-more details');"
                                       "return [d.open, d.querySelector('table').checkVisibility(),"
                                       " d.closest('tr').getBoundingClientRect().height];")
        assert closed[:2] == [False, False] and closed[2] < 160, f"details shown before they are opened: {closed}"
        driver.execute_script("document.querySelectorAll('tr.claim-more details').forEach(d => d.open = true);")
        page = driver.execute_script("return document.documentElement.scrollWidth;")
        assert page <= width, f"with every details open the page is {page} px wide"
    finally:
        driver.set_window_size(1366, 900)
