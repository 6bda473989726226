"""Claims as data (``benchmark/presentation/claims.py``, ``scrbench claims``): the shipped findings are valid, a bad
claims file is one line naming the file, the claim and the problem, and the verdicts follow the
intervals of the bootstrap ``compare`` uses."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from helpers.store import make_results, make_run

from scrbench.benchmark.cli import main
from scrbench.benchmark.presentation.claims import (
    KINDS,
    ROW_KEYS,
    VERDICTS,
    default_claims_path,
    judge_store,
    known_figures,
    load_claims,
)
from scrbench.benchmark.results.compare import load_side
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.bootstrap import query_difference, stream_seed
from scrbench.benchmark.scoring.metrics import summarize
from scrbench.errors import DataError

METHODS = {"ace", "egfs", "ace-quad", "egfs-dual", "quantile-q0.5"}


def _store(path, runs, suite="claims"):
    """``runs``: (method, scene, seed, t_noise_m, size_mib) -> a store of those runs, 40 queries each, the
    queries' errors drawn from the noise (same frame names everywhere, so pairs are paired)."""
    with ResultStore(path) as store:
        for method, scene, seed, noise, size in runs:
            res = make_results(40, seed=seed, t_noise_m=noise, r_noise_deg=noise * 20, n_failed=0)
            dataset = "synthetic"
            store.record(make_run(method, scene, seed, suite=suite, dataset=dataset, model_bytes=int(size * 2**20)),
                         res, summarize(*res.errors(), res.seconds))
    return path


def _claims_file(tmp_path, body: str, name="c.toml"):
    path = tmp_path / name
    path.write_text(body)
    return path


BETTER = """
[[claim]]
id = "egfs-beats-ace"
source = "test"
text = "EGFS beats ACE"
kind = "better"
a = "egfs"
b = "ace"
figure = "median_t_cm"
over = "each"
"""


def _rows(result):
    return {(r["id"], r["scope"]): r for r in result.to_records()}


# -- the shipped claims --------------------------------------------------------------------------------


def test_the_papers_claims_are_valid_and_cover_every_table():
    from scrbench.methods.registry import available_methods

    claims = load_claims(methods=available_methods())  # raises on any unknown method, figure or kind
    assert len(claims) >= 20
    assert len({c.id for c in claims}) == len(claims)
    assert all(c.source and c.text for c in claims)
    sources = " ".join(c.source for c in claims)
    for table in ("Table 1", "Table 2", "Table 3", "Table 4", "Table 5"):
        assert table in sources
    assert {c.kind for c in claims} == set(KINDS)
    by_id = {c.id: c for c in claims}
    assert by_id["t1-egfs-beats-ace-t"].pairs() == [("egfs", "ace")]
    quantiles = by_id["t3-egfs-masks-beat-quantiles-cambridge"].others
    assert set(quantiles) == {f"quantile-q0.{k}" for k in range(3, 8)}
    assert len(by_id["t5-tau-insensitive-cambridge-t"].pairs()) == 6
    assert default_claims_path().name == "claims.toml"


# -- bad input ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("change, problem", [
    (('a = "egfs"', 'a = "egfz"'), "unknown method(s) egfz"),
    (('figure = "median_t_cm"', 'figure = "median_cm"'), "unknown figure 'median_cm'"),
    (('kind = "better"', 'kind = "beats"'), "unknown kind 'beats'"),
    (('over = "each"', 'over = "each"\nmargin = 0.1'), "takes no margin"),
    (('over = "each"', 'over = "sometimes"'), "over must be each, average or a list"),
    (('b = "ace"', 'b = "egfs"'), "a method is named twice"),
    (('b = "ace"', 'others = ["ace"]'), "takes a and b, not others"),
])
def test_a_bad_claim_is_one_line_naming_file_claim_and_problem(tmp_path, change, problem):
    path = _claims_file(tmp_path, BETTER.replace(*change))
    with pytest.raises(DataError) as err:
        load_claims([path], methods=METHODS)
    message = str(err.value)
    assert "\n" not in message
    assert str(path) in message and "'egfs-beats-ace'" in message and problem in message


def test_duplicate_ids_and_non_toml_files_are_refused(tmp_path):
    twice = _claims_file(tmp_path, BETTER + BETTER)
    with pytest.raises(DataError, match=r"c\.toml: claim 'egfs-beats-ace': duplicate id"):
        load_claims([twice], methods=METHODS)
    other = _claims_file(tmp_path, BETTER, "d.toml")
    with pytest.raises(DataError, match=r"d\.toml: claim 'egfs-beats-ace': duplicate id \(already in .*c\.toml\)"):
        load_claims([_claims_file(tmp_path, BETTER), other], methods=METHODS)
    broken = _claims_file(tmp_path, "[[claim]\nid = 1", "broken.toml")
    with pytest.raises(DataError, match=r"broken\.toml: not a TOML claims file"):
        load_claims([broken], methods=METHODS)
    empty = _claims_file(tmp_path, "title = 'x'\n", "empty.toml")
    with pytest.raises(DataError, match="unknown top-level key"):
        load_claims([empty], methods=METHODS)


def test_the_command_refuses_a_bad_file_before_reading_any_store(tmp_path, capsys):
    bad = _claims_file(tmp_path, BETTER.replace('kind = "better"', 'kind = "beats"'))
    assert main(["claims", str(bad), "--store", str(tmp_path / "absent.sqlite")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(bad) in err and "egfs-beats-ace" in err and "unknown kind" in err


def test_every_figure_a_claim_may_name_has_a_direction():
    figures = known_figures()
    assert {"median_t_cm", "median_r_deg", "recall_5cm_5deg_pct", "size_mib", "mapping_s"} <= set(figures)


# -- verdicts ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def judged_store(tmp_path_factory):
    """egfs far better than ace outdoors and indoors; ace-quad as good as egfs (same draws); egfs-dual a
    hair better than ace-quad on few queries; sizes as the paper's."""
    runs = []
    for scene in ("synthetic_outdoor", "synthetic_indoor"):
        for seed in range(3):
            runs.append(("ace", scene, 10 + seed, 0.5, 4.0))
            runs.append(("egfs", scene, 20 + seed, 0.05, 4.5))
            runs.append(("ace-quad", scene, 20 + seed, 0.05, 16.0))
            runs.append(("egfs-dual", scene, 40 + seed, 0.049, 9.0))
    return _store(tmp_path_factory.mktemp("claims") / "s.sqlite", runs)


def _judge(tmp_path, store, body, **kw):
    return judge_store(store, load_claims([_claims_file(tmp_path, body)], methods=METHODS), n_resamples=1000, **kw)


def test_verdicts_follow_the_interval(tmp_path, judged_store):
    body = BETTER + BETTER.replace("egfs-beats-ace", "ace-beats-egfs").replace('a = "egfs"', 'a = "X"') \
        .replace('b = "ace"', 'b = "egfs"').replace('a = "X"', 'a = "ace"') + """
[[claim]]
id = "egfs-on-par-quad"
kind = "on_par"
a = "egfs"
b = "ace-quad"
figure = "median_t_cm"
over = "average"
margin = 0.5

[[claim]]
id = "dual-beats-quad"
kind = "better"
a = "egfs-dual"
b = "ace-quad"
figure = "median_t_cm"
over = ["synthetic_outdoor"]

[[claim]]
id = "ace-smaller"
kind = "better"
a = "ace"
b = "egfs"
figure = "size_mib"
"""
    result = _judge(tmp_path, judged_store, body)
    rows = _rows(result)
    assert rows[("egfs-beats-ace", "claim")]["verdict"] == "holds"
    assert rows[("egfs-beats-ace", "synthetic_outdoor")]["ci_high"] < 0
    assert rows[("ace-beats-egfs", "claim")]["verdict"] == "contradicted"
    # the same draws: no difference, and only the seeds' resampling (independent per method) spreads it
    on_par = rows[("egfs-on-par-quad", "average")]
    assert on_par["verdict"] == "holds" and on_par["diff"] == 0 and on_par["ci_low"] < 0 < on_par["ci_high"]
    assert rows[("egfs-on-par-quad", "claim")]["verdict"] == "holds"
    dual = rows[("dual-beats-quad", "claim")]
    assert dual["verdict"] == "inconclusive" and dual["ci_low"] < 0 < dual["ci_high"]
    assert "seeds per method would settle it" in dual["basis"]
    assert ("dual-beats-quad", "synthetic_indoor") not in rows  # a list of scenes judges those only
    size = rows[("ace-smaller", "synthetic_outdoor")]
    assert size["verdict"] == "holds" and size["diff"] == pytest.approx(-0.5) and size["ci_low"] == size["ci_high"]
    assert set(result.contradicted) == {"ace-beats-egfs"}


def test_json_rows_are_exactly_the_issues_and_summaries_follow_each_scene(tmp_path, judged_store, capsys):
    path = _claims_file(tmp_path, BETTER)
    assert main(["claims", str(path), "--store", str(judged_store), "--json", "--resamples", "1000"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert all(list(r) == ROW_KEYS for r in rows)
    assert [r["scope"] for r in rows] == ["synthetic_indoor", "synthetic_outdoor", "claim"]
    assert all(r["n_seeds_a"] == 3 and r["n_seeds_b"] == 3 for r in rows)
    # the interval is the bootstrap compare uses: query_difference, paired, its own stream per pair and scene
    with ResultStore(judged_store, readonly=True) as store:
        side = load_side(store, suite="claims")
    g = side.groups()
    ea, eb = side.errors_of(g[("ace", "synthetic_outdoor")]), side.errors_of(g[("egfs", "synthetic_outdoor")])
    # one bootstrap per unordered pair (ace - egfs, the names sorted); the claim egfs - ace is its negation
    diff = query_difference(eb, ea, n_resamples=1000, seed=stream_seed(0, "ace", "egfs", "synthetic_outdoor"))
    lo, hi = diff.interval("median_t_cm")
    outdoor = rows[1]
    assert diff.paired and (outdoor["ci_low"], outdoor["ci_high"]) == pytest.approx((-hi, -lo))
    assert outdoor["diff"] == pytest.approx(outdoor["a_value"] - outdoor["b_value"])


def test_one_contradicted_scene_contradicts_an_each_claim_and_strict_exits_1(tmp_path, capsys):
    runs = [("ace", "outdoor_a", s, 0.5, 4) for s in range(2)] + [("egfs", "outdoor_a", 9 + s, 0.05, 4) for s in (0, 1)]
    runs += [("ace", "outdoor_b", s, 0.05, 4) for s in (0, 1)] + [("egfs", "outdoor_b", 9 + s, 0.5, 4) for s in (0, 1)]
    store = _store(tmp_path / "s.sqlite", runs)
    path = _claims_file(tmp_path, BETTER)
    rows = _rows(judge_store(store, load_claims([path], methods=METHODS), n_resamples=1000))
    assert rows[("egfs-beats-ace", "outdoor_a")]["verdict"] == "holds"
    assert rows[("egfs-beats-ace", "outdoor_b")]["verdict"] == "contradicted"
    claim = rows[("egfs-beats-ace", "claim")]
    assert claim["verdict"] == "contradicted" and "1 holds, 1 contradicted" in claim["basis"]
    assert main(["claims", str(path), "--store", str(store), "--resamples", "1000"]) == 0
    assert "contradicted" in capsys.readouterr().out
    assert main(["claims", str(path), "--store", str(store), "--resamples", "1000", "--strict"]) == 1


def test_the_average_is_the_mean_over_scenes_of_each_side(tmp_path, judged_store):
    result = _judge(tmp_path, judged_store, BETTER.replace('over = "each"', 'over = "average"'))
    rows = _rows(result)
    scenes = [rows[("egfs-beats-ace", s)] for s in ("synthetic_indoor", "synthetic_outdoor")]
    average = rows[("egfs-beats-ace", "average")]
    assert average["a_value"] == pytest.approx(np.mean([r["a_value"] for r in scenes]))
    assert average["diff"] == pytest.approx(np.mean([r["diff"] for r in scenes]))
    # the mean of two independent scenes' samples is narrower than either scene's own interval
    widths = [r["ci_high"] - r["ci_low"] for r in scenes]
    assert average["ci_high"] - average["ci_low"] < max(widths)
    assert rows[("egfs-beats-ace", "claim")]["verdict"] == average["verdict"] == "holds"


def test_missing_methods_one_seed_and_ties_say_so(tmp_path):
    runs = [("ace", "outdoor_x", 0, 5.0, 4), ("egfs", "outdoor_x", 1, 5.0, 4)]  # one seed each, 0 % recall both
    store = _store(tmp_path / "s.sqlite", runs)
    body = BETTER + """
[[claim]]
id = "quad-beats-ace"
kind = "better"
a = "ace-quad"
b = "ace"
figure = "median_t_cm"

[[claim]]
id = "recall-tie"
kind = "better"
a = "egfs"
b = "ace"
figure = "recall_5cm_5deg_pct"
"""
    rows = _rows(_judge(tmp_path, store, body))
    assert "1 seed: query noise only" in rows[("egfs-beats-ace", "outdoor_x")]["basis"]
    missing = rows[("quad-beats-ace", "outdoor_x")]
    assert missing["verdict"] == "not run" and "ace-quad has no done run on outdoor_x" in missing["basis"]
    assert rows[("quad-beats-ace", "claim")]["verdict"] == "not run"
    tie = rows[("recall-tie", "outdoor_x")]
    assert tie["verdict"] == "inconclusive" and "a tie" in tie["basis"] and tie["diff"] == 0


def test_best_and_insensitive_are_judged_pair_by_pair(tmp_path, judged_store):
    body = """
[[claim]]
id = "egfs-best"
kind = "best"
a = "egfs"
others = ["ace", "ace-quad"]
figure = "median_t_cm"
over = "average"

[[claim]]
id = "flat"
kind = "insensitive"
group = ["egfs", "ace-quad", "ace"]
figure = "median_t_cm"
over = "average"
margin = 0.2
"""
    rows = _rows(_judge(tmp_path, judged_store, body))
    # egfs ties ace-quad (the same draws): it does not beat every other method
    best = rows[("egfs-best", "average")]
    assert best["verdict"] == "inconclusive" and best["basis"].startswith("egfs vs ace-quad (2 pairs)")
    flat = rows[("flat", "average")]
    assert flat["verdict"] == "contradicted" and "(3 pairs)" in flat["basis"] and "ace" in flat["basis"]
    assert math.isfinite(flat["ci_low"])


def test_several_suites_need_one_named(tmp_path, capsys):
    store = _store(tmp_path / "s.sqlite", [("ace", "x", 0, 0.1, 4), ("egfs", "x", 0, 0.1, 4)])
    _store(store, [("ace", "x", 0, 0.1, 4)], suite="other")
    path = _claims_file(tmp_path, BETTER)
    assert main(["claims", str(path), "--store", str(store), "--resamples", "1000"]) == 2
    assert "holds several suites (claims, other); name one with --suite" in capsys.readouterr().err
    assert main(["claims", str(path), "--store", str(store), "--suite", "claims", "--resamples", "1000"]) == 0


def test_each_suites_tables_folder_gets_the_claims_table(tmp_path, judged_store):
    import pandas as pd

    from scrbench.benchmark.presentation.tables.export import write_store_tables

    with ResultStore(judged_store, readonly=True) as store:
        results = write_store_tables(tmp_path / "tables", store)
    folder = tmp_path / "tables" / "claims"
    assert folder / "claims.csv" in results[0].written and folder / "claims.tex" in results[0].written
    table = pd.read_csv(folder / "claims.csv")
    assert len(table) > len(load_claims())  # one line per claim and scope
    first = table[(table["id"] == "t1-egfs-beats-ace-t") & (table["scope"] == "claim")].iloc[0]
    assert first["verdict"] == "holds" and first["ci_high"] < 0 and first["source"].startswith("Table 1")
    assert set(table["verdict"]) <= set(VERDICTS)
    # the ensemble claims are pre-registered descriptive: shown with their numbers, never a verdict
    shown = set(table.loc[table["verdict"] == "descriptive", "id"])
    assert "t1-dual-beats-ace-quad-t" in shown and shown <= {c.id for c in load_claims() if c.descriptive}
    tex = (folder / "claims.tex").read_text()
    assert "\\begin{tabular}" in tex and "t1-egfs-beats-ace-t" in tex and "\\textbf{holds}" in tex
    assert "& Verdict & Alone &" in tex and "p (adj.)" in tex
    assert {"verdict_unadjusted", "p_value", "p_adjusted", "tested"} <= set(table.columns)


def test_the_report_has_a_claims_page_linked_from_the_overview(tmp_path, judged_store, capsys):
    from scrbench.benchmark.presentation.report import write_html_report

    index = write_html_report(judged_store, tmp_path / "site")
    page = tmp_path / "site" / "claims.html"
    assert 'href="claims.html"' in index.read_text()
    html = page.read_text()
    assert "t1-egfs-beats-ace-t" in html and "verdict-holds" in html and "<h2" in html and ">claims<" in html
    # scrbench claims --html writes the same page on its own
    path = _claims_file(tmp_path, BETTER)
    assert main(["claims", str(path), "--store", str(judged_store), "--html", str(tmp_path / "alone"),
                 "--resamples", "1000"]) == 0
    alone = (tmp_path / "alone" / "claims.html").read_text()
    assert "egfs-beats-ace" in alone and "t1-egfs-beats-ace-t" not in alone and path.name in alone


def test_scenes_narrow_what_is_judged(tmp_path, judged_store, capsys):
    """A scene where only some of a claim's methods ran makes the claim `not run`; --scenes judges the
    others alone (docs/fidelity.md judges the generated scenes without kitti_seq1's partial runs)."""
    everywhere = _rows(_judge(tmp_path, judged_store, BETTER))
    assert {("egfs-beats-ace", "synthetic_outdoor"), ("egfs-beats-ace", "synthetic_indoor")} <= set(everywhere)
    outdoor = _rows(_judge(tmp_path, judged_store, BETTER, scenes=["synthetic_outdoor"]))
    assert ("egfs-beats-ace", "synthetic_indoor") not in outdoor
    # the same interval and verdict; the family is smaller (one scene's decision), so its adjusted p-value differs
    one, both = outdoor[("egfs-beats-ace", "synthetic_outdoor")], everywhere[("egfs-beats-ace", "synthetic_outdoor")]
    assert {**one, "p_adjusted": None} == {**both, "p_adjusted": None}
    assert one["p_adjusted"] == one["p_value"] < both["p_adjusted"]
    assert "each of 1 scene(s)" in outdoor[("egfs-beats-ace", "claim")]["basis"]
    path = _claims_file(tmp_path, BETTER)
    assert main(["claims", str(path), "--store", str(judged_store), "--scenes", "synthetic_indoor", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["scope"] for r in rows} == {"synthetic_indoor", "claim"}
    assert main(["claims", str(path), "--store", str(judged_store), "--scenes", "nowhere"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no runs of scene(s) nowhere" in err and str(judged_store) in err
    assert main(["claims", str(path), "--store", str(judged_store), "--scenes", "synthetic_indoor"]) == 0
    assert "scenes synthetic_indoor" in capsys.readouterr().out.splitlines()[0]


# -- many claims at once: p-values and the family-wise procedure (issue 34 item 6) ------------------------


def _store_extra(path, runs, suite="claims"):
    """``_store`` with each run's ``extra`` and dataset given: (method, scene, seed, noise, size, extra, dataset)."""
    with ResultStore(path) as store:
        for method, scene, seed, noise, size, extra, dataset in runs:
            res = make_results(40, seed=seed, t_noise_m=noise, r_noise_deg=noise * 20, n_failed=0)
            store.record(make_run(method, scene, seed, suite=suite, dataset=dataset, model_bytes=int(size * 2**20),
                                  extra=extra), res, summarize(*res.errors(), res.seconds))
    return path


@pytest.fixture(scope="module")
def marginal_store(tmp_path_factory):
    """Four scenes where EGFS is a little better than ACE: each interval clears 0 at 95 % with a p-value
    of 0.017-0.039 (the dependence-aware resampling's, measured), which one decision survives and four
    taken together do not under Holm."""
    runs = [(m, f"outdoor_{s}", seed, noise, 4.0) for s in "abcd" for m, seeds, noise in
            (("ace", (0, 1, 2), 0.1), ("egfs", (10, 11, 12), 0.089)) for seed in seeds]
    return _store(tmp_path_factory.mktemp("marginal") / "s.sqlite", runs)


def test_each_decision_has_a_p_value_and_holm_withdraws_what_the_family_cannot_carry(tmp_path, marginal_store):
    claims = load_claims([_claims_file(tmp_path, BETTER)], methods=METHODS)
    alone = judge_store(marginal_store, claims, n_resamples=2000, procedure="none")
    holm = judge_store(marginal_store, claims, n_resamples=2000)  # Holm is the default
    bh = judge_store(marginal_store, claims, n_resamples=2000, procedure="bh")
    scenes = [f"outdoor_{s}" for s in "abcd"]
    r_alone, r_holm, r_bh = _rows(alone), _rows(holm), _rows(bh)
    p = [r_alone[("egfs-beats-ace", s)]["p_value"] for s in scenes]
    assert all(0.001 < v < 0.05 for v in p) and holm.n_decisions == 4  # each scene of an `each` claim counts
    for s in scenes:
        row = r_alone[("egfs-beats-ace", s)]
        assert row["verdict"] == row["verdict_unadjusted"] == "holds" and row["ci_high"] < 0
        # the p-value is read off the samples the interval comes from: the same p with and without the procedure
        assert r_holm[("egfs-beats-ace", s)]["p_value"] == row["p_value"]
        h = r_holm[("egfs-beats-ace", s)]
        assert h["verdict"] == "inconclusive" and h["verdict_unadjusted"] == "holds" and h["p_adjusted"] >= 0.05
        assert "not under holm over the family" in h["basis"]
        assert r_bh[("egfs-beats-ace", s)]["verdict"] == "holds"  # BH: every one of four at p ~ 0.02 is a discovery
    ordered = sorted(p)
    assert min(r_holm[("egfs-beats-ace", s)]["p_adjusted"] for s in scenes) == pytest.approx(min(1, 4 * ordered[0]))
    assert r_holm[("egfs-beats-ace", "claim")]["verdict"] == "inconclusive"
    assert r_holm[("egfs-beats-ace", "claim")]["verdict_unadjusted"] == "holds"
    assert "Holm" in holm.rules() and "4 decisions" in holm.rules() and "claims-rules 2" in holm.rules()


def test_the_family_counts_every_judged_decision_and_nothing_else(tmp_path, judged_store):
    body = BETTER + """
[[claim]]
id = "on-average"
kind = "better"
a = "egfs"
b = "ace"
figure = "median_r_deg"
over = "average"

[[claim]]
id = "three-pairs"
kind = "best"
a = "egfs"
others = ["ace", "egfs-dual", "quantile-q0.5"]
figure = "median_t_cm"
over = "average"

[[claim]]
id = "shown-only"
descriptive = true
kind = "better"
a = "egfs-dual"
b = "ace-quad"
figure = "median_t_cm"
"""
    result = _judge(tmp_path, judged_store, body)
    rows = _rows(result)
    # egfs-beats-ace: 2 scenes; on-average: its average only (not its scenes); three-pairs: not run
    # (quantile-q0.5 ran nowhere); shown-only: descriptive, outside the family
    assert result.n_decisions == 3
    assert rows[("on-average", "synthetic_outdoor")]["p_adjusted"] is None
    average = rows[("on-average", "average")]
    assert average["p_adjusted"] == pytest.approx(3 * average["p_value"])
    shown = rows[("shown-only", "synthetic_outdoor")]
    assert shown["verdict"] == "descriptive" and shown["p_value"] is None and math.isfinite(shown["ci_low"])
    assert rows[("shown-only", "claim")]["verdict"] == "descriptive"
    assert "descriptive" not in result.contradicted


def test_p_values_agree_with_the_interval_at_their_own_level(tmp_path, judged_store):
    body = BETTER + BETTER.replace("egfs-beats-ace", "dual-quad").replace('a = "egfs"', 'a = "egfs-dual"') \
        .replace('b = "ace"', 'b = "ace-quad"')
    for r in _judge(tmp_path, judged_store, body, procedure="none").to_records():
        if r["scope"] != "claim":
            excludes = r["ci_high"] < 0 or r["ci_low"] > 0
            assert excludes == (r["p_value"] < 0.05), r


def test_an_unknown_procedure_is_one_line(tmp_path, judged_store, capsys):
    from scrbench.errors import ScrbenchError

    with pytest.raises(ScrbenchError, match="unknown multiplicity procedure 'sidak'; known: holm, bh, none"):
        _judge(tmp_path, judged_store, BETTER, procedure="sidak")
    path = _claims_file(tmp_path, BETTER)
    assert main(["claims", str(path), "--store", str(judged_store), "--adjust", "sidak"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--adjust" in err and "sidak" in err


# -- claims as the paper words them (issue 34 item 7) ---------------------------------------------------


MAGNITUDE = """
[[claim]]
id = "egfs-larger"
text = "EGFS's model is about 0.5 MB larger than ACE's"
kind = "magnitude"
a = "egfs"
b = "ace"
figure = "size_mib"
by = {by}
tolerance = {tol}
"""


def test_a_magnitude_claim_holds_near_its_size_and_is_contradicted_far_from_it(tmp_path, judged_store):
    # the store's sizes: egfs 4.5, ace 4.0 MiB (a deterministic +0.5 on every seed)
    near = _rows(_judge(tmp_path, judged_store, MAGNITUDE.format(by=0.5, tol=0.25)))
    assert near[("egfs-larger", "claim")]["verdict"] == "holds"
    assert near[("egfs-larger", "synthetic_outdoor")]["diff"] == pytest.approx(0.5)
    assert "A - B = +0.5 ± 0.25" in near[("egfs-larger", "synthetic_outdoor")]["basis"]
    # "larger" alone held on any positive difference; "by about 2" is refuted by the same +0.5
    far = _rows(_judge(tmp_path, judged_store, MAGNITUDE.format(by=2.0, tol=0.5)))
    assert far[("egfs-larger", "claim")]["verdict"] == "contradicted"
    relative = _rows(_judge(tmp_path, judged_store, MAGNITUDE.format(by=0.125, tol=0.0625) + "relative = true\n"))
    assert relative[("egfs-larger", "claim")]["verdict"] == "holds"  # 0.5 of ace's 4.0 is 12.5 %
    assert "= [0.25, 0.75]" in relative[("egfs-larger", "synthetic_outdoor")]["basis"]


NOT_BEATEN = """
[[claim]]
id = "egfs-not-beaten"
kind = "not_beaten"
a = "egfs"
others = ["ace-quad", "ace"]
figure = "median_t_cm"
over = "average"
margin = 0.2
"""


def test_not_beaten_holds_on_a_tie_where_best_cannot(tmp_path, judged_store):
    """egfs and ace-quad ran the same draws: no difference. `best` (beats every other) stays inconclusive on
    that tie; `not_beaten` (no other is ahead by more than the margin) holds."""
    rows = _rows(_judge(tmp_path, judged_store, NOT_BEATEN))
    assert rows[("egfs-not-beaten", "claim")]["verdict"] == "holds"
    best = _rows(_judge(tmp_path, judged_store, NOT_BEATEN.replace('"not_beaten"', '"best"')
                        .replace("margin = 0.2\n", "")))
    assert best[("egfs-not-beaten", "claim")]["verdict"] == "inconclusive"
    # ace is beaten by everyone: "ace is not beaten" is contradicted
    beaten = NOT_BEATEN.replace('a = "egfs"', 'a = "ace"').replace('others = ["ace-quad", "ace"]',
                                                                   'others = ["egfs", "ace-quad"]')
    assert _rows(_judge(tmp_path, judged_store, beaten))[("egfs-not-beaten", "claim")]["verdict"] == "contradicted"


def test_the_each_summary_shows_the_deciding_scene_not_the_first(tmp_path):
    """Two scenes where EGFS beats ACE, by far on the first (alphabetically) and narrowly on the second: the
    claim's row repeats the narrow one, the scene closest to failing."""
    runs = [("ace", "a_far", s, 0.5, 4) for s in range(3)] + [("egfs", "a_far", 10 + s, 0.05, 4) for s in range(3)]
    runs += [("ace", "b_near", s, 0.1, 4) for s in range(3)] + [("egfs", "b_near", 10 + s, 0.075, 4) for s in range(3)]
    store = _store(tmp_path / "s.sqlite", runs)
    rows = _rows(_judge(tmp_path, store, BETTER, procedure="none"))
    assert rows[("egfs-beats-ace", "a_far")]["verdict"] == rows[("egfs-beats-ace", "b_near")]["verdict"] == "holds"
    claim = rows[("egfs-beats-ace", "claim")]
    near = rows[("egfs-beats-ace", "b_near")]
    assert (claim["ci_low"], claim["ci_high"], claim["diff"]) == (near["ci_low"], near["ci_high"], near["diff"])
    assert "decided by b_near" in claim["basis"]


# -- runs out of their regime, descriptive claims (issue 35) ----------------------------------------------


def test_runs_out_of_regime_make_a_claim_unconverged_unless_allowed(tmp_path):
    failed = {"regime": {"ok": False, "failed": ["inside_clamp_mid"], "note": "underfit"}}
    unknown = {"regime": {"ok": None, "failed": [], "note": "imported"}}
    fine = {"regime": {"ok": True, "failed": []}}
    runs = [("ace", "outdoor_a", s, 0.5, 4, fine, "synthetic") for s in range(2)]
    runs += [("egfs", "outdoor_a", 10, 0.05, 4, failed, "synthetic"), ("egfs", "outdoor_a", 11, 0.05, 4, fine,
                                                                        "synthetic")]
    runs += [("ace", "outdoor_b", s, 0.5, 4, unknown, "synthetic") for s in range(2)]
    runs += [("egfs", "outdoor_b", 10 + s, 0.05, 4, {}, "synthetic") for s in range(2)]  # no regime key: unknown
    store = _store_extra(tmp_path / "s.sqlite", runs)
    result = _judge(tmp_path, store, BETTER)
    rows = _rows(result)
    bad = rows[("egfs-beats-ace", "outdoor_a")]
    assert bad["verdict"] == "unconverged" and "egfs on outdoor_a seed 10 failed inside_clamp_mid" in bad["basis"]
    assert bad["p_adjusted"] is None and math.isfinite(bad["diff"])  # shown, outside the family
    assert rows[("egfs-beats-ace", "outdoor_b")]["verdict"] == "holds"
    assert "regime unknown" in rows[("egfs-beats-ace", "outdoor_b")]["basis"]
    assert rows[("egfs-beats-ace", "claim")]["verdict"] == "unconverged" and result.n_decisions == 1
    allowed = _rows(_judge(tmp_path, store, BETTER, allow_unconverged=True))
    assert allowed[("egfs-beats-ace", "outdoor_a")]["verdict"] == "holds"
    assert "out of regime, judged (--allow-unconverged)" in allowed[("egfs-beats-ace", "outdoor_a")]["basis"]
    assert allowed[("egfs-beats-ace", "claim")]["verdict"] == "holds"


def test_the_papers_claims_judge_table_4_against_ace_and_preregister_the_unsettleable():
    claims = {c.id: c for c in load_claims()}
    against_ace = [c for c in claims.values() if c.source.startswith("Table 4") and "ace" in c.methods]
    assert {c.id for c in against_ace} >= {"t4-masks-alone-beat-ace-cambridge", "t4-confidence-alone-beats-ace-indoor6",
                                           "t4-both-beat-every-row-cambridge"}
    assert "ace" in claims["t4-both-beat-every-row-indoor6"].others
    descriptive = {c.id for c in claims.values() if c.descriptive}
    ensembles_or_tau = {c.id for c in claims.values() if c.figure != "size_mib"
                        and any(m in ("ace-quad", "egfs-dual") or "tau" in m for m in c.methods)}
    assert descriptive == ensembles_or_tau
    assert claims["t5-tau10-not-beaten-indoor6"].kind == "not_beaten"
    size = claims["t1-egfs-larger-than-ace"]
    assert size.kind == "magnitude" and size.relative and (size.by, size.tolerance) == (0.125, 0.0625)
    assert all(c.margin in (None, 0.1) for c in claims.values())  # one rule: compare's tolerances


# -- rows missing, the ground truth a claim names, hostile text (issue 33 items 4, 9) ----------------------


def test_a_claim_on_runs_whose_query_rows_are_gone_says_so(tmp_path):
    import sqlite3

    runs = [("ace", "outdoor_a", s, 0.5, 4) for s in range(2)] + [("egfs", "outdoor_a", 10 + s, 0.05, 4) for s in
                                                                 range(2)]
    store = _store(tmp_path / "s.sqlite", runs)
    with sqlite3.connect(store) as db:
        db.execute("DELETE FROM queries WHERE run_id = (SELECT MIN(id) FROM runs WHERE method = 'egfs')")
    rows = _rows(_judge(tmp_path, store, BETTER))
    row = rows[("egfs-beats-ace", "outdoor_a")]
    assert row["verdict"] == "rows missing" and row["ci_low"] is None
    assert "per-query rows missing from the store for egfs seed 10" in row["basis"] and "0 of 40 rows" in row["basis"]
    assert rows[("egfs-beats-ace", "claim")]["verdict"] == "rows missing"


def test_a_claim_names_the_ground_truth_and_the_output_says_which_scene_was_judged(tmp_path):
    sfm = {"gt_source": "SfM"}
    runs = [(m, "stairs-sfm", seed, noise, 4, sfm, "7scenes") for m, noise, seeds in
            (("ace", 0.5, (0, 1)), ("egfs", 0.05, (10, 11))) for seed in seeds]
    store = _store_extra(tmp_path / "s.sqlite", runs)
    named = BETTER.replace('over = "each"', 'over = ["stairs"]')
    bare = _rows(_judge(tmp_path, store, named))
    assert bare[("egfs-beats-ace", "stairs")]["verdict"] == "not run"
    assert "it holds stairs-sfm: name the ground truth" in bare[("egfs-beats-ace", "stairs")]["basis"]
    rows = _rows(_judge(tmp_path, store, named + 'gt = "sfm"\n'))
    judged = rows[("egfs-beats-ace", "stairs-sfm")]
    assert judged["verdict"] == "holds"
    assert "stairs judged as stored scene stairs-sfm (SfM ground truth)" in judged["basis"]
    assert rows[("egfs-beats-ace", "claim")]["verdict"] == "holds"
    # under the other ground truth there is no such scene
    other = _rows(_judge(tmp_path, store, named + 'gt = "dslam"\n'))
    assert other[("egfs-beats-ace", "claim")]["verdict"] == "not run"


@pytest.mark.parametrize("bad_id", ["egfs\x1b[31m", "egfs\u202ereversed", "egfs\u2066x", "egfs\x00", "two words",
                                    "egfs\u200bzero-width"])
def test_claim_ids_refuse_control_ansi_and_bidi_characters(tmp_path, bad_id):
    escaped = bad_id.encode("unicode_escape").decode().replace("\\x", "\\u00")  # TOML spells them \\uXXXX
    path = _claims_file(tmp_path, BETTER.replace('id = "egfs-beats-ace"', f'id = "{escaped}"'))
    with pytest.raises(DataError) as err:
        load_claims([path], methods=METHODS)
    message = str(err.value)
    assert "\n" not in message and "claim #1: id must be" in message and "\x1b" not in message


def test_markdown_on_stdout_is_escaped(tmp_path, judged_store, capsys):
    hostile = BETTER.replace('text = "EGFS beats ACE"',
                             'text = "<img src=x onerror=alert(1)> | *bold* [a](b) \\u001b[2J \\u202e"')
    path = _claims_file(tmp_path, hostile)
    assert main(["claims", str(path), "--store", str(judged_store), "--resamples", "1000"]) == 0
    out = capsys.readouterr().out
    import re

    assert not re.search(r"(?<!\\)[<>]", out.split("| claim | scope |")[0].split("| claim | tests |")[1])
    assert "\\<img src=x onerror=alert(1)\\>" in out and "\\| \\*bold\\* \\[a\\](b)" in out
    assert "\x1b" not in out and "\u202e" not in out
    assert "synthetic_outdoor" in out  # an underscore inside a word is left as it is


@pytest.mark.parametrize("changes, problem", [
    ([('over = "each"', 'over = "each"\nmargin = nan')], "margin must be a finite number >= 0, got nan"),
    ([('kind = "better"', 'kind = "on_par"\nmargin = -0.1')], "margin must be a finite number >= 0, got -0.1"),
    ([('kind = "better"', 'kind = "magnitude"\nby = 0.5\ntolerance = -1')], "tolerance must be a finite number >= 0"),
    ([('kind = "better"', 'kind = "magnitude"\nby = nan\ntolerance = 1')], "by must be a finite number, got nan"),
    ([('kind = "better"', 'kind = "magnitude"\nby = 0.5')], "a magnitude claim needs by"),
    ([('kind = "better"', 'kind = "better"\ntolerance = 1')], "a better claim takes no tolerance"),
    ([('kind = "better"', 'kind = "magnitude"\nby = 1\ntolerance = 1\nrelative = true'),
      ('figure = "median_t_cm"', 'figure = "recall_5cm_5deg_pct"')],
     "a relative magnitude cannot apply to recall_5cm_5deg_pct"),
    ([('over = "each"', 'over = "each"\ngt = "colmap"')], "unknown gt 'colmap'; known: sfm, dslam"),
    ([('over = "each"', 'over = "each"\ndescriptive = "yes"')], "descriptive must be true or false"),
])
def test_bad_margins_tolerances_and_kinds_are_one_line(tmp_path, changes, problem):
    body = BETTER
    for change in changes:
        body = body.replace(*change)
    path = _claims_file(tmp_path, body)
    with pytest.raises(DataError) as err:
        load_claims([path], methods=METHODS)
    message = str(err.value)
    assert "\n" not in message and str(path) in message and "'egfs-beats-ace'" in message and problem in message


# -- what the output names (issue 37 item 6, issue 34 item 12) --------------------------------------------


def test_the_output_names_methods_figure_threshold_text_and_rules(tmp_path, judged_store, capsys):
    body = BETTER.replace('figure = "median_t_cm"', 'figure = "recall_5cm_5deg_pct"')
    path = _claims_file(tmp_path, body)
    assert main(["claims", str(path), "--store", str(judged_store), "--resamples", "1000"]) == 0
    out = capsys.readouterr().out
    assert "egfs better than ace on recall at 5cm_5deg (queries under 5 cm and 5 deg, %, higher is better)" in out
    assert "| EGFS beats ACE | test |" in out
    assert "claims-rules 2 (scrbench " in out and "Holm" in out
    assert "| verdict (Holm) | unadjusted |" in out
    assert main(["claims", str(path), "--store", str(judged_store), "--resamples", "1000", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert all({"verdict_unadjusted", "p_value", "p_adjusted"} <= set(r) for r in rows)


def test_the_claims_page_shows_a_hostile_text_as_written_without_hidden_characters(tmp_path, judged_store):
    hostile = BETTER.replace('text = "EGFS beats ACE"', 'text = "<script>alert(1)</script> \\u202eevil \\u001b[2J"')
    path = _claims_file(tmp_path, hostile)
    assert main(["claims", str(path), "--store", str(judged_store), "--html", str(tmp_path / "site"),
                 "--resamples", "1000"]) == 0
    page = (tmp_path / "site" / "claims.html").read_text()
    assert "<script>alert(1)" not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "\u202e" not in page and "\x1b" not in page and "\ufffdevil" in page
    assert 'class="claim-text"' in page and "tests: egfs better than ace on median translation error" in page


def test_a_recall_claim_says_when_the_suites_tables_show_another_threshold(tmp_path):
    demo = {"indoor_recall": "50cm_5deg"}
    runs = [(m, "synthetic_indoor", seed, noise, 4, demo, "synthetic") for m, noise, seeds in
            (("ace", 0.5, (0, 1)), ("egfs", 0.05, (10, 11))) for seed in seeds]
    store = _store_extra(tmp_path / "s.sqlite", runs)
    recall = BETTER.replace('figure = "median_t_cm"', 'figure = "recall_5cm_5deg_pct"')
    row = _rows(_judge(tmp_path, store, recall))[("egfs-beats-ace", "synthetic_indoor")]
    assert "the suite's tables show recall at 50cm_5deg here; this claim is on recall_5cm_5deg_pct" in row["basis"]
    same = BETTER.replace('figure = "median_t_cm"', 'figure = "recall_50cm_5deg_pct"')
    assert "tables show" not in _rows(_judge(tmp_path, store, same))[("egfs-beats-ace", "synthetic_indoor")]["basis"]


def test_a_pair_withdrawn_by_holm_does_not_hide_the_seeds_another_pair_needs(tmp_path):
    """A `best` scope with one pair decisive only at its own level (withdrawn by Holm) and one inconclusive
    pair: the scope says how many seeds the inconclusive pair needs, and that the other was withdrawn."""
    runs = [(m, f"outdoor_{s}", seed, noise, 4.0) for s in "abcd" for m, seeds, noise in
            (("ace", (0, 1, 2), 0.1), ("egfs", (10, 11, 12), 0.088), ("egfs-dual", (20, 21, 22), 0.0875))
            for seed in seeds]
    store = _store(tmp_path / "s.sqlite", runs)
    body = BETTER.replace('kind = "better"', 'kind = "best"').replace('b = "ace"', 'others = ["ace", "egfs-dual"]')
    alone = _rows(_judge(tmp_path, store, body, procedure="none"))
    rows = _rows(_judge(tmp_path, store, body))
    checked = 0
    for s in "abcd":
        own, holm = alone[("egfs-beats-ace", f"outdoor_{s}")], rows[("egfs-beats-ace", f"outdoor_{s}")]
        if own["verdict"] != "inconclusive" or "seeds per method would settle it" not in own["basis"]:
            continue
        assert holm["verdict"] == "inconclusive"
        assert "seeds per method would settle it" in holm["basis"]
        assert "1 other pair(s) decisive at their own level, not under holm" in holm["basis"]
        checked += 1
    assert checked


def test_a_pair_on_too_few_blocks_is_inconclusive_whatever_its_interval(tmp_path):
    """Eight queries are too few resampling units (docs/scoring.md, "Intervals on video"): the claims'
    verdict rule gets the pair's units from its resampling and says "too few blocks", however far apart
    the two methods' errors lie; with 40 queries the same gap holds."""
    def store(n, name):
        with ResultStore(tmp_path / name) as db:
            for method, noise in (("egfs", 0.01), ("ace", 1.0)):
                for seed in range(3):
                    res = make_results(n, seed=seed, t_noise_m=noise, r_noise_deg=noise * 20, n_failed=0)
                    db.record(make_run(method, "synthetic_outdoor", seed, suite="claims", dataset="synthetic"),
                              res, summarize(*res.errors(), res.seconds))
        return tmp_path / name

    few = _rows(_judge(tmp_path, store(8, "few.sqlite"), BETTER))[("egfs-beats-ace", "synthetic_outdoor")]
    assert few["verdict"] == "inconclusive" and "too few blocks" in few["basis"]
    many = _rows(_judge(tmp_path, store(40, "many.sqlite"), BETTER))[("egfs-beats-ace", "synthetic_outdoor")]
    assert many["verdict"] == "holds"
