"""Calibration of the verdicts: under simulated nulls (two sides that differ only by chance) a 95 %
interval must be decisive (exclude the line) in at most about 5 % of repetitions, and at the paper's
effect sizes it must still find the difference (docs/scoring.md, "Intervals on video").

The default suite runs a fast version of each null (80-100 repetitions, seconds each); ``tox -e
slow`` runs them at 400 repetitions, where the test's own noise (binomial, sd 1.1 points at 5 %) is
small next to the 8 % bound. Every repetition is seeded: the rates are the same on every run.

Nulls: i.i.d. queries; AR(1) frames (rho 0.7, as the issue measured on 7-Scenes); two methods' estimates
swapped in blocks of 50 frames (exchangeable by construction); recalls at a 0 % floor; per-run times
over 2-5 seeds (Welch); two identical stores; one store compared with itself recorded under another
load.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from helpers.store import make_results, make_run

from scrbench.benchmark.presentation.claims import Claim, _pair_verdict
from scrbench.benchmark.results.compare import compare_stores
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.bootstrap import difference, percentile_interval, welch_interval
from scrbench.benchmark.scoring.metrics import summarize

#: The nominal rate is 5 % (two-sided at 95 %); the bound leaves room for the test's own noise.
BOUND = 0.08
FAST, FULL = 80, 400


def _ar1(rng: np.random.Generator, n: int, rho: float, sd: float = 1.0) -> np.ndarray:
    """A stationary AR(1) series of ``n`` values with lag-1 correlation ``rho`` and marginal sd ``sd``."""
    e = rng.normal(size=n) * sd * np.sqrt(1 - rho**2)
    x = np.empty(n)
    x[0] = rng.normal() * sd
    for i in range(1, n):
        x[i] = rho * x[i - 1] + e[i]
    return x


def _frame_ids(n_seq: int, length: int) -> list[str]:
    return [f"seq-{s + 1:02d}-frame-{i:06d}" for s in range(n_seq) for i in range(length)]


def _scene(rng, n_seq: int, length: int, rho: float, shift: float = 0.0, scale: float = 1.0):
    """One method's (t_err_m, r_err_deg) on a video scene: a difficulty shared by every method
    (AR(1), rho 0.7) times the method's own noise (AR(1) with ``rho``; 0: i.i.d.)."""
    difficulty = np.concatenate([_ar1(rng, length, 0.7) for _ in range(n_seq)])
    own = np.concatenate([_ar1(rng, length, rho, 0.5) if rho else rng.normal(size=length) * 0.5
                          for _ in range(n_seq)])
    return difficulty, own


def _decisive(diff, figure_index: int = 0) -> bool:
    lo, hi = percentile_interval(diff.samples[:, figure_index: figure_index + 1], 0.95)
    return bool(lo[0] > 0 or hi[0] < 0)


def _null_rate(rho: float, reps: int, *, n_seq: int = 2, length: int = 300, seed: int = 0,
               factor: float = 1.0) -> float:
    """Share of ``reps`` scenes in which the paired interval of two methods' median translation error
    excludes 0; the methods differ by ``factor`` in error scale (1: the null)."""
    rng = np.random.default_rng(seed)
    names = _frame_ids(n_seq, length)
    hits = 0
    for rep in range(reps):
        difficulty, own_a = _scene(rng, n_seq, length, rho)
        _, own_b = _scene(rng, n_seq, length, rho)
        a = np.exp(difficulty + own_a) * 0.1
        b = np.exp(difficulty + own_b) * 0.1 * factor
        diff = difference([(a, a * 10)], [(b, b * 10)], n_resamples=1000, seed=[rep], figures=["median_t_cm"],
                          frame_ids=names)
        hits += _decisive(diff)
    return hits / reps


def test_iid_queries_keep_the_level():
    assert _null_rate(0.0, FAST) <= BOUND


def test_ar1_frames_keep_the_level():
    """Consecutive frames with correlated errors (rho 0.7): the blocks keep the level where the
    i.i.d. bootstrap of the same data was decisive in about 20 % of the scenes (measured)."""
    assert _null_rate(0.7, FAST, seed=1) <= BOUND


def test_a_real_difference_is_still_found_on_video():
    """Power at the size of change a gate must catch (every error 1.5x: docs/compare.md): found in
    at least 80 % of the AR(1) scenes of 600 frames."""
    assert _null_rate(0.7, 40, seed=2, factor=1.5) >= 0.8


def _swap_rate(reps: int, *, seed: int, n_seq: int = 2, length: int = 500, block: int = 50) -> float:
    """Two pseudo-methods that swap two real ones' estimates in blocks of ``block`` frames: their
    difference is exchangeable by construction, so "A beats B" must rarely be decided."""
    rng = np.random.default_rng(seed)
    names = _frame_ids(n_seq, length)
    hits = 0
    for rep in range(reps):
        difficulty, own_p = _scene(rng, n_seq, length, 0.7)
        _, own_q = _scene(rng, n_seq, length, 0.7)
        p, q = np.exp(difficulty + own_p) * 0.1, np.exp(difficulty + own_q + 0.3) * 0.1
        coin = np.repeat(rng.integers(0, 2, size=-(-n_seq * length // block)), block)[: n_seq * length] == 1
        a, b = np.where(coin, p, q), np.where(coin, q, p)
        diff = difference([(b, b * 10)], [(a, a * 10)], n_resamples=1000, seed=[rep], figures=["median_t_cm"],
                          frame_ids=names)
        hits += (not diff.too_few) and _decisive(diff)
    return hits / reps


def test_block_exchangeable_swaps_are_rarely_decided():
    assert _swap_rate(FAST, seed=3) <= BOUND


RECALL = "recall_5cm_5deg_pct"


def _floor_rate(reps: int, *, seed: int, p: float = 0.01, n: int = 60, seeds: int = 5,
                p_a: float | None = None, with_units: bool = True) -> dict[str, float]:
    """Two methods with the same true recall ``p`` near the 0 % floor (60 queries x 5 seeds, the
    issue's case; ``p_a``: A's, where it differs): how often the claim "A beats B" comes out holds or
    contradicted."""
    rng = np.random.default_rng(seed)
    claim = Claim(id="floor", kind="better", figure=RECALL, a="a", b="b")
    names = [f"frame-{i:06d}" for i in range(n)]
    out = {"holds": 0, "contradicted": 0, "inconclusive": 0}
    for rep in range(reps):
        def side(rate):
            runs = []
            for _ in range(seeds):
                hit = rng.random(n) < rate
                t = np.where(hit, 0.01, 1.0)
                runs.append((t, np.full(n, 1.0)))
            return runs
        a, b = side(p if p_a is None else p_a), side(p)
        diff = difference(b, a, n_resamples=1000, seed=[rep], figures=[RECALL], frame_ids=names)
        lo, hi = percentile_interval(diff.samples, 0.95)
        a_value = float(np.mean([summarize(*x)[RECALL] for x in a]))
        b_value = float(np.mean([summarize(*x)[RECALL] for x in b]))
        verdict, *_ = _pair_verdict(claim, a_value, b_value, a_value - b_value, (float(lo[0]), float(hi[0])), seeds,
                                    units=min(h.n_units for h in diff.resampling) if with_units else None,
                                    too_few=diff.too_few)
        out[verdict] += 1
    return {k: v / reps for k, v in out.items()}


def test_recalls_at_the_floor_are_rarely_decided():
    """At a 0 % floor the bootstrap pinned an end of the interval at 0 and "contradicted" came out
    19-23 % of the time (the issue); strict exclusion and the score interval keep it rare."""
    rates = _floor_rate(FAST, seed=4)
    assert rates["holds"] + rates["contradicted"] <= BOUND
    # the tables' marks give no unit count: the trials are read from the other side's spread
    rates = _floor_rate(FAST, seed=4, with_units=False)
    assert rates["holds"] + rates["contradicted"] <= BOUND


def test_a_clear_difference_off_the_floor_still_holds():
    """Power at the floor: a method at 0 % against one at 20 % (60 queries x 5 seeds) is decided,
    on the score interval, in most scenes."""
    for with_units in (True, False):
        rates = _floor_rate(40, seed=5, p=0.0, p_a=0.2, with_units=with_units)
        assert rates["holds"] >= 0.8 and rates["contradicted"] == 0


def test_zero_of_n_against_one_of_n_is_not_contradicted():
    """0 of 60 queries against 1 of 60 (Fisher exact p = 1): an interval that only touches 0 decides
    nothing."""
    claim = Claim(id="floor", kind="better", figure=RECALL, a="a", b="b")
    verdict, _, _, note = _pair_verdict(claim, 0.0, 100 / 60, -100 / 60, (-5.0, 0.0), 1, units=60)
    assert verdict == "inconclusive" and note.startswith("floor")
    verdict, _, _, note = _pair_verdict(claim, 0.0, 100 / 60, -100 / 60, (-5.0, 0.0), 1)
    assert verdict == "inconclusive" and "floor" in note


def _welch_coverage(reps: int, n_seeds: int, *, seed: int) -> float:
    rng = np.random.default_rng(seed)
    covered = 0
    for _ in range(reps):
        base = rng.normal(100.0, 10.0, n_seeds)
        new = rng.normal(100.0, 15.0, n_seeds)
        _, lo, hi, _ = welch_interval(base, new)
        covered += lo < 0.0 < hi
    return covered / reps


@pytest.mark.parametrize("n_seeds", [2, 3, 5])
def test_times_over_few_seeds_keep_the_level(n_seeds):
    """Per-run figures (times) over 2-5 seeds per side: Welch's interval covers the true difference
    at about its level, where a bootstrap over the seeds covered 0.67 / 0.78 / 0.885."""
    assert _welch_coverage(400, n_seeds, seed=n_seeds) >= 1 - BOUND


# -- stores --------------------------------------------------------------------------------------------


def _store(path, *, load: float = 1.0, calibration: float = 60.0, seeds=(0, 1, 2), cpu: str = "test cpu"):
    extra = {"machine": {"calibration_gflops": calibration, "load_average": load,
                         "kind": {"cpu": cpu, "isa": ["avx2"], "bf16": False, "threads": 1,
                                  "torch": "2.x", "device": "cpu", "cores": 2}}}
    with ResultStore(path) as store:
        for method in ("ace", "egfs"):
            for seed in seeds:
                res = make_results(n=60, seed=10 * seed + (method == "egfs"), t_noise_m=0.05, n_failed=3)
                store.record(make_run(method=method, scene="room", seed=seed, mapping_s=100.0 + seed, extra=extra),
                             res, summarize(*res.errors(), res.seconds))


def test_two_identical_stores_are_identical(tmp_path):
    """The same runs on both sides (seeds paired): every accuracy row "identical", zero width, and
    the headline a pass, where the old unpaired seeds gave a wide inconclusive interval."""
    _store(tmp_path / "a.sqlite")
    shutil.copy(tmp_path / "a.sqlite", tmp_path / "b.sqlite")
    result = compare_stores(tmp_path / "a.sqlite", tmp_path / "b.sqlite")
    accuracy = result.rows[result.rows["figure"].isin(["median_t_cm", "median_r_deg", RECALL])]
    assert set(accuracy["verdict"]) == {"identical"}
    assert (accuracy["ci_low"] == 0).all() and (accuracy["ci_high"] == 0).all()
    assert result.status == "pass" and result.exit_status(fail_inconclusive=True) == 0


def test_one_store_under_another_load_is_not_a_timing_verdict(tmp_path):
    """The same store recorded at load 10.9 and at 1.5 (per core: 5.45 vs 0.75): times "not
    comparable", never "regressed"; accuracy still identical."""
    _store(tmp_path / "idle.sqlite", load=1.5)
    _store(tmp_path / "busy.sqlite", load=10.9)
    rows = compare_stores(tmp_path / "idle.sqlite", tmp_path / "busy.sqlite").rows
    timed = rows[rows["figure"] == "mapping_s"]
    assert set(timed["verdict"]) == {"info"}
    assert set(timed["basis"]) == {"not comparable (load 0.75 vs 5.45 per core)"}
    assert set(rows.loc[rows["figure"] == "median_t_cm", "verdict"]) == {"identical"}


def test_another_machine_kind_is_named_in_the_basis(tmp_path):
    _store(tmp_path / "a.sqlite")
    _store(tmp_path / "b.sqlite", cpu="other cpu")
    rows = compare_stores(tmp_path / "a.sqlite", tmp_path / "b.sqlite").rows
    median = rows[rows["figure"] == "median_t_cm"]
    assert all("other machine kind (test cpu avx2 fp32 1 thread torch 2.x cpu vs other cpu" in b
               for b in median["basis"])


def test_the_machine_kind_names_what_decides_the_numerics():
    from scrbench.benchmark.perf.machine import NUMERICS_FLAGS, machine_kind

    kind = machine_kind("cpu", bf16_wanted=False)
    assert {"cpu", "isa", "bf16", "threads", "torch", "device", "cores"} <= set(kind)
    assert set(kind["isa"]) <= set(NUMERICS_FLAGS) and kind["bf16"] is False and kind["device"] == "cpu"


# -- full size (tox -e slow) -----------------------------------------------------------------------------


@pytest.mark.slow
def test_full_size_nulls_keep_the_level():
    """The nulls above at 400 repetitions each (binomial sd of the rate about 1.1 points at 5 %)."""
    assert _null_rate(0.0, FULL, seed=10) <= BOUND
    assert _null_rate(0.7, FULL, seed=11) <= BOUND
    assert _swap_rate(FULL, seed=12) <= BOUND
    rates = _floor_rate(FULL, seed=13)
    assert rates["holds"] + rates["contradicted"] <= BOUND
    for n_seeds in (2, 3, 4, 5):
        assert _welch_coverage(4000, n_seeds, seed=20 + n_seeds) >= 0.93
