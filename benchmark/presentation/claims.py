"""Findings as data, judged with their spread: "method A beats method B" checked against a suite's runs
(docs/claims.md).

A claims file (TOML) holds one ``[[claim]]`` table per finding: what it says (``text``, the paper's
words), where it comes from (``source``), and how to test it: a ``kind`` (``better``, ``on_par``,
``best``, ``not_beaten``, ``insensitive``, ``magnitude``), the methods, a ``figure`` and the scenes it
is ``over`` (``each``, ``average`` or a list, optionally under a ground truth ``gt``), and whether it
is pre-registered ``descriptive``. The paper's findings ship as ``results/reference/claims.toml``.
Validation reads every file before anything is judged, and a bad claim is one line naming the file,
the claim and the field.

How a claim is judged on a scene: the difference A - B of the figure (each side the mean over its
seeds, as the tables print it), with the confidence interval of the bootstrap ``compare`` uses
(``scoring.bootstrap.query_difference``: queries resampled jointly where both methods ran on the same
queries, seeds resampled per method), read against the claim's line: 0, a ``not_beaten`` claim's
margin on B's side, a ``magnitude`` claim's band around ``by`` (``Claim.shift`` moves A - B onto the
verdict rule's line, ``_pair_verdict``). The interval's verdict on that scene:

- ``holds``: the interval lies inside what the claim says (for ``better``: entirely on A's side of the
  line; for ``on_par`` / ``magnitude``: entirely within the band);
- ``contradicted``: the interval excludes it;
- ``inconclusive``: neither; the basis says how many seeds per method would settle it, as ``compare``
  estimates (``seeds_to_clear``). Two methods tied at one value in every resample (both 0 % recall)
  are inconclusive, not contradicted: the figure cannot separate them on this scene;
- not judged: ``not run`` (a method or scene is missing, named), ``rows missing`` (the runs' per-query
  rows are gone), ``unconverged`` (a run's regime check failed, unless ``allow_unconverged``),
  ``descriptive`` (pre-registered: shown, not judged).

Each judged decision also gets a p-value from the same samples (``scoring.multiplicity``), and the
verdicts shown are read again under a family-wise procedure (Holm by default) over every judged
decision of the claims judged together; the interval's own verdict stays beside it.

``best`` and ``not_beaten`` are a ``better`` against each of ``others``, ``insensitive`` an
``on_par`` between every two of ``group``: a scope holds when every pair does and is contradicted
when any pair is; its row shows the pair that decides (named in the basis). The ``average`` scope
takes the mean over scenes of each side's value, and of each scene's bootstrap samples (scenes are
independent draws); a claim ``over`` ``each`` scene (or a list) holds only if every scene holds and is
contradicted if any scene is, and its row shows the scene that decides it.
"""

from __future__ import annotations

import math
import re
import unicodedata
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from itertools import combinations
from pathlib import Path
from statistics import NormalDist
from typing import Any, NoReturn

import numpy as np
import pandas as pd

from scrbench.benchmark.presentation.tables.placement import stand_in
from scrbench.benchmark.results.compare import Side, StoredErrors, derived_key, load_side
from scrbench.benchmark.results.regime import run_regime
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
from scrbench.benchmark.scoring.multiplicity import PROCEDURES, adjust, holm_floor_ok, p_beyond, p_within
from scrbench.benchmark.scoring.thresholds import get_thresholds
from scrbench.benchmark.suites import recorded_indoor_recall, same_suite
from scrbench.errors import DataError, ScrbenchError
from scrbench.files import parse_toml, read_regular_text
from scrbench.jsonsafe import figure_value
from scrbench.version import __version__

KINDS = ("better", "on_par", "best", "insensitive", "magnitude", "not_beaten")
#: Figures a run has once, without per-query values: judged by a bootstrap over seeds alone.
RUN_FIGURES = ("size_mib", "mapping_s", "mean_query_s")
#: Paper datasets a claim may be restricted to (the scenes that stand in for them: tables.placement).
DATASETS = ("cambridge", "indoor6")
#: The pseudo ground truths a claim may name (``gt``): a scene's stored name under it is ``<name>-<gt>``
#: (``prepare 7scenes --poses``), and its runs record it (``extra["gt_source"]``: ``SfM``, ``D-SLAM``).
GROUND_TRUTHS = {"sfm": "SfM", "dslam": "D-SLAM"}
#: Figures where higher is better; every other figure is an error, a size or a time: lower is better.
_HIGHER = ("_pct",)
#: Default margins of ``on_par`` / ``insensitive`` / ``not_beaten``: ``compare``'s default tolerances
#: (docs/compare.md), fixed before any claim was written and the same for every claim.
DEFAULT_MARGIN_REL = 0.10
DEFAULT_MARGIN_PTS = 2.0
VERDICTS = ("holds", "contradicted", "inconclusive", "unconverged", "rows missing", "not run", "descriptive")
#: The family-wise procedure the verdicts are read under by default (``scoring.multiplicity``).
DEFAULT_ADJUST = "holm"
#: The version of the rules a verdict is read by: named in every output, so outputs of older rules
#: (no family-wise procedure, no regime check, CHANGELOG 0.4.0) are not mistaken for these.
RULES_VERSION = "claims-rules 2"
#: The keys of one row of ``scrbench claims --json`` (and the columns of ``ClaimResults.rows``, in order).
ROW_KEYS = ["id", "scope", "verdict", "verdict_unadjusted", "a_value", "b_value", "diff", "ci_low", "ci_high",
            "p_value", "p_adjusted", "n_seeds_a", "n_seeds_b", "basis"]
_KEYS = {"id", "source", "text", "kind", "a", "b", "others", "group", "figure", "over", "margin", "dataset", "by",
         "tolerance", "relative", "descriptive", "gt"}
_MAX_CLAIMS_BYTES = 1 << 20
#: Unicode categories a claim id may not hold: controls (ANSI escapes start with one), format characters
#: (the bidirectional overrides and isolates), separators, private-use, surrogates and unassigned.
_BAD_ID_CATEGORIES = ("Cc", "Cf", "Co", "Cs", "Cn", "Zs", "Zl", "Zp")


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
    for ``on_par`` / ``insensitive`` / ``not_beaten``, a fraction of the two values' mean for medians,
    sizes and times, percentage points for shares; ``by`` and ``tolerance``: a ``magnitude`` claim's
    expected A - B and how far from it the difference may lie (the figure's unit, or fractions of B's
    value when ``relative``); ``descriptive``: pre-registered as shown, not judged (outside the
    family); ``gt``: the pseudo ground truth the claim is about (``sfm``, ``dslam``)."""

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
    by: float | None = None
    tolerance: float | None = None
    relative: bool = False
    descriptive: bool = False
    gt: str | None = None
    file: str = field(default="", compare=False)

    @property
    def methods(self) -> tuple[str, ...]:
        if self.kind in ("better", "on_par", "magnitude"):
            return (self.a, self.b)
        if self.kind in ("best", "not_beaten"):
            return (self.a, *self.others)
        return self.group

    def pairs(self) -> list[tuple[str, str]]:
        """The (A, B) pairs the claim is made of."""
        if self.kind in ("better", "on_par", "magnitude"):
            return [(self.a, self.b)]
        if self.kind in ("best", "not_beaten"):
            return [(self.a, other) for other in self.others]
        return list(combinations(self.group, 2))

    @property
    def pair_kind(self) -> str:
        """How one pair is read: ``better`` (one line: A's side of it) or ``on_par`` (a band around a
        centre). ``not_beaten`` is a ``better`` against a line moved by the margin to B's side,
        ``magnitude`` an ``on_par`` around ``by`` (``shift``)."""
        return "better" if self.kind in ("better", "best", "not_beaten") else "on_par"

    def _margin_units(self, a_value: float, b_value: float) -> float:
        if self.figure.endswith("_pct"):
            return DEFAULT_MARGIN_PTS if self.margin is None else float(self.margin)
        rel = DEFAULT_MARGIN_REL if self.margin is None else float(self.margin)
        scale = (abs(a_value) + abs(b_value)) / 2
        return rel * scale if math.isfinite(scale) else 0.0

    def _of_b(self, value: float, b_value: float) -> float:
        if not self.relative:
            return value
        return value * abs(b_value) if math.isfinite(b_value) else math.nan

    def allowed(self, a_value: float, b_value: float) -> float:
        """The half-width of an ``on_par`` pair's band in the figure's unit (0 for one-line kinds)."""
        if self.pair_kind == "better":
            return 0.0
        if self.kind == "magnitude":
            return self._of_b(float(self.tolerance or 0.0), b_value)
        return self._margin_units(a_value, b_value)

    def shift(self, a_value: float, b_value: float) -> float:
        """Where the claim's line (or band centre) lies on A - B, in the figure's unit: 0, except
        ``magnitude`` (``by``) and ``not_beaten`` (the margin on B's side: A may trail by it)."""
        if self.kind == "magnitude":
            return self._of_b(float(self.by or 0.0), b_value)
        if self.kind == "not_beaten":
            sign = 1.0 if higher_is_better(self.figure) else -1.0
            return -sign * self._margin_units(a_value, b_value)
        return 0.0

    def margin_text(self) -> str:
        if self.kind == "magnitude":
            unit = " of B" if self.relative else ""
            scale = 100 if self.relative else 1
            pct = " %" if self.relative else ""
            return f"A - B = {scale * (self.by or 0):+g}{pct}{unit} ± {scale * (self.tolerance or 0):g}{pct}{unit}"
        if self.pair_kind == "better" and self.kind != "not_beaten":
            return ""
        if self.figure.endswith("_pct"):
            text = f"{DEFAULT_MARGIN_PTS if self.margin is None else self.margin:g} points"
        else:
            text = f"{100 * (DEFAULT_MARGIN_REL if self.margin is None else self.margin):g}%"
        return f"A may trail by {text}" if self.kind == "not_beaten" else f"±{text}"

    def line_text(self, a_value: float, b_value: float) -> str:
        """The claim's line or band in the figure's unit for a pair with these values."""
        if self.kind == "magnitude":
            centre, half = self.shift(a_value, b_value), self.allowed(a_value, b_value)
            return f"= [{_fmt(centre - half)}, {_fmt(centre + half)}]"
        if self.kind == "not_beaten":
            return f"= {_fmt(abs(self.shift(a_value, b_value)))}"
        return f"= {_fmt(self.allowed(a_value, b_value))}"

    def statement(self) -> str:
        """What is tested, in words: the methods, the kind and the figure with its threshold."""
        figure = describe_figure(self.figure)
        if self.kind == "better":
            return f"{self.a} better than {self.b} on {figure}"
        if self.kind == "best":
            return f"{self.a} better than each of {', '.join(self.others)} on {figure}"
        if self.kind == "not_beaten":
            return f"{self.a} not beaten by any of {', '.join(self.others)} on {figure} ({self.margin_text()})"
        if self.kind == "on_par":
            return f"{self.a} on par with {self.b} on {figure} (margin {self.margin_text()})"
        if self.kind == "magnitude":
            return f"{self.a} - {self.b} on {figure}: {self.margin_text()}"
        return f"{', '.join(self.group)} within a margin of each other on {figure} ({self.margin_text()})"


def describe_figure(figure: str) -> str:
    """A figure in words, with its threshold and direction: what the output names beside a claim."""
    fixed = {"median_t_cm": "median translation error (cm, lower is better)",
             "median_r_deg": "median rotation error (deg, lower is better)",
             "localized_pct": "share of queries localized (%, higher is better)",
             "size_mib": "model size (MiB, lower is better)", "mapping_s": "mapping time (s, lower is better)",
             "mean_query_s": "mean time per query (s, lower is better)"}
    if figure in fixed:
        return fixed[figure]
    if figure.startswith("recall_") and figure.endswith("_pct"):
        name = figure[len("recall_"):-len("_pct")]
        try:
            (th,) = get_thresholds([name])
            limits = f"{100 * th.t_m:g} cm and {th.r_deg:g} deg"
        except ScrbenchError:
            limits = name
        return f"recall at {name} (queries under {limits}, %, higher is better)"
    return figure


# -- reading ---------------------------------------------------------------------------------------------


def _names(value: Any, key: str, fail) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        fail(f"{key} must be a method name or a non-empty list of them")
    return tuple(value)


def _good_id(cid: Any) -> str | None:
    """``cid`` when it can name a claim (a string of at most 100 characters without spaces or the
    characters ``_BAD_ID_CATEGORIES`` names), else None."""
    if not isinstance(cid, str) or not cid.strip() or len(cid) > 100:
        return None
    if any(ch.isspace() or unicodedata.category(ch) in _BAD_ID_CATEGORIES for ch in cid):
        return None
    return cid


def _number(raw: dict, key: str, fail, *, low: float | None = 0.0) -> float | None:
    """``raw[key]`` as a finite number (at least ``low`` when given), None when absent."""
    value = raw.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or (low is not None and value < low):
        fail(f"{key} must be a finite number{f' >= {low:g}' if low is not None else ''}, got {value!r}")
    return float(value)


_NEEDS = {"better": ("a", "b"), "on_par": ("a", "b"), "magnitude": ("a", "b"), "best": ("a", "others"),
          "not_beaten": ("a", "others"), "insensitive": ("group",)}


def _parse_claim(raw: Any, index: int, path: Path, methods: set[str] | None, figures: set[str]) -> Claim:
    if not isinstance(raw, dict):
        raise DataError(path, f"claim #{index + 1}: a [[claim]] table is expected, got {type(raw).__name__}")
    cid = _good_id(raw.get("id"))
    label = f"claim {cid!r}" if cid is not None else f"claim #{index + 1}"

    def fail(problem: str) -> NoReturn:
        raise DataError(path, f"{label}: {problem}")

    if cid is None:
        fail("id must be a non-empty name without spaces, control, format (bidirectional) or unassigned "
             "characters (at most 100 characters)")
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
    needs = _NEEDS[kind]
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
    margin = _number(raw, "margin", fail)
    if margin is not None:
        if kind not in ("on_par", "insensitive", "not_beaten"):
            fail(f"a {kind} claim takes no margin (only on_par, insensitive and not_beaten do)")
        if not figure.endswith("_pct") and margin >= 1:
            fail(f"margin {margin:g} is a fraction of the values for {figure} (e.g. 0.1 for 10 %)")
    by, tolerance = _number(raw, "by", fail, low=None), _number(raw, "tolerance", fail)
    relative = raw.get("relative", False)
    if not isinstance(relative, bool):
        fail(f"relative must be true or false, got {relative!r}")
    if kind == "magnitude":
        if by is None or tolerance is None:
            fail("a magnitude claim needs by (the expected A - B) and tolerance (how far from it it may lie)")
        if relative and figure.endswith("_pct"):
            fail(f"a relative magnitude cannot apply to {figure}: a share's difference is in points (drop relative)")
    else:
        for key in ("by", "tolerance", "relative"):
            if key in raw:
                fail(f"a {kind} claim takes no {key} (only magnitude does)")
    descriptive = raw.get("descriptive", False)
    if not isinstance(descriptive, bool):
        fail(f"descriptive must be true or false, got {descriptive!r}")
    gt = raw.get("gt")
    if gt is not None and gt not in GROUND_TRUTHS:
        fail(f"unknown gt {gt!r}; known: {', '.join(GROUND_TRUTHS)}")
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
                 over=over, margin=margin, dataset=dataset, by=by, tolerance=tolerance, relative=relative,
                 descriptive=descriptive, gt=gt, file=str(path), **fields)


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
        data = parse_toml(text, path, "not a TOML claims file")  # nested too deeply included: one line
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
    """One pair on one scope: values, A - B, its interval, the verdict of the interval alone and the
    seeds that would settle it, the decision's p-value (``scoring.multiplicity``: against the line the
    claim draws) and, once the family is adjusted, its adjusted p-value and verdict."""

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
    p_value: float = math.nan
    p_adjusted: float = math.nan
    adjusted: str = ""  # the verdict under the family's procedure ("" until adjusted)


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
        #: (first, second, scene) -> which runs' per-query rows are gone (a summary without its queries)
        self.rows_missing: dict[tuple[str, ...], str] = {}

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

    def units(self, a: str, b: str, scene: str, figure: str) -> tuple[int | None, bool]:
        """(the resampling units of the pair's queries on ``scene``, too few of them to resample) of a
        pair ``samples`` drew: what the verdict rule's floor interval counts as trials; (None, False)
        for a figure of whole runs (drawn over seeds, no queries)."""
        if figure in RUN_FIGURES:
            return None, False
        first, second = sorted((a, b))
        diff, ok = self._query.get((first, second, scene, figure), (None, False))
        if not ok or diff is None:
            return None, False
        return (int(diff.n_units) or None), bool(diff.too_few)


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
        gone = _rows_gone(first, g_first, ef) + _rows_gone(second, g_second, es)
        if gone:
            self.rows_missing[(first, second, scene)] = (f"per-query rows missing from the store for {'; '.join(gone)} "
                                                         "(their summaries remain): nothing to resample")
            return None, False
        diff = query_difference(es, ef, level=self.level, n_resamples=self.n_resamples, seed=seed, figures=[figure])
        if cache_key is not None:
            self.store.store_derived(cache_key, diff.to_bytes())
        return diff, True


def _rows_gone(method: str, group: pd.DataFrame, errors: Sequence[pd.DataFrame]) -> list[str]:
    """The runs of ``group`` whose per-query rows are fewer than the queries their summary counts."""
    counts = group["n_queries"] if "n_queries" in group.columns else pd.Series(math.nan, index=group.index)
    gone = []
    for rid, seed, n, rows in zip(group["run_id"], group["seed"], counts, errors, strict=True):
        expected = int(n) if pd.notna(n) else 0
        if len(rows) == 0 or len(rows) < expected:
            gone.append(f"{method} seed {seed} (run {int(rid)}: {len(rows)} of {expected} rows)")
    return gone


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
    units: list[tuple[int | None, bool]] = []
    for scene in scenes:
        for method in (a, b):
            if (method, scene) not in data.groups:
                return f"{method} has no done run on {scene}"
        va, vb = data.values(a, scene, claim.figure), data.values(b, scene, claim.figure)
        if not va or not vb:
            return f"{a if not va else b} has no {claim.figure} on {scene}"
        drawn = data.samples(a, b, scene, claim.figure)
        if drawn is None:
            gone = data.rows_missing.get(tuple(sorted((a, b))) + (scene,))
            return _RowsMissing(gone) if gone else f"no per-query errors for {a} or {b} on {scene}"
        values_a.append(_mean(va))
        values_b.append(_mean(vb))
        parts.append(drawn[0])
        bases.append(drawn[1])
        seeds.append((len(va), len(vb)))
        units.append(data.units(a, b, scene, claim.figure))
    a_value, b_value = _mean(values_a), _mean(values_b)
    with np.errstate(invalid="ignore"):
        samples = np.mean(np.stack(parts), axis=0)
    samples = np.where(np.isnan(samples), 0.0, samples)
    ci = _interval(samples, data.level)
    diff = _minus(a_value, b_value)
    n_seeds = (min(s[0] for s in seeds), min(s[1] for s in seeds))
    # the verdict rule reads A - B measured from the claim's line (0, or a magnitude's centre, or a
    # not-beaten claim's margin); the row shows A - B itself
    shift = claim.shift(a_value, b_value)
    # the floor rule's trials: every scene's resampling units (an average is over all of them); too few
    # blocks in any scene leaves the pair undecided
    counts = [u for u, _ in units]
    trials = sum(c for c in counts if c is not None) if all(c is not None for c in counts) else None
    verdict, needed, adv, note = _pair_verdict(claim, a_value, b_value, diff - shift, (ci[0] - shift, ci[1] - shift),
                                               min(n_seeds), units=trials, too_few=any(f for _, f in units),
                                               level=data.level)
    basis = bases[0] if len(bases) == 1 else f"mean over {len(scenes)} scenes of each scene's {bases[0]}"
    if note:
        basis += f"; {note}"
    return PairResult(a, b, a_value, b_value, diff, ci, verdict, n_seeds, basis, needed, adv,
                      p_value=_decision_p(claim, samples - shift, a_value, b_value))


class _RowsMissing(str):
    """Why a pair cannot be judged when its runs' per-query rows are gone from the store (a summary
    without the queries behind it): the scope's verdict is ``rows missing``, never an interval of zeros."""


def _decision_p(claim: Claim, shifted: np.ndarray, a_value: float, b_value: float) -> float:
    """The p-value of one pair's decision (``scoring.multiplicity``), from the samples of A - B
    measured from the claim's line: one line for ``better`` kinds (the advantage's sign), a band
    of half-width ``allowed`` for ``on_par`` kinds."""
    if claim.pair_kind == "better":
        sign = 1.0 if higher_is_better(claim.figure) else -1.0
        return p_beyond(sign * shifted)
    return p_within(shifted, claim.allowed(a_value, b_value))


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


@dataclass
class _Scope:
    """One scope of a claim (a scene, the average) before the family is adjusted: its pairs' results,
    or the verdict that keeps it from being judged (``not run``, ``rows missing``, ``unconverged``,
    ``descriptive``) with the reason; ``decides``: its pairs are decisions of the family."""

    claim: Claim
    scope: str
    pairs: list[PairResult] = field(default_factory=list)
    verdict: str = ""
    basis: str = ""
    notes: list[str] = field(default_factory=list)  # said after the basis (the regime)
    decides: bool = False
    judged_as: str = ""  # said first: which stored scene stands for the one the claim names


def _regime(claim: Claim, scenes: Sequence[str], data: PairSamples) -> tuple[list[str], int]:
    """(the runs of the claim's methods on ``scenes`` whose regime check failed, named with the failed
    checks; how many runs have no regime verdict). Only ``runs.extra["regime"]["ok"] is False`` fails
    (the regime contract: null or missing is unknown, judged and said)."""
    failed: list[str] = []
    unknown = 0
    for scene in scenes:
        for method in dict.fromkeys(claim.methods):
            group = data.groups.get((method, scene))
            if group is None:
                continue
            extras = group["extra"] if "extra" in group.columns else [None] * len(group)
            for seed, extra in zip(group["seed"], extras, strict=True):
                regime = run_regime(extra if isinstance(extra, dict) else {})
                if regime["ok"] is False:
                    names = regime["failed"] or ["a check"]
                    failed.append(f"{method} on {scene} seed {seed} failed {', '.join(names)}")
                elif regime["ok"] is not True:
                    unknown += 1
    return failed, unknown


def _tables_recall(claim: Claim, scenes: Sequence[str], data: PairSamples) -> str | None:
    """The recall the suite's tables show on these scenes (``indoor_recall``, recorded with each run)
    when a recall claim is on another one: the demo's rooms show 50cm/5deg, the paper's claims 5cm/5deg."""
    if not (claim.figure.startswith("recall_") and claim.figure.endswith("_pct")):
        return None
    found: set[str] = set()
    for scene in scenes:
        for method in claim.methods:
            group = data.groups.get((method, scene))
            if group is not None and "extra" in group.columns:
                found |= {r for r in map(recorded_indoor_recall, group["extra"]) if r is not None}
    others = sorted(r for r in found if f"recall_{r}_pct" != claim.figure)
    return ", ".join(others) or None


def _judge_scope(claim: Claim, scope: str, scenes: Sequence[str], data: PairSamples, *, decides: bool,
                 allow_unconverged: bool, judged_as: str = "") -> _Scope:
    out = _Scope(claim, scope, decides=decides and not claim.descriptive, judged_as=judged_as)
    judged = [_judge_pair(claim, a, b, scenes, data) for a, b in claim.pairs()]
    missing = [j for j in judged if isinstance(j, str)]
    if missing:
        gone = [j for j in missing if isinstance(j, _RowsMissing)]
        out.verdict = "rows missing" if gone else "not run"
        out.basis = f"{out.verdict}: " + "; ".join(dict.fromkeys(gone or missing))
        out.basis = "; ".join(filter(None, [judged_as, out.basis]))
        out.decides = False
        return out
    out.pairs = judged  # type: ignore[assignment]
    failed, unknown = _regime(claim, scenes, data)
    if failed and not allow_unconverged:
        out.verdict, out.decides = "unconverged", False
        out.basis = ("unconverged: " + "; ".join(failed[:3]) + (f"; {len(failed) - 3} more" if len(failed) > 3 else "")
                     + " (--allow-unconverged judges it)")
        return out
    if failed:
        out.notes.append(f"out of regime, judged (--allow-unconverged): {len(failed)} run(s), first {failed[0]}")
    elif unknown:
        out.notes.append("regime unknown")
    shown = _tables_recall(claim, scenes, data)
    if shown:
        out.notes.append(f"the suite's tables show recall at {shown} here; this claim is on {claim.figure}")
    if claim.descriptive:
        out.verdict = "descriptive"
        out.basis = "descriptive (pre-registered): shown, not judged"
    return out


def _scope_rows(scope: _Scope, alpha: float, procedure: str) -> dict[str, Any]:
    claim = scope.claim
    if not scope.pairs:
        return _row(claim, scope.scope, scope.verdict, basis=scope.basis, unadjusted=scope.verdict)
    unadjusted, _, needed_alone = _combine(claim, scope.pairs)
    if scope.decides:
        verdict, r, needed = _combine(claim, [replace(p, verdict=p.adjusted) for p in scope.pairs])
    else:
        verdict, r, needed = _combine(claim, scope.pairs)
    basis = r.basis
    if len(scope.pairs) > 1:
        basis = f"{r.a} vs {r.b} ({len(scope.pairs)} pairs): {basis}"
    if claim.margin_text():
        basis += f"; {claim.margin_text()} ({claim.line_text(r.a_value, r.b_value)})"
    if scope.verdict:  # unconverged or descriptive: shown with its numbers, not judged
        row = _row(claim, scope.scope, scope.verdict, r.a_value, r.b_value, r.diff, r.ci, r.n_seeds,
                   "; ".join(filter(None, [scope.judged_as, scope.basis, basis, *scope.notes])), None,
                   unadjusted=scope.verdict)
        return row
    if verdict == "inconclusive":
        if unadjusted != "inconclusive":
            basis += (f"; {unadjusted} at its own level (p = {_p(r.p_value)}), not under {procedure} over the "
                      f"family (adjusted p = {_p(r.p_adjusted)} >= {alpha:g})")
            needed = None
        else:
            # the seeds that would settle it are those of the pairs inconclusive at their own level
            needed = needed_alone
            basis += (f"; about {needed} seeds per method would settle it" if needed is not None
                      else "; more seeds alone would not settle it")
            withdrawn = sum(p.verdict != p.adjusted for p in scope.pairs) if scope.decides else 0
            if withdrawn:
                basis += f"; {withdrawn} other pair(s) decisive at their own level, not under {procedure}"
    if not scope.decides:
        basis += "; not in the family (the claim is over the average)"
    row = _row(claim, scope.scope, verdict, r.a_value, r.b_value, r.diff, r.ci, r.n_seeds,
               "; ".join(filter(None, [scope.judged_as, basis, *scope.notes])), needed, unadjusted=unadjusted,
               p_value=r.p_value,
               p_adjusted=r.p_adjusted if scope.decides else math.nan)
    row["advantage"] = r.advantage
    return row


def _p(value: float) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.2g}"


def _row(claim: Claim, scope: str, verdict: str, a_value=math.nan, b_value=math.nan, diff=math.nan,
         ci=(math.nan, math.nan), n_seeds=(0, 0), basis: str = "", seeds_needed: int | None = None, *,
         unadjusted: str = "", p_value: float = math.nan, p_adjusted: float = math.nan) -> dict[str, Any]:
    return {"id": claim.id, "scope": scope, "verdict": verdict, "verdict_unadjusted": unadjusted or verdict,
            "a_value": a_value, "b_value": b_value, "diff": diff, "ci_low": ci[0], "ci_high": ci[1],
            "p_value": p_value, "p_adjusted": p_adjusted, "n_seeds_a": n_seeds[0], "n_seeds_b": n_seeds[1],
            "basis": basis, "seeds_needed": seeds_needed, "advantage": math.nan}


def _scene_ground_truths(runs: pd.DataFrame) -> dict[str, set[str]]:
    """Stored scene -> the ground-truth slugs its runs recorded (``extra["gt_source"]``: ``SfM`` -> ``sfm``)."""
    found: dict[str, set[str]] = {}
    extras = runs["extra"] if "extra" in runs.columns else [None] * len(runs)
    for scene, extra in zip(runs["scene"], extras, strict=True):
        source = extra.get("gt_source") if isinstance(extra, dict) else None
        slugs = found.setdefault(str(scene), set())
        if isinstance(source, str) and source:
            slugs.add("".join(ch for ch in source.lower() if ch.isalnum()))
    return found


def _under_gt(scene: str, slugs: set[str], gt: str) -> bool:
    """Whether a stored scene holds poses scored against ground truth ``gt``: what its runs recorded,
    else its name's ``-<gt>`` suffix (the name ``prepare`` gives under pose files)."""
    return gt in slugs if slugs else scene.endswith(f"-{gt}")


def judged_scenes(claim: Claim, runs: pd.DataFrame) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
    """([(stored scene judged, note)], [(scene the claim names that the runs lack, how it is missing)]).
    The note says which stored scene stands for a named one (``stairs`` judged as ``stairs-sfm``, under
    ``gt = "sfm"``); a missing one names the store's twins under other ground truths."""
    present: dict[str, str] = {}
    for scene, dataset in runs[["scene", "dataset"]].drop_duplicates().itertuples(index=False):
        present.setdefault(str(scene), str(dataset))
    truths = _scene_ground_truths(runs)
    if isinstance(claim.over, tuple):
        judged, absent = [], []
        for name in claim.over:
            options = [name] if claim.gt is None else [name, f"{name}-{claim.gt}"]
            hit = next((s for s in options if s in present
                        and (claim.gt is None or _under_gt(s, truths.get(s, set()), claim.gt))), None)
            if hit is not None:
                judged.append((hit, "" if hit == name else f"{name} judged as stored scene {hit} "
                               f"({GROUND_TRUTHS[claim.gt or '']} ground truth)"))
                continue
            twins = [s for s in sorted(present) if s.startswith(f"{name}-") and s[len(name) + 1:] in GROUND_TRUTHS]
            hint = f" (it holds {', '.join(twins)}: name the ground truth with gt = \"...\")" if twins else ""
            absent.append((name, f"{name}{hint}" if claim.gt is None else f"{name} under {claim.gt}{hint}"))
        return judged, absent
    scenes = sorted(present)
    if claim.dataset is not None:
        scenes = [s for s in scenes if claim.dataset in stand_in(s, present[s])]
    if claim.gt is not None:
        scenes = [s for s in scenes if _under_gt(s, truths.get(s, set()), claim.gt)]
    return [(s, "") for s in scenes], []


def claim_scenes(claim: Claim, runs: pd.DataFrame) -> tuple[list[str], list[str]]:
    """(the stored scenes the claim covers, the scenes it names that the runs lack)."""
    judged, absent = judged_scenes(claim, runs)
    return [s for s, _ in judged], [name for name, _ in absent]


def _claim_scopes(claim: Claim, data: PairSamples, allow_unconverged: bool) -> list[_Scope]:
    """The scopes of one claim: one per scene, then the average where the claim is over it."""
    judged, absent = judged_scenes(claim, data.side.runs)
    scenes = [s for s, _ in judged]
    over_each = claim.over != "average"
    scopes = [_judge_scope(claim, scene, [scene], data, decides=over_each, allow_unconverged=allow_unconverged,
                           judged_as=note) for scene, note in judged]
    scopes += [_Scope(claim, name, verdict="not run", basis=f"not run: no runs on scene {why}") for name, why in absent]
    if not scenes and not absent:
        where = f"standing in for {claim.dataset}" if claim.dataset else "in these runs"
        where += f" under the {claim.gt} ground truth" if claim.gt else ""
        scopes.append(_Scope(claim, "claim", verdict="not run", basis=f"not run: no scene {where}"))
    elif claim.over == "average":
        scopes.append(_judge_scope(claim, "average", scenes, data, decides=True, allow_unconverged=allow_unconverged)
                      if scenes else _Scope(claim, "average", verdict="not run", basis="not run"))
    return scopes


#: How the verdicts of an ``each`` claim's scenes make the claim's: the first that applies.
def _each_verdict(verdicts: Sequence[str]) -> str:
    if not verdicts:
        return "not run"
    if all(v == "descriptive" for v in verdicts):
        return "descriptive"
    if "contradicted" in verdicts:
        return "contradicted"
    if all(v == "holds" for v in verdicts):
        return "holds"
    for verdict in ("unconverged", "rows missing", "inconclusive"):
        if verdict in verdicts:
            return verdict
    return "not run"


def _claim_rows(claim: Claim, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The claim's rows with its own (scope ``claim``) appended: the average's for ``over = "average"``,
    else the verdict over its scenes, with the numbers of the scene that decides it (the one closest to
    failing among those with the claim's verdict)."""
    if rows and rows[-1]["scope"] == "claim":
        return rows
    if claim.over == "average":
        return [*rows, {**rows[-1], "scope": "claim"}]
    verdicts = [r["verdict"] for r in rows]
    verdict = _each_verdict(verdicts)
    unadjusted = _each_verdict([r["verdict_unadjusted"] for r in rows])
    candidates = [r for r in rows if r["verdict"] == verdict]
    ranked = [r for r in candidates if math.isfinite(r.get("advantage", math.nan))]
    deciding = min(ranked, key=lambda r: r["advantage"]) if ranked else candidates[0]
    counts = {v: verdicts.count(v) for v in VERDICTS if verdicts.count(v)}
    summary = ", ".join(f"{n} {v}" for v, n in counts.items())
    return [*rows, {**deciding, "scope": "claim", "verdict": verdict, "verdict_unadjusted": unadjusted,
                    "basis": f"each of {len(rows)} scene(s): {summary}; decided by {deciding['scope']}: "
                             f"{deciding['basis']}"}]


def judge_claim(claim: Claim, data: PairSamples, *, allow_unconverged: bool = False) -> list[dict[str, Any]]:
    """The rows of one claim judged on its own (a family of its decisions alone, ``procedure = none``)."""
    scopes = _claim_scopes(claim, data, allow_unconverged)
    _adjust_family(scopes, "none", 1 - data.level)
    return _claim_rows(claim, [_scope_rows(s, 1 - data.level, "none") for s in scopes])


def _adjust_family(scopes: Sequence[_Scope], procedure: str, alpha: float) -> int:
    """Adjust the p-values of every decision of ``scopes`` (each pair of each deciding, judged scope)
    together and set each pair's adjusted verdict: the interval's verdict where the adjusted p-value
    is below ``alpha``, else inconclusive (adjusting only ever withdraws a decision). Returns the
    family's size."""
    members = [(s, i) for s in scopes if s.decides and not s.verdict for i in range(len(s.pairs))]
    adjusted = adjust([s.pairs[i].p_value for s, i in members], procedure)
    for (s, i), p_adj in zip(members, adjusted, strict=True):
        pair = s.pairs[i]
        verdict = pair.verdict
        if procedure != "none" and verdict in ("holds", "contradicted") and not p_adj < alpha:
            verdict = "inconclusive"
        s.pairs[i] = replace(pair, p_adjusted=p_adj, adjusted=verdict)
    for s in scopes:
        s.pairs = [p if p.adjusted else replace(p, adjusted=p.verdict) for p in s.pairs]
    return len(members)


@dataclass
class ClaimResults:
    """The judged claims: ``rows`` (``ROW_KEYS`` plus ``seeds_needed``), the claims, and the settings:
    the family-wise ``procedure`` the verdicts were read under and the family's size."""

    claims: list[Claim]
    rows: pd.DataFrame
    source: str
    level: float = DEFAULT_LEVEL
    n_resamples: int = DEFAULT_RESAMPLES
    procedure: str = DEFAULT_ADJUST
    n_decisions: int = 0
    allow_unconverged: bool = False

    @property
    def contradicted(self) -> list[str]:
        summary = self.rows[self.rows["scope"] == "claim"]
        return list(summary.loc[summary["verdict"] == "contradicted", "id"])

    def summary_counts(self) -> dict[str, int]:
        summary = self.rows[self.rows["scope"] == "claim"]
        return {v: int((summary["verdict"] == v).sum()) for v in VERDICTS}

    def rules(self) -> str:
        """The rules these verdicts were read by, in one line: their version, the harness version, the
        interval, the family-wise procedure and the regime rule (every output names them)."""
        alpha = 1 - self.level
        family = (f"verdicts under {PROCEDURES[self.procedure]} over the {self.n_decisions} decisions of these claims "
                  f"at {alpha:g}, the interval's own verdict beside them" if self.procedure != "none"
                  else "each decision at its own level (no family-wise procedure)")
        regime = ("runs out of their regime judged (--allow-unconverged)" if self.allow_unconverged
                  else "claims on runs out of their regime unconverged")
        text = (f"{RULES_VERSION} (scrbench {__version__}): {100 * self.level:g} % intervals, {self.n_resamples} "
                f"resamples; {family}; p-values from the bootstrap samples against the claim's line; {regime}")
        if self.procedure == "holm" and not holm_floor_ok(self.n_decisions, self.n_resamples, alpha):
            text += (f"; with {self.n_resamples} resamples no p-value can pass Holm's first threshold "
                     f"{alpha / self.n_decisions:.2g}: raise --resamples")
        return text

    def to_records(self) -> list[dict[str, Any]]:
        """The ``--json`` rows: exactly ``ROW_KEYS``, non-finite numbers as null."""

        return [{k: figure_value(row[k]) for k in ROW_KEYS} for row in self.rows.to_dict(orient="records")]

    def table(self) -> pd.DataFrame:
        """One line per claim and scope, for the tables folder and the report: the claim's words, the
        methods, the figure, values, A - B with its interval, the verdicts, p-values and the basis."""
        by_id = {c.id: c for c in self.claims}
        rows = []
        for r in self.rows.to_dict(orient="records"):
            c = by_id[r["id"]]
            rows.append({"id": r["id"], "source": c.source, "text": c.text, "kind": c.kind,
                         "methods": ", ".join(c.methods), "figure": c.figure, "tested": c.statement(),
                         "scope": r["scope"], "verdict": r["verdict"], "verdict_unadjusted": r["verdict_unadjusted"],
                         "a_value": r["a_value"], "b_value": r["b_value"], "diff": r["diff"],
                         "ci_low": r["ci_low"], "ci_high": r["ci_high"], "p_value": r["p_value"],
                         "p_adjusted": r["p_adjusted"], "n_seeds_a": r["n_seeds_a"],
                         "n_seeds_b": r["n_seeds_b"], "seeds_needed": r["seeds_needed"], "basis": r["basis"]})
        return pd.DataFrame(rows, columns=TABLE_COLUMNS)

    def to_markdown(self) -> str:
        counts = self.summary_counts()
        head = (f"# Claims: {len(self.claims)} judged on {escape_md(self.source)}\n\n"
                + ", ".join(f"{n} {v}" for v, n in counts.items() if n or v in VERDICTS[:4]) + "\n\n"
                f"Rules: {escape_md(self.rules())}\n")
        said = ["", "| claim | tests | the paper says | source |", "| --- | --- | --- | --- |"]
        for c in self.claims:
            said.append(f"| {escape_md(c.id)} | {escape_md(c.statement())}{' (descriptive)' if c.descriptive else ''} "
                        f"| {escape_md(c.text)} | {escape_md(c.source)} |")
        adj = {"holm": "Holm", "bh": "BH", "none": "none"}[self.procedure]
        lines = [head, *said, "", f"| claim | scope | verdict ({adj}) | unadjusted | A | B | A - B | CI | p | "
                 f"p ({adj}) | seeds A/B | basis |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- "
                 "| --- | --- |"]
        for r in self.rows.itertuples(index=False):
            ci = "-" if math.isnan(r.ci_low) else f"[{_signed(r.ci_low)}, {_signed(r.ci_high)}]"
            verdict = f"**{r.verdict}**" if r.scope == "claim" else r.verdict
            lines.append(f"| {escape_md(r.id)} | {escape_md(r.scope)} | {verdict} | {r.verdict_unadjusted} | "
                         f"{_fmt(r.a_value)} | {_fmt(r.b_value)} | {_signed(r.diff)} | {ci} | {_p(r.p_value)} | "
                         f"{_p(r.p_adjusted)} | {r.n_seeds_a}/{r.n_seeds_b} | {escape_md(r.basis)} |")
        return "\n".join(lines) + "\n"


TABLE_COLUMNS = ["id", "source", "text", "kind", "methods", "figure", "tested", "scope", "verdict",
                 "verdict_unadjusted", "a_value", "b_value", "diff", "ci_low", "ci_high", "p_value", "p_adjusted",
                 "n_seeds_a", "n_seeds_b", "seeds_needed", "basis"]
#: Characters that start Markdown (or HTML) inside a table cell: escaped with a backslash.
_MD_SPECIAL = re.compile(r"([\\`*\[\]<>|~&#!])")
#: An underscore that could open or close emphasis (not inside a word: ``synthetic_outdoor`` stays).
_MD_UNDERSCORE = re.compile(r"(?<![A-Za-z0-9])_|_(?![A-Za-z0-9])")


def escape_md(text: object) -> str:
    """A cell of a Markdown table, safe to render: control and format characters (ANSI escapes, the
    bidirectional overrides) replaced by U+FFFD, line breaks by spaces, and the characters that start
    Markdown or HTML (pipes, emphasis, links, tags, entities) escaped, so a name or a sentence from a
    claims file or a store shows as written and cannot break the table or inject markup."""
    return _MD_UNDERSCORE.sub(r"\\_", _MD_SPECIAL.sub(r"\\\1", visible(text)))


def visible(text: object) -> str:
    """``text`` as it can be shown on one line without hidden effects: line breaks and tabs as spaces,
    control and format characters (ANSI escapes, the bidirectional overrides and isolates, zero-width
    characters) as U+FFFD. Markdown escapes it further (``escape_md``); HTML pages escape it as HTML."""
    out = []
    for ch in str(text):
        if ch in "\n\r\t":
            out.append(" ")
        elif unicodedata.category(ch) in ("Cc", "Cf"):
            out.append("\ufffd")
        else:
            out.append(ch)
    return "".join(out)


def judge_claims(claims: Sequence[Claim], side, *, level: float = DEFAULT_LEVEL,
                 n_resamples: int = DEFAULT_RESAMPLES, seed: int = DEFAULT_SEED,
                 samples: PairSamples | None = None, procedure: str = DEFAULT_ADJUST,
                 allow_unconverged: bool = False) -> ClaimResults:
    """Judge ``claims`` on one side's runs (``compare.Side``: one suite's latest done runs and their
    per-query errors), as one family under ``procedure`` (``holm``, ``bh``, ``none``: every judged
    decision of every claim; descriptive, unconverged and unjudged scopes are outside it).
    ``samples``: the bootstrap samples already drawn on these runs with these settings (the tables'
    marks, ``Separation.pair_samples``), so a pair is resampled once for both."""
    if not (0.0 < level < 1.0):
        raise ScrbenchError(f"--confidence must lie strictly between 0 and 1, got {level}")
    if procedure not in PROCEDURES:
        raise ScrbenchError(f"unknown multiplicity procedure {procedure!r}; known: {', '.join(PROCEDURES)}")
    data = samples
    if data is None or (data.level, data.n_resamples, data.seed) != (level, int(n_resamples), int(seed)):
        data = PairSamples(side, level=level, n_resamples=n_resamples, seed=seed)
    scopes = {claim.id: _claim_scopes(claim, data, allow_unconverged) for claim in claims}
    alpha = 1 - level
    n_decisions = _adjust_family([s for group in scopes.values() for s in group], procedure, alpha)
    rows: list[dict[str, Any]] = []
    for claim in claims:
        rows.extend(_claim_rows(claim, [_scope_rows(s, alpha, procedure) for s in scopes[claim.id]]))
    frame = pd.DataFrame(rows, columns=[*ROW_KEYS, "seeds_needed", "advantage"])
    frame["seeds_needed"] = frame["seeds_needed"].astype("Int64")
    return ClaimResults(list(claims), frame, side.label, level, int(n_resamples), procedure, n_decisions,
                        allow_unconverged)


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
                seed: int = DEFAULT_SEED, scenes: Sequence[str] | None = None, procedure: str = DEFAULT_ADJUST,
                allow_unconverged: bool = False) -> ClaimResults:
    """Judge ``claims`` on one suite of a store (its latest done runs per method, scene and seed), on
    ``scenes`` only when given (a claim's scenes and average are then those of the chosen ones).
    The paired samples are kept in the store as ``tables`` keeps them (``PairSamples`` with the
    store; the same keys, so a claim judged on the runs behind a table's marks reads their samples),
    and a run's per-query errors are read only for a pair not kept; a store that cannot be written
    is judged without keeping anything."""

    if not Path(store_path).is_file():
        raise ScrbenchError(f"{store_path}: results database not found")
    with ResultStore(store_path, migrate=False) as store:
        chosen = suite_of_store(store, suite)
        side = load_side(store, suite=chosen, scenes=list(scenes) if scenes else None, lazy=True)
        samples = PairSamples(side, level=level, n_resamples=n_resamples, seed=seed, store=store)
        return judge_claims(claims, side, level=level, n_resamples=n_resamples, seed=seed, samples=samples,
                            procedure=procedure, allow_unconverged=allow_unconverged)
