"""Findings as data, judged with their spread: "method A beats method B" checked against a suite's runs
(docs/claims.md).

A claims file (TOML) holds one ``[[claim]]`` table per finding: what it says (``text``), where it comes
from (``source``), and how to test it: a ``kind`` (``better``, ``on_par``, ``best``, ``insensitive``),
the methods, a ``figure`` and the scenes it is ``over`` (``each``, ``average`` or a list). The paper's
findings ship as ``results/reference/claims.toml``. Validation reads every file before anything is
judged, and a bad claim is one line naming the file, the claim and the problem.

How a claim is judged on a scene: the difference A - B of the figure (each side the mean over its
seeds, as the tables print it), with the confidence interval of the bootstrap ``compare`` uses
(``scoring.bootstrap.query_difference``: queries resampled jointly where both methods ran on the same
queries, seeds resampled per method). The claim's verdict on that scene:

- ``holds``: the interval lies inside what the claim says (for ``better``: entirely on A's side of 0;
  for ``on_par``: entirely within the margin, both ways);
- ``contradicted``: the interval excludes it (``better``: entirely on B's side, or at 0; ``on_par``:
  entirely beyond the margin);
- ``inconclusive``: neither; the basis says how many seeds per method would settle it, as ``compare``
  estimates (``seeds_to_clear``). Two methods tied at one value in every resample (both 0 % recall)
  are inconclusive, not contradicted: the figure cannot separate them on this scene;
- ``not run``: a method or scene is missing (named).

``best`` is a ``better`` against each of ``others``, ``insensitive`` an ``on_par`` between every two
of ``group``: a scope holds when every pair does and is contradicted when any pair is; its row shows
the pair that decides (named in the basis). The ``average`` scope takes the mean over scenes of each
side's value, and of each scene's bootstrap samples (scenes are independent draws); a claim ``over``
``each`` scene (or a list) holds only if every scene holds and is contradicted if any scene is.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from importlib import resources
from itertools import combinations
from pathlib import Path
from statistics import NormalDist
from typing import Any, NoReturn

import numpy as np
import pandas as pd

from scrbench.benchmark.presentation.tables.placement import stand_in
from scrbench.benchmark.results.compare import Side, StoredErrors, derived_key, load_side
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.bootstrap import (
    DEFAULT_LEVEL,
    DEFAULT_RESAMPLES,
    DEFAULT_SEED,
    ONE_SEED_NOTE,
    RunDifference,
    accuracy_figures,
    at_bound,
    newcombe_interval,
    percentile_interval,
    query_difference,
    seed_difference_samples,
    seeds_to_clear,
    stream_seed,
)
from scrbench.benchmark.suites import same_suite
from scrbench.errors import DataError, ScrbenchError
from scrbench.files import read_regular_text
from scrbench.jsonsafe import figure_value

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

KINDS = ("better", "on_par", "best", "insensitive")
#: Figures a run has once, without per-query values: judged by a bootstrap over seeds alone.
RUN_FIGURES = ("size_mib", "mapping_s", "mean_query_s")
#: Paper datasets a claim may be restricted to (the scenes that stand in for them: tables.placement).
DATASETS = ("cambridge", "indoor6")
#: Figures where higher is better; every other figure is an error, a size or a time: lower is better.
_HIGHER = ("_pct",)
#: Default margins of ``on_par`` / ``insensitive``: ``compare``'s default tolerances (docs/compare.md).
DEFAULT_MARGIN_REL = 0.10
DEFAULT_MARGIN_PTS = 2.0
VERDICTS = ("holds", "contradicted", "inconclusive", "not run")
#: The keys of one row of ``scrbench claims --json`` (and the columns of ``ClaimResults.rows``, in order).
ROW_KEYS = ["id", "scope", "verdict", "a_value", "b_value", "diff", "ci_low", "ci_high", "n_seeds_a", "n_seeds_b",
            "basis"]
_KEYS = {"id", "source", "text", "kind", "a", "b", "others", "group", "figure", "over", "margin", "dataset"}
_MAX_CLAIMS_BYTES = 1 << 20


def known_figures() -> list[str]:
    """Every figure a claim may name: the accuracy figures (every registered recall) and the per-run ones."""
    return [*accuracy_figures(), *RUN_FIGURES]


def higher_is_better(figure: str) -> bool:
    """The direction of a figure, as ``compare``'s rules have it: shares (``*_pct``) up, errors, sizes
    and times down."""
    return figure.endswith(_HIGHER)


def default_claims_path() -> Path:
    """The paper's findings: ``results/reference/claims.toml`` (installed as ``scrbench.reference``)."""
    return Path(str(resources.files("scrbench.reference"))) / "claims.toml"


@dataclass(frozen=True)
class Claim:
    """One finding. ``over``: ``"each"``, ``"average"`` or a tuple of stored scene names; ``dataset``:
    only the scenes standing in for that paper dataset (None: every scene of the suite); ``margin``:
    for ``on_par`` / ``insensitive``, a fraction of the two values' mean for medians, sizes and times,
    percentage points for shares."""

    id: str
    kind: str
    figure: str
    source: str = ""
    text: str = ""
    a: str = ""
    b: str = ""
    others: tuple[str, ...] = ()
    group: tuple[str, ...] = ()
    over: str | tuple[str, ...] = "each"
    margin: float | None = None
    dataset: str | None = None
    file: str = field(default="", compare=False)

    @property
    def methods(self) -> tuple[str, ...]:
        if self.kind in ("better", "on_par"):
            return (self.a, self.b)
        if self.kind == "best":
            return (self.a, *self.others)
        return self.group

    def pairs(self) -> list[tuple[str, str]]:
        """The (A, B) pairs the claim is made of."""
        if self.kind in ("better", "on_par"):
            return [(self.a, self.b)]
        if self.kind == "best":
            return [(self.a, other) for other in self.others]
        return list(combinations(self.group, 2))

    @property
    def pair_kind(self) -> str:
        return "better" if self.kind in ("better", "best") else "on_par"

    def allowed(self, a_value: float, b_value: float) -> float:
        """The margin in the figure's unit for a pair with these values (0 for kinds without one)."""
        if self.pair_kind == "better":
            return 0.0
        if self.figure.endswith("_pct"):
            return DEFAULT_MARGIN_PTS if self.margin is None else float(self.margin)
        rel = DEFAULT_MARGIN_REL if self.margin is None else float(self.margin)
        scale = (abs(a_value) + abs(b_value)) / 2
        return rel * scale if math.isfinite(scale) else 0.0

    def margin_text(self) -> str:
        if self.pair_kind == "better":
            return ""
        if self.figure.endswith("_pct"):
            return f"±{DEFAULT_MARGIN_PTS if self.margin is None else self.margin:g} points"
        return f"±{100 * (DEFAULT_MARGIN_REL if self.margin is None else self.margin):g}%"


# -- reading ---------------------------------------------------------------------------------------------


def _names(value: Any, key: str, fail) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        fail(f"{key} must be a method name or a non-empty list of them")
    return tuple(value)


def _parse_claim(raw: Any, index: int, path: Path, methods: set[str] | None, figures: set[str]) -> Claim:
    if not isinstance(raw, dict):
        raise DataError(path, f"claim #{index + 1}: a [[claim]] table is expected, got {type(raw).__name__}")
    cid = raw.get("id")
    label = f"claim {cid!r}" if isinstance(cid, str) and cid else f"claim #{index + 1}"

    def fail(problem: str) -> NoReturn:
        raise DataError(path, f"{label}: {problem}")

    if not isinstance(cid, str) or not cid.strip() or any(ch.isspace() for ch in cid) or len(cid) > 100:
        fail("id must be a non-empty name without spaces (at most 100 characters)")
    unknown = sorted(set(raw) - _KEYS)
    if unknown:
        fail(f"unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(_KEYS))}")
    for key in ("source", "text"):
        if not isinstance(raw.get(key, ""), str):
            fail(f"{key} must be a string")
    kind = raw.get("kind")
    if kind not in KINDS:
        fail(f"unknown kind {kind!r}; known: {', '.join(KINDS)}")
    figure = raw.get("figure")
    if not isinstance(figure, str) or figure not in figures:
        fail(f"unknown figure {figure!r}; known: {', '.join(sorted(figures))}")
    needs = {"better": ("a", "b"), "on_par": ("a", "b"), "best": ("a", "others"), "insensitive": ("group",)}[kind]
    for key in {"a", "b", "others", "group"} - set(needs):
        if key in raw:
            fail(f"a {kind} claim takes {' and '.join(needs)}, not {key}")
    fields: dict[str, Any] = {}
    for key in needs:
        if key not in raw:
            fail(f"a {kind} claim needs {key}")
        names = _names(raw[key], key, fail)
        if key in ("a", "b"):
            if len(names) != 1:
                fail(f"{key} must be one method name")
            fields[key] = names[0]
        else:
            fields[key] = names
    claim_methods = [fields.get("a", ""), fields.get("b", ""), *fields.get("others", ()), *fields.get("group", ())]
    claim_methods = [m for m in claim_methods if m]
    if len(set(claim_methods)) != len(claim_methods):
        fail("a method is named twice")
    if kind == "insensitive" and len(claim_methods) < 2:
        fail("an insensitive claim needs a group of at least two methods")
    if methods is not None:
        missing = [m for m in claim_methods if m not in methods]
        if missing:
            fail(f"unknown method(s) {', '.join(missing)} (see `scrbench methods`)")
    margin = raw.get("margin")
    if margin is not None:
        if kind in ("better", "best"):
            fail(f"a {kind} claim takes no margin (only on_par and insensitive do)")
        if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not (0 <= margin < math.inf):
            fail(f"margin must be a number >= 0, got {margin!r}")
        if not figure.endswith("_pct") and margin >= 1:
            fail(f"margin {margin} is a fraction of the values for {figure} (e.g. 0.1 for 10 %)")
    over = raw.get("over", "each")
    if isinstance(over, list):
        if not over or not all(isinstance(s, str) and s for s in over):
            fail("over must be each, average or a non-empty list of scene names")
        over = tuple(over)
    elif over not in ("each", "average"):
        fail(f"over must be each, average or a list of scene names, got {over!r}")
    dataset = raw.get("dataset")
    if dataset is not None and dataset not in DATASETS:
        fail(f"unknown dataset {dataset!r}; known: {', '.join(DATASETS)}")
    return Claim(id=cid, kind=kind, figure=figure, source=raw.get("source", ""), text=raw.get("text", ""),
                 over=over, margin=None if margin is None else float(margin), dataset=dataset, file=str(path),
                 **fields)


def load_claims(paths: Iterable[Path | str] | None = None, methods: Iterable[str] | None = None) -> list[Claim]:
    """Every claim of ``paths`` (default: the paper's), validated: kinds, figures, margins, methods
    (``methods``: the names a claim may use; None skips that check), ids unique over all files. A bad
    file or claim raises ``DataError`` naming the file, the claim and the problem."""
    known = set(methods) if methods is not None else None
    figures = set(known_figures())
    claims: list[Claim] = []
    seen: dict[str, str] = {}
    for path in [Path(p) for p in (paths or [default_claims_path()])]:
        try:
            text = read_regular_text(path, max_bytes=_MAX_CLAIMS_BYTES)
        except DataError:
            raise
        except OSError as exc:
            raise DataError(path, f"cannot read the claims file: {exc.strerror or exc}") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise DataError(path, f"not a TOML claims file: {exc}") from None
        extra = sorted(set(data) - {"claim"})
        if extra:
            raise DataError(path, f"unknown top-level key(s) {', '.join(extra)}; a claims file holds [[claim]] tables")
        raw_claims = data.get("claim")
        if not isinstance(raw_claims, list) or not raw_claims:
            raise DataError(path, "no [[claim]] tables")
        for i, raw in enumerate(raw_claims):
            claim = _parse_claim(raw, i, path, known, figures)
            if claim.id in seen:
                where = "this file" if seen[claim.id] == str(path) else seen[claim.id]
                raise DataError(path, f"claim {claim.id!r}: duplicate id (already in {where})")
            seen[claim.id] = str(path)
            claims.append(claim)
    return claims


# -- judging ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PairResult:
    """One pair on one scope: values, A - B, its interval, the verdict and the seeds that would settle it."""

    a: str
    b: str
    a_value: float
    b_value: float
    diff: float
    ci: tuple[float, float]
    verdict: str
    n_seeds: tuple[int, int]
    basis: str
    seeds_needed: int | None = None
    advantage: float = 0.0  # how far the pair is from failing its claim, in the figure's unit (ranking)


def _pair_verdict(claim: Claim, a_value: float, b_value: float, diff: float,
                  ci: tuple[float, float], n_seeds: int, *, units: int | None = None, too_few: bool = False,
                  level: float = DEFAULT_LEVEL) -> tuple[str, int | None, float, str]:
    """(verdict, seeds that would settle it, advantage, note) of one pair from its interval of A - B.

    The rules keep their level (docs/claims.md): ``holds`` and ``contradicted`` only where the
    interval strictly excludes the line (an end that only touches it decides nothing); a share at 0
    or 100 % on either side (where the percentile bootstrap pins an end, whatever the rates) is
    judged on Newcombe's score interval over ``units`` effective trials (the resampling units of the
    scene's queries), and is inconclusive, "floor" / "ceiling", where ``units`` is not known or that
    interval does not decide; ``too_few`` (too few blocks to resample) is inconclusive. A one-seed
    pair is never told that more seeds would settle it (its seed spread is unmeasured)."""
    sign = 1.0 if higher_is_better(claim.figure) else -1.0
    adv = sign * diff  # > 0: A is better
    if too_few:
        return "inconclusive", None, adv, "too few blocks to resample"
    if claim.pair_kind == "better" and tuple(ci) == (0.0, 0.0) and a_value == b_value:
        return "inconclusive", None, adv, (f"a tie ({_fmt(a_value)} on both sides, the interval a point at 0): "
                                           "the figure cannot separate them here")
    note = ""
    bound = at_bound(claim.figure, a_value, b_value)
    if bound is not None:
        trials = float(units) if units else _trials_from_spread(a_value, b_value, ci, level)
        if not trials:
            return "inconclusive", None, adv, f"{bound}: a share at {'0' if bound == 'floor' else '100'} %"
        ci = newcombe_interval(a_value, b_value, trials, trials, level)
        note = f"{bound}: Newcombe score interval over {trials:.0f} effective trials"
    lo, hi = sorted((sign * ci[0], sign * ci[1]))

    def seeds(half: float, room: float) -> int | None:
        return seeds_to_clear(half, room, n_seeds) if n_seeds > 1 else None

    if claim.pair_kind == "better":
        if lo > 0:
            return "holds", None, adv, note
        if hi < 0:
            return "contradicted", None, adv, note
        if adv > 0:
            return "inconclusive", seeds(adv - lo, adv), adv, note
        return "inconclusive", seeds(hi - adv, -adv), adv, note
    m = claim.allowed(a_value, b_value)
    if -m < lo and hi < m:
        return "holds", None, m - max(abs(lo), abs(hi)), note
    if lo > m or hi < -m:
        return "contradicted", None, m - abs(adv), note
    if abs(adv) <= m:
        half = max(hi - adv, adv - lo)
        return "inconclusive", seeds(half, m - abs(adv)), m - abs(adv), note
    half = adv - lo if adv > m else hi - adv
    return "inconclusive", seeds(half, abs(adv) - m), m - abs(adv), note


def _trials_from_spread(a_value: float, b_value: float, ci: tuple[float, float], level: float) -> float | None:
    """The effective number of independent trials behind a pair's shares when one side sits at a
    floor or ceiling (its bootstrap spread is 0): read from the spread of the other side, which the
    interval then holds alone (``p (1 - p) / sd^2``, the design effect of blocks and seeds included).
    None where that side is at a bound too, or the interval has no width."""
    other = b_value if at_bound("x_pct", a_value) else a_value
    p = other / 100.0
    z = NormalDist().inv_cdf(1.0 - (1.0 - level) / 2.0)
    sd = (ci[1] - ci[0]) / (2.0 * z) / 100.0
    if not (0.0 < p < 1.0 and sd > 0 and math.isfinite(sd)):
        return None
    return p * (1.0 - p) / sd**2


def _fmt(v: float | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.4g}"


def _signed(v: float) -> str:
    if math.isnan(v):
        return "-"
    return ("+inf" if v > 0 else "-inf") if math.isinf(v) else f"{v:+.3g}"


def _mean(values: Iterable[float]) -> float:
    values = [float(v) for v in values]
    if not values:
        return math.nan
    if any(math.isinf(v) for v in values):
        return math.inf if all(v > 0 for v in values if math.isinf(v)) else math.nan
    return float(np.mean(values))


def _minus(a: float, b: float) -> float:
    return 0.0 if (math.isinf(a) and math.isinf(b) and a == b) else a - b


class PairSamples:
    """The suite's runs and the bootstrap samples of A - B per (pair, scene, figure), each computed once
    (a pair shared by several claims or table cells is resampled once), and only for the figures asked
    for: a figure's samples are the same whether or not the others are computed beside it, and a
    table's bold mark asks for one figure of most pairs."""

    def __init__(self, side, *, level: float, n_resamples: int, seed: int, store=None):
        """``store``: the open store the side's runs and errors were read from; given, the paired
        samples are kept there (``ResultStore.derived``, under ``_samples_key``) and read back by the
        next call instead of resampled, and the side's errors are read only for pairs not kept."""
        self.side, self.store = side, store
        self.groups = side.groups()
        self.level, self.n_resamples, self.seed = level, int(n_resamples), int(seed)
        self._query: dict[tuple[str, str, str, str], tuple[Any, bool]] = {}
        self._runfig: dict[tuple[str, str, str, str], np.ndarray] = {}

    def values(self, method: str, scene: str, figure: str) -> list[float]:
        group = self.groups.get((method, scene))
        if group is None or figure not in group.columns:
            return []
        return [float(v) for v in group[figure].dropna()]

    def samples(self, a: str, b: str, scene: str, figure: str) -> tuple[np.ndarray, str] | None:
        """(bootstrap samples of A - B, basis) on ``scene``; None when either side lacks the runs."""
        ga, gb = self.groups.get((a, scene)), self.groups.get((b, scene))
        if ga is None or gb is None:
            return None
        if figure in RUN_FIGURES:
            key = (a, b, scene, figure)
            va, vb = self.values(a, scene, figure), self.values(b, scene, figure)
            if not va or not vb:
                return None
            if key not in self._runfig:
                self._runfig[key] = seed_difference_samples(vb, va, n_resamples=self.n_resamples,
                                                            seed=stream_seed(self.seed, a, b, scene, figure))
            basis = f"bootstrap over seeds (no per-query values), {len(va)} vs {len(vb)} seeds"
            if min(len(va), len(vb)) == 1:
                basis += f" ({ONE_SEED_NOTE})"
            return self._runfig[key], basis
        first, second = sorted((a, b))
        key = (first, second, scene, figure)
        if key not in self._query:
            self._query[key] = self._query_difference(first, second, scene, figure)
        diff, ok = self._query[key]
        if not ok:
            return None
        column = diff.samples[:, diff.names.index(figure)]
        return (column if a == first else -column), diff.basis  # diff is FIRST - SECOND


    def _query_difference(self, first: str, second: str, scene: str, figure: str) -> tuple[Any, bool]:
        """(FIRST - SECOND's ``RunDifference`` of ``figure`` on ``scene``, True), or (None, False)
        when a run lacks per-query errors: read from the store when kept there, else resampled (and
        kept, best effort)."""
        g_first, g_second = self.groups[(first, scene)], self.groups[(second, scene)]
        seed = stream_seed(self.seed, first, second, scene)
        cache_key = None
        if self.store is not None:
            cache_key = _samples_key(list(g_second["run_id"]), list(g_first["run_id"]), self.level,
                                     self.n_resamples, seed, figure)
            kept = self.store.derived(cache_key)
            diff = RunDifference.from_bytes(kept) if kept is not None else None
            if diff is not None:
                return diff, True
        ef, es = self.side.errors_of(g_first), self.side.errors_of(g_second)
        if ef is None or es is None:
            return None, False
        diff = query_difference(es, ef, level=self.level, n_resamples=self.n_resamples, seed=seed, figures=[figure])
        if cache_key is not None:
            self.store.store_derived(cache_key, diff.to_bytes())
        return diff, True


def _samples_key(base_runs: Sequence[int], new_runs: Sequence[int], level: float, n_resamples: int,
                 seed: Sequence[int], figure: str) -> str:
    """The key of ``query_difference(base, new, ...)``'s samples of ``figure`` in a store's
    ``derived`` table: the runs' ids in order (within a store, an id names one content: runs are
    never updated, ids never reused), the settings and the stream seed (``compare.derived_key``)."""
    return derived_key("query_difference", [int(r) for r in base_runs], [int(r) for r in new_runs], float(level),
                       int(n_resamples), [int(x) for x in seed], str(figure))


def _interval(samples: np.ndarray, level: float) -> tuple[float, float]:
    """The percentile interval of the samples of A - B (``bootstrap.percentile_interval``), its
    non-finite samples (a median over mostly failed queries on one side) kept: they are order
    statistics, so an infinite end says the data cannot bound it."""
    lo, hi = percentile_interval(samples[:, None], level)
    return float(lo[0]), float(hi[0])


def _judge_pair(claim: Claim, a: str, b: str, scenes: Sequence[str], data: PairSamples) -> PairResult | str:
    """One pair over ``scenes`` (one scene, or the scenes of an average); a string naming what is
    missing when it cannot be judged."""
    values_a, values_b, parts, bases, seeds = [], [], [], [], []
    for scene in scenes:
        for method in (a, b):
            if (method, scene) not in data.groups:
                return f"{method} has no done run on {scene}"
        va, vb = data.values(a, scene, claim.figure), data.values(b, scene, claim.figure)
        if not va or not vb:
            return f"{a if not va else b} has no {claim.figure} on {scene}"
        drawn = data.samples(a, b, scene, claim.figure)
        if drawn is None:
            return f"no per-query errors for {a} or {b} on {scene}"
        values_a.append(_mean(va))
        values_b.append(_mean(vb))
        parts.append(drawn[0])
        bases.append(drawn[1])
        seeds.append((len(va), len(vb)))
    a_value, b_value = _mean(values_a), _mean(values_b)
    with np.errstate(invalid="ignore"):
        samples = np.mean(np.stack(parts), axis=0)
    samples = np.where(np.isnan(samples), 0.0, samples)
    ci = _interval(samples, data.level)
    diff = _minus(a_value, b_value)
    n_seeds = (min(s[0] for s in seeds), min(s[1] for s in seeds))
    verdict, needed, adv, note = _pair_verdict(claim, a_value, b_value, diff, ci, min(n_seeds))
    basis = bases[0] if len(bases) == 1 else f"mean over {len(scenes)} scenes of each scene's {bases[0]}"
    if note:
        basis += f"; {note}"
    return PairResult(a, b, a_value, b_value, diff, ci, verdict, n_seeds, basis, needed, adv)


def _combine(claim: Claim, results: list[PairResult]) -> tuple[str, PairResult, int | None]:
    """A scope's verdict from its pairs, the pair that decides it and the seeds that would settle it."""
    verdicts = {r.verdict for r in results}
    if "contradicted" in verdicts:
        verdict = "contradicted"
    elif verdicts == {"holds"}:
        verdict = "holds"
    else:
        verdict = "inconclusive"
    deciding = min((r for r in results if r.verdict == verdict), key=lambda r: r.advantage)
    needed = None
    if verdict == "inconclusive":
        counts = [r.seeds_needed for r in results if r.verdict == "inconclusive"]
        needed = None if any(c is None for c in counts) else max(counts)  # type: ignore[type-var]
    return verdict, deciding, needed


def _scope_row(claim: Claim, scope: str, scenes: Sequence[str], data: PairSamples) -> dict[str, Any]:
    judged = [_judge_pair(claim, a, b, scenes, data) for a, b in claim.pairs()]
    missing = [j for j in judged if isinstance(j, str)]
    if missing:
        return _row(claim, scope, "not run", basis="not run: " + "; ".join(dict.fromkeys(missing)))
    verdict, r, needed = _combine(claim, judged)  # type: ignore[arg-type]
    basis = r.basis
    if len(judged) > 1:
        basis = f"{r.a} vs {r.b} ({len(judged)} pairs): {basis}"
    if claim.margin_text():
        basis += f"; margin {claim.margin_text()} (= {_fmt(claim.allowed(r.a_value, r.b_value))})"
    if verdict == "inconclusive":
        basis += (f"; about {needed} seeds per method would settle it" if needed is not None
                  else "; more seeds alone would not settle it")
    return _row(claim, scope, verdict, r.a_value, r.b_value, r.diff, r.ci, r.n_seeds, basis, needed)


def _row(claim: Claim, scope: str, verdict: str, a_value=math.nan, b_value=math.nan, diff=math.nan,
         ci=(math.nan, math.nan), n_seeds=(0, 0), basis: str = "", seeds_needed: int | None = None) -> dict[str, Any]:
    return {"id": claim.id, "scope": scope, "verdict": verdict, "a_value": a_value, "b_value": b_value, "diff": diff,
            "ci_low": ci[0], "ci_high": ci[1], "n_seeds_a": n_seeds[0], "n_seeds_b": n_seeds[1], "basis": basis,
            "seeds_needed": seeds_needed}


def claim_scenes(claim: Claim, runs: pd.DataFrame) -> tuple[list[str], list[str]]:
    """(the stored scenes the claim covers, the scenes it names that the runs lack)."""

    present: dict[str, str] = {}
    for scene, dataset in runs[["scene", "dataset"]].drop_duplicates().itertuples(index=False):
        present.setdefault(str(scene), str(dataset))
    if isinstance(claim.over, tuple):
        return [s for s in claim.over if s in present], [s for s in claim.over if s not in present]
    scenes = sorted(present)
    if claim.dataset is not None:
        scenes = [s for s in scenes if claim.dataset in stand_in(s, present[s])]
    return scenes, []


def judge_claim(claim: Claim, data: PairSamples) -> list[dict[str, Any]]:
    """The rows of one claim: one per scene, the average where the claim is over it, then the claim's own."""
    scenes, absent = claim_scenes(claim, data.side.runs)
    rows = [_scope_row(claim, scene, [scene], data) for scene in scenes]
    rows += [_row(claim, scene, "not run", basis=f"not run: no runs on scene {scene}") for scene in absent]
    if not scenes and not absent:
        where = f"standing in for {claim.dataset}" if claim.dataset else "in these runs"
        rows.append(_row(claim, "claim", "not run", basis=f"not run: no scene {where}"))
        return rows
    if claim.over == "average":
        average = _scope_row(claim, "average", scenes, data) if scenes else _row(claim, "average", "not run")
        rows.append(average)
        rows.append({**average, "scope": "claim"})
        return rows
    verdicts = [r["verdict"] for r in rows]
    if "contradicted" in verdicts:
        verdict = "contradicted"
    elif all(v == "holds" for v in verdicts):
        verdict = "holds"
    elif "inconclusive" in verdicts:
        verdict = "inconclusive"
    else:
        verdict = "not run"
    deciding = next(r for r in rows if r["verdict"] == verdict)
    counts = {v: verdicts.count(v) for v in VERDICTS if verdicts.count(v)}
    summary = ", ".join(f"{n} {v}" for v, n in counts.items())
    rows.append({**deciding, "scope": "claim", "verdict": verdict,
                 "basis": f"each of {len(rows)} scene(s): {summary}; decided by {deciding['scope']}: "
                          f"{deciding['basis']}"})
    return rows


@dataclass
class ClaimResults:
    """The judged claims: ``rows`` (``ROW_KEYS`` plus ``seeds_needed``), the claims, and the settings."""

    claims: list[Claim]
    rows: pd.DataFrame
    source: str
    level: float = DEFAULT_LEVEL
    n_resamples: int = DEFAULT_RESAMPLES

    @property
    def contradicted(self) -> list[str]:
        summary = self.rows[self.rows["scope"] == "claim"]
        return list(summary.loc[summary["verdict"] == "contradicted", "id"])

    def summary_counts(self) -> dict[str, int]:
        summary = self.rows[self.rows["scope"] == "claim"]
        return {v: int((summary["verdict"] == v).sum()) for v in VERDICTS}

    def to_records(self) -> list[dict[str, Any]]:
        """The ``--json`` rows: exactly ``ROW_KEYS``, non-finite numbers as null."""

        return [{k: figure_value(row[k]) for k in ROW_KEYS} for row in self.rows.to_dict(orient="records")]

    def table(self) -> pd.DataFrame:
        """One line per claim and scope, for the tables folder and the report: the claim's words, the
        methods, the figure, values, A - B with its interval, the verdict and its basis."""
        by_id = {c.id: c for c in self.claims}
        rows = []
        for r in self.rows.to_dict(orient="records"):
            c = by_id[r["id"]]
            rows.append({"id": r["id"], "source": c.source, "text": c.text, "kind": c.kind,
                         "methods": ", ".join(c.methods), "figure": c.figure, "scope": r["scope"],
                         "verdict": r["verdict"], "a_value": r["a_value"], "b_value": r["b_value"], "diff": r["diff"],
                         "ci_low": r["ci_low"], "ci_high": r["ci_high"], "n_seeds_a": r["n_seeds_a"],
                         "n_seeds_b": r["n_seeds_b"], "seeds_needed": r["seeds_needed"], "basis": r["basis"]})
        return pd.DataFrame(rows, columns=TABLE_COLUMNS)

    def to_markdown(self) -> str:
        counts = self.summary_counts()
        head = (f"# Claims: {len(self.claims)} judged on {self.source}\n\n"
                + ", ".join(f"{n} {v}" for v, n in counts.items()) + f" ({100 * self.level:g} % intervals, "
                f"{self.n_resamples} resamples)\n")
        lines = [head, "| claim | scope | verdict | A | B | A - B | CI | seeds A/B | basis |",
                 "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r in self.rows.itertuples(index=False):
            ci = "-" if math.isnan(r.ci_low) else f"[{_signed(r.ci_low)}, {_signed(r.ci_high)}]"
            verdict = f"**{r.verdict}**" if r.scope == "claim" else r.verdict
            lines.append(f"| {escape_md(r.id)} | {escape_md(r.scope)} | {verdict} | {_fmt(r.a_value)} | "
                         f"{_fmt(r.b_value)} | {_signed(r.diff)} | {ci} | {r.n_seeds_a}/{r.n_seeds_b} | "
                         f"{escape_md(r.basis)} |")
        return "\n".join(lines) + "\n"


TABLE_COLUMNS = ["id", "source", "text", "kind", "methods", "figure", "scope", "verdict", "a_value", "b_value",
                 "diff", "ci_low", "ci_high", "n_seeds_a", "n_seeds_b", "seeds_needed", "basis"]


def escape_md(text: object) -> str:
    """A cell of a Markdown table: pipes and line breaks escaped, so a name cannot break the table."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ").replace("\r", " ")


def judge_claims(claims: Sequence[Claim], side, *, level: float = DEFAULT_LEVEL,
                 n_resamples: int = DEFAULT_RESAMPLES, seed: int = DEFAULT_SEED,
                 samples: PairSamples | None = None) -> ClaimResults:
    """Judge ``claims`` on one side's runs (``compare.Side``: one suite's latest done runs and their
    per-query errors). ``samples``: the bootstrap samples already drawn on these runs with these
    settings (the tables' marks, ``Separation.pair_samples``), so a pair is resampled once for both."""
    if not (0.0 < level < 1.0):
        raise ScrbenchError(f"--confidence must lie strictly between 0 and 1, got {level}")
    data = samples
    if data is None or (data.level, data.n_resamples, data.seed) != (level, int(n_resamples), int(seed)):
        data = PairSamples(side, level=level, n_resamples=n_resamples, seed=seed)
    rows: list[dict[str, Any]] = []
    for claim in claims:
        rows.extend(judge_claim(claim, data))
    frame = pd.DataFrame(rows, columns=[*ROW_KEYS, "seeds_needed"])
    frame["seeds_needed"] = frame["seeds_needed"].astype("Int64")
    return ClaimResults(list(claims), frame, side.label, level, int(n_resamples))


class Separation:
    """Whether one table row beats another by its interval: what decides a measured cell's bold mark
    (docs/tables.md). A ``better`` claim of A over B on the cell's scenes (one, or an Average's), judged
    as ``scrbench claims`` judges it, with the runs of each source (measured, imported) apart. The
    per-query errors are read on first use, and every (pair, scene) is resampled once."""

    def __init__(self, store, runs: pd.DataFrame, *, level: float = DEFAULT_LEVEL,
                 n_resamples: int = DEFAULT_RESAMPLES, seed: int = DEFAULT_SEED):
        self.store, self.runs = store, runs
        self.settings: dict[str, Any] = dict(level=level, n_resamples=n_resamples, seed=seed)
        self._data: dict[str, PairSamples] = {}

    def pair_samples(self, source: str) -> PairSamples:
        """The samples of ``source``'s runs (``measured``, ``imported``), drawn on first use."""
        if source not in self._data:
            runs = self.runs[self.runs["source"] == source] if "source" in self.runs.columns else self.runs
            runs = runs.reset_index(drop=True)
            side = Side(f"{self.store.path} ({source})", runs, {}, StoredErrors(self.store, runs))
            self._data[source] = PairSamples(side, **self.settings, store=self.store)
        return self._data[source]

    def __call__(self, source: str, a: str, b: str, scenes: Sequence[str], figure: str) -> bool:
        """True when A beats B on ``figure`` over ``scenes`` (their mean) with the interval clear of 0."""
        claim = Claim(id=f"{a}>{b}", kind="better", figure=figure, a=a, b=b)
        judged = _judge_pair(claim, a, b, list(scenes), self.pair_samples(source))
        return not isinstance(judged, str) and judged.verdict == "holds"


def suite_of_store(store, suite: str | None) -> str:
    """The suite to judge: ``suite``, or the store's only suite (an error naming them when it holds several)."""
    runs = store.runs(status="done")
    suites = sorted({str(s) for s in runs["suite"]})
    if suite is not None:
        match = [s for s in suites if same_suite(s, suite)]
        if not match:
            raise ScrbenchError(f"{store.path}: no done runs of suite {suite!r}"
                                + (f"; it holds {', '.join(suites)}" if suites else ""))
        return match[0]
    if not suites:
        raise ScrbenchError(f"{store.path}: no done runs to judge claims on")
    if len(suites) > 1:
        raise ScrbenchError(f"{store.path} holds several suites ({', '.join(suites)}); name one with --suite")
    return suites[0]


def judge_store(store_path: Path | str, claims: Sequence[Claim], suite: str | None = None, *,
                level: float = DEFAULT_LEVEL, n_resamples: int = DEFAULT_RESAMPLES,
                seed: int = DEFAULT_SEED, scenes: Sequence[str] | None = None) -> ClaimResults:
    """Judge ``claims`` on one suite of a store (its latest done runs per method, scene and seed), on
    ``scenes`` only when given (a claim's scenes and average are then those of the chosen ones).
    The paired samples are kept in the store as ``tables`` keeps them (``PairSamples`` with the
    store; the same keys, so a claim judged on the runs behind a table's marks reads their samples),
    and a run's per-query errors are read only for a pair not kept; a store that cannot be written
    is judged without keeping anything."""

    if not Path(store_path).is_file():
        raise ScrbenchError(f"{store_path}: results database not found")
    with ResultStore(store_path) as store:
        chosen = suite_of_store(store, suite)
        side = load_side(store, suite=chosen, scenes=list(scenes) if scenes else None, lazy=True)
        samples = PairSamples(side, level=level, n_resamples=n_resamples, seed=seed, store=store)
        return judge_claims(claims, side, level=level, n_resamples=n_resamples, seed=seed, samples=samples)
