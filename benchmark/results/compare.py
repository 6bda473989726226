"""Regression comparison of two sets of runs that tells noise from change (docs/compare.md).

The two sides are either two files (every done run of each; a file is a store, or a baseline that
``scrbench baseline`` wrote), or two selections in one store (a suite name or a run id each). Per
side, the latest done run per (method, scene, seed) counts (``ResultStore.latest_runs``) and a figure
is the mean over seeds; rows are matched on (method, scene) (two single runs are matched to each
other).

How a figure is judged (``Rule``: a column pattern, which direction is better, a tolerance):

- accuracy figures (medians, recalls, localized share) with per-query errors on both sides: a
  bootstrap of NEW - BASE (``scoring.bootstrap.difference_samples``; paired over the queries when
  both sides ran on the same ones, over seeds too when there are several) gives the difference's
  confidence interval. ``regressed``: worse beyond the tolerance *and* the interval excludes zero;
  ``improved`` likewise; ``inconclusive``: neither, but the interval reaches past the tolerance on
  the worse side (a regression that large is not ruled out; the row says how many seeds per side
  would settle it); ``ok`` otherwise;
- without per-query errors on both sides, the tolerance alone decides (the row says so);
- times and throughputs (``mapping_s``, ``*_s``, ``*_per_s``): ratio tolerances, judged only where
  both sides ran on one and the same host (``info``, "not judged: different hosts", otherwise) *and*
  the machine ran at the same speed: each run records a calibration at its start (single-thread
  matmul GFLOP/s, ``perf.calibration``, in ``extra["machine"]``); where both sides have one and they
  differ by more than ``CALIBRATION_BAND``, the row is ``info``, "not judged: machine state differed
  (x vs y)" (a run on a loaded machine is not a slower method); the basis says which held;
  within-run ratios (``*_ratio`` of ``scrbench bench``) are judged wherever they ran;
- a (method, scene) of BASE missing or failed in NEW is a regression (``missing`` / ``failed``), one
  only in NEW is ``added``. Columns without a rule are shown (``info``), not judged.

The first matching rule wins; ``register_rule`` puts a rule in front (``COMPARE_RULES``).
"""

from __future__ import annotations

import fnmatch
import functools
import hashlib
import html
import importlib
import json
import math
import re
import sys
from collections.abc import Iterator, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from scrbench.benchmark.perf.calibration import calibrations_agree
from scrbench.benchmark.results.baseline import is_baseline_file, read_baseline
from scrbench.benchmark.results.regime import pair_line, pair_summary
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.bootstrap import (
    DEFAULT_LEVEL,
    DEFAULT_RESAMPLES,
    DEFAULT_SEED,
    RunDifference,
    Settle,
    accuracy_figures,
    at_bound,
    is_interval_key,
    newcombe_interval,
    query_difference,
    seeds_to_clear,
    settle,
    stream_seed,
)
from scrbench.errors import ScrbenchError
from scrbench.fingerprints import files_fingerprint
from scrbench.jsonsafe import figure_value
from scrbench.registry import Registry, caller_origin

#: Columns of ``ResultStore.runs()`` that are bookkeeping, not figures to compare.
NOT_FIGURES = {"run_id", "seed", "started_at", "finished_at", "model_bytes", "mapping_min", "n_seeds"}
#: Verdicts that make ``scrbench compare`` exit 1.
FAILING = ("regressed", "missing", "failed")
#: The order the headline counts verdicts in: what fails first, then what needs a look, then the rest.
VERDICT_ORDER = ("regressed", "missing", "failed", "inconclusive", "improved", "added", "ok", "identical", "info")
#: Loads (1-minute load average per core, at the runs' start) further apart than this make two runs'
#: times "not comparable": on a loaded machine a run's time says how busy the machine was.
LOAD_BAND = 1.0
#: Columns of ``Comparison.rows``.
COLUMNS = ["method", "scene", "figure", "base", "new", "delta", "ratio", "ci_low", "ci_high", "kind", "tolerance",
           "allowed", "verdict", "basis", "seeds_needed", "n_seeds_base", "n_seeds_new", "note", "settle"]


@dataclass(frozen=True)
class Rule:
    """How a figure is judged. ``kind``: ``abs`` (tolerance in the figure's unit), ``rel`` (a fraction
    of BASE's value, at least ``floor`` in the figure's unit) or ``ratio`` (a factor: new/base for
    lower-is-better, base/new for higher-is-better). ``per_host``: the figure depends on the machine
    (a time), so it is judged only when both sides ran on the same host."""

    pattern: str
    better: str  # "lower" | "higher" | "equal"
    kind: str  # "abs" | "rel" | "ratio"
    tol: float
    floor: float = 0.0
    per_host: bool = False

    def __post_init__(self) -> None:
        if self.better not in ("lower", "higher", "equal") or self.kind not in ("abs", "rel", "ratio"):
            raise ScrbenchError(f"bad comparison rule {self}: better is lower/higher/equal, kind abs/rel/ratio")
        if not (self.tol >= 0 and self.floor >= 0 and (self.kind != "ratio" or self.tol >= 1)):
            raise ScrbenchError(f"bad tolerance in rule {self.pattern!r}: abs/rel >= 0, ratio >= 1")

    def allowed(self, base: float) -> float:
        """How much worse (in the figure's unit) NEW may be than ``base`` (abs / rel rules)."""
        if self.kind == "rel":
            scaled = self.tol * abs(base) if math.isfinite(base) else 0.0
            return max(scaled, self.floor)
        return self.tol

    def describe(self) -> str:
        if self.kind == "ratio":
            return f"x{self.tol:g}"
        if self.kind == "rel":
            return f"±{100 * self.tol:g}%" + (f" (≥{self.floor:g})" if self.floor else "")
        return f"±{self.tol:g}"


#: Rules registered ahead of the defaults (e.g. for figures a new benchmark stores), keyed by their
#: column pattern; the latest registered is tried first.
COMPARE_RULES: Registry[Rule] = Registry("compare rule", names=re.compile(r"^[A-Za-z0-9_*?.\[\]!-]+$"))


def register_rule(rule: Rule) -> Rule:
    """Add a rule ahead of the defaults."""
    return COMPARE_RULES.register(rule.pattern, rule, origin=caller_origin(1))


def default_rules(tol_median: float = 0.10, tol_t_cm: float = 0.1, tol_r_deg: float = 0.02,
                  tol_recall_pct: float = 2.0, tol_time_ratio: float = 1.5, tol_size_ratio: float = 1.01,
                  timing: bool = True) -> list[Rule]:
    """The rules ``compare`` uses, registered ones first (why these defaults: docs/compare.md).

    Medians: relative (``tol_median`` of BASE's value; medians span mm indoors to metres outdoors, so
    no one absolute tolerance fits), never below ``tol_t_cm`` / ``tol_r_deg``. Recalls and the
    localized share: ``tol_recall_pct`` percentage points. ``timing=False`` leaves every time and
    throughput unjudged."""
    rules = [
        *[rule for _, rule in reversed(COMPARE_RULES.items())],
        Rule("n_queries", "equal", "abs", 0.0),
        Rule("median_t_cm", "lower", "rel", tol_median, floor=tol_t_cm),
        Rule("median_r_deg", "lower", "rel", tol_median, floor=tol_r_deg),
        Rule("recall_*_pct", "higher", "abs", tol_recall_pct),
        Rule("median_dcre_*_px", "lower", "rel", tol_median, floor=0.5),  # DCRE (px): relative, as the medians
        Rule("localized_pct", "higher", "abs", tol_recall_pct),
        Rule("size_mib", "lower", "ratio", tol_size_ratio),
    ]
    if timing:
        rules += [
            Rule("*_ratio", "higher", "ratio", tol_time_ratio),
            Rule("*_per_s", "higher", "ratio", tol_time_ratio, per_host=True),
            Rule("*_s", "lower", "ratio", tol_time_ratio, per_host=True),
        ]
    return rules


def rule_for(column: str, rules: list[Rule]) -> Rule | None:
    return next((r for r in rules if fnmatch.fnmatchcase(column, r.pattern)), None)


# -- the two sides -----------------------------------------------------------------------------------


@dataclass
class Side:
    """One side of a comparison: its latest done runs, the failures of keys without a done run, and
    the per-query errors (frame id, t_err_m, r_err_deg sorted by frame id) of each run that has them."""

    label: str
    runs: pd.DataFrame
    failed: dict[tuple[str, str], str] = field(default_factory=dict)
    errors: Mapping[int, pd.DataFrame] = field(default_factory=dict)
    #: The open store the runs were read from (None: a baseline file, or a store closed since):
    #: where the comparison keeps its derived results (``derived_difference``).
    store: Any = None

    def figures(self) -> list[str]:
        return [c for c in self.runs.columns if c not in NOT_FIGURES and not is_interval_key(c)
                and pd.api.types.is_numeric_dtype(self.runs[c])]

    def groups(self) -> dict[tuple[str, str], pd.DataFrame]:
        return {(str(m), str(s)): g.sort_values("seed") for (m, s), g in self.runs.groupby(["method", "scene"])}

    def errors_of(self, group: pd.DataFrame) -> list[pd.DataFrame] | None:
        """The per-query tables of a group's runs, in its order; None when any run has none."""
        runs = [self.errors.get(int(rid)) for rid in group["run_id"]]
        found = [r for r in runs if r is not None]
        return found if len(found) == len(runs) else None

    def digests_of(self, group: pd.DataFrame) -> list[str] | None:
        """The ``errors_digest`` of each of a group's runs, in its order (None when any run has no
        per-query errors): what names the runs' content across stores. Kept in the side's store
        (``derived`` under ``errors:<run id>``: a run's rows never change), so a second comparison
        reads no errors at all."""
        out = []
        for rid in (int(r) for r in group["run_id"]):
            key = f"errors:{rid}"
            kept = self.store.derived(key) if self.store is not None else None
            if kept is not None and not _DIGEST.fullmatch(kept):  # not what this writes: computed again
                kept = None
            if kept is None:
                errors = self.errors.get(rid)
                if errors is None:
                    return None
                kept = errors_digest(errors).encode()
                if self.store is not None:
                    self.store.store_derived(key, kept)
            out.append(kept.decode())
        return out


#: What ``errors_digest`` gives, as kept in ``derived``: 64 lower-case hex digits.
_DIGEST = re.compile(rb"[0-9a-f]{64}")


def errors_digest(errors: pd.DataFrame) -> str:
    """sha256 of a run's per-query errors as the paired bootstrap reads them (frame ids, then the
    translation and rotation errors as float64, in the table's order)."""
    h = hashlib.sha256("\x00".join(map(str, errors["frame_id"])).encode())
    for column in ("t_err_m", "r_err_deg"):
        h.update(np.ascontiguousarray(errors[column].to_numpy(np.float64), dtype="<f8").tobytes())
    return h.hexdigest()


#: The modules whose code makes bootstrap samples from stored runs: their sources are part of a
#: kept result's key (``derived_key``), so a change to any of them computes the results again.
_DERIVED_CODE = ("scrbench.benchmark.scoring.bootstrap", "scrbench.benchmark.scoring.metrics",
                 "scrbench.benchmark.scoring.resampling", "scrbench.datasets.sequences",
                 "scrbench.benchmark.scoring.thresholds", "scrbench.benchmark.results.compare",
                 "scrbench.benchmark.results.store")


@functools.cache
def _derived_code() -> str:
    """A fingerprint of the code behind derived results (``_DERIVED_CODE``) and NumPy's version
    (its random streams)."""
    importlib.import_module("scrbench.benchmark.scoring.bootstrap")
    paths = [sys.modules[name].__file__ or name for name in _DERIVED_CODE]
    return f"{files_fingerprint(paths)} numpy {np.__version__}"


def derived_key(kind: str, *parts: Any) -> str:
    """The key of a derived result in a store's ``derived`` table (``ResultStore.derived``):
    ``kind`` and a hash of ``parts`` (JSON: what names the inputs, the settings) and the code."""
    return f"{kind}:" + hashlib.sha256(json.dumps([kind, _derived_code(), *parts]).encode()).hexdigest()


def derived_difference(base: Side, new: Side, gb: pd.DataFrame, gn: pd.DataFrame, *, level: float,
                       n_resamples: int, seed: Sequence[int], same_scene: bool,
                       pair_seeds: bool = False) -> RunDifference | None:
    """``query_difference`` of two groups of runs (None when a run lacks per-query errors), read
    from a side's store when kept there (NEW's first, then BASE's; keyed by the runs' content,
    ``errors_digest``, so two stores, or a store and its copy, share it), else computed and kept in
    NEW's store (BASE's when NEW is a baseline file), best effort."""
    stores = [s.store for s in (new, base) if s.store is not None]
    key = None
    if stores:
        db, dn = base.digests_of(gb), new.digests_of(gn)
        if db is None or dn is None:
            return None
        key = derived_key("compare", db, dn, float(level), int(n_resamples), [int(x) for x in seed],
                          bool(same_scene), bool(pair_seeds))
        for store in stores:
            kept = store.derived(key)
            diff = RunDifference.from_bytes(kept) if kept is not None else None
            if diff is not None:
                return diff
    eb, en = base.errors_of(gb), new.errors_of(gn)
    if eb is None or en is None:
        return None
    diff = query_difference(eb, en, level=level, n_resamples=n_resamples, seed=list(seed), same_scene=same_scene,
                            pair_seeds=pair_seeds)
    if key is not None:
        stores[0].store_derived(key, diff.to_bytes())
    return diff


def load_side(store, *, suite: str | None = None, run_id: int | None = None,
              methods: list[str] | None = None, scenes: list[str] | None = None, lazy: bool = False) -> Side:
    """One side from a store: a run id, or the latest done runs of a suite (all suites when None),
    of ``methods`` and ``scenes`` only when given. ``lazy``: the per-query errors are read when
    first needed (``StoredErrors``) and the side keeps the store, which must stay open while it is
    used; otherwise they are read now."""
    everything = store.runs(suite=suite, method=methods or None, scene=scenes or None)
    label = str(store.path) + (f" suite {suite}" if suite else "") + (f" scenes {', '.join(scenes)}" if scenes else "")
    if run_id is not None:
        everything = everything[everything["run_id"] == int(run_id)]
        if everything.empty:
            raise ScrbenchError(f"{store.path}: no run with id {run_id}")
        label = f"{store.path} run {run_id}"
        done = everything[everything["status"] == "done"].reset_index(drop=True)
    else:
        if scenes and everything.empty:
            raise ScrbenchError(f"{store.path}: no runs of scene(s) {', '.join(scenes)}"
                                + (f" in suite {suite!r}" if suite else ""))
        if suite is not None and everything.empty:
            raise ScrbenchError(f"{store.path}: no runs of suite {suite!r}")
        done = store.latest_runs(suite=suite, method=methods or None, scene=scenes or None)
    done_keys = set(zip(done["method"], done["scene"], strict=True))
    failed = {(m, s): str(e) for m, s, e in everything.loc[everything["status"] == "failed",
                                                           ["method", "scene", "error"]].itertuples(index=False)
              if (m, s) not in done_keys}
    if lazy:
        return Side(label, done, failed, StoredErrors(store, done), store=store)
    return Side(label, done, failed, query_errors(store, done))


def query_errors(store, runs: pd.DataFrame) -> dict[int, pd.DataFrame]:
    """Run id -> its per-query errors (``frame_id``, ``t_err_m``, ``r_err_deg``, sorted by frame, as the
    paired bootstrap pairs them) for every run of ``runs`` that has queries."""
    errors: dict[int, pd.DataFrame] = {}
    n_queries = runs["n_queries"] if "n_queries" in runs.columns else pd.Series(0, index=runs.index)
    for rid, n in zip(runs["run_id"], n_queries.fillna(0), strict=True):
        if n > 0:
            q = store.query_errors(int(rid))
            errors[int(rid)] = q.sort_values("frame_id", kind="stable").reset_index(drop=True)
    return errors


class StoredErrors(Mapping[int, pd.DataFrame]):
    """``query_errors`` read on demand: run id -> its per-query errors (sorted by frame), each run
    read from the store when first asked for, then kept. What the tables' marks use: the bootstrap
    samples they need are mostly kept in the store (``ResultStore.derived``), and reading every
    run's errors first (4 s for 1,000 runs of 2,000 queries) would then be most of the command.
    The store must stay open while it is used."""

    def __init__(self, store, runs: pd.DataFrame):
        self.store = store
        n_queries = runs["n_queries"] if "n_queries" in runs.columns else pd.Series(0, index=runs.index)
        self._ids = [int(r) for r, n in zip(runs["run_id"], n_queries.fillna(0), strict=True) if n > 0]
        self._read: dict[int, pd.DataFrame] = {}

    def __getitem__(self, run_id: int) -> pd.DataFrame:
        run_id = int(run_id)
        if run_id not in self._read:
            if run_id not in self._ids:
                raise KeyError(run_id)
            q = self.store.query_errors(run_id)
            self._read[run_id] = q.sort_values("frame_id", kind="stable").reset_index(drop=True)
        return self._read[run_id]

    def __iter__(self) -> Iterator[int]:
        return iter(self._ids)

    def __len__(self) -> int:
        return len(self._ids)


def load_baseline_side(path: Path | str, *, suite: str | None = None, methods: list[str] | None = None) -> Side:
    """One side from a baseline file (``scrbench baseline``; ``benchmark/results/baseline.py``): its runs and
    their per-query errors, as if read from a store."""

    baseline = read_baseline(path)
    if suite is not None and baseline.suite != suite:
        raise ScrbenchError(f"{path}: a baseline of suite {baseline.suite!r}, not {suite!r}")
    runs = baseline.runs
    if methods:
        runs = runs[runs["method"].isin(methods)].reset_index(drop=True)
    errors = {rid: baseline.errors[rid] for rid in runs["run_id"]}
    return Side(f"{path} (baseline of suite {baseline.suite})", runs, {}, errors)


def load_path_side(path: Path | str, *, suite: str | None = None, methods: list[str] | None = None,
                   stack: ExitStack | None = None) -> Side:
    """A side from a file: a baseline (JSON) or a results store (SQLite). ``stack``: the store is
    left open on it and the side reads its errors when needed (``load_side(lazy=True)``)."""

    if is_baseline_file(path):
        return load_baseline_side(path, suite=suite, methods=methods)
    if not Path(path).is_file():
        raise ScrbenchError(f"{path}: results database not found")
    if stack is not None:
        return load_side(stack.enter_context(ResultStore(path, migrate=False)), suite=suite, methods=methods, lazy=True)
    with ResultStore(path, migrate=False) as store:
        return load_side(store, suite=suite, methods=methods)


# -- judging -------------------------------------------------------------------------------------------


def judge(base: float, new: float, rule: Rule | None, ci: tuple[float, float] | None = None) -> str:
    """Verdict of one figure: ``ok`` / ``regressed`` / ``improved`` / ``inconclusive`` (``info`` without
    a rule). ``ci``: the interval of NEW - BASE; without it (or for ratio rules) the tolerance alone
    decides, as does an infinite value (a median that became, or stopped being, a failure)."""
    if rule is None:
        return "info"
    if base == new and (ci is None or ci == (0.0, 0.0)):
        return "ok"
    if rule.better == "equal":
        return "ok" if abs(new - base) <= rule.tol else "regressed"
    lower = rule.better == "lower"
    if rule.kind == "ratio":
        num, den = (new, base) if lower else (base, new)
        factor = num / den if den != 0 else math.inf
        if factor > rule.tol:
            return "regressed"
        return "improved" if factor == 0 or 1 / factor > rule.tol else "ok"
    allowed = rule.allowed(base)
    sign = 1.0 if lower else -1.0
    if not (math.isfinite(base) and math.isfinite(new)):
        worse = sign * (new - base) if base != new else 0.0
        return "regressed" if worse > allowed else ("improved" if -worse > allowed else "ok")
    worse = sign * (new - base)
    if ci is None or not all(math.isfinite(x) for x in ci):
        return "regressed" if worse > allowed else ("improved" if -worse > allowed else "ok")
    lo, hi = sorted((sign * ci[0], sign * ci[1]))  # the interval of "how much worse"
    if worse > allowed and lo > 0:
        return "regressed"
    if -worse > allowed and hi < 0:
        return "improved"
    return "inconclusive" if hi >= allowed else "ok"  # ok only where the interval strictly excludes the tolerance


def seeds_to_settle(base: float, new: float, rule: Rule, ci: tuple[float, float], n_seeds: int) -> int | None:
    """Seeds per side at which an inconclusive difference would be settled, if the interval narrows
    as 1 / sqrt(seeds) around the same difference (None where no count would: a difference that sits
    exactly on the tolerance)."""
    sign = 1.0 if rule.better == "lower" else -1.0
    worse = sign * (new - base)
    lo, hi = sorted((sign * ci[0], sign * ci[1]))
    allowed = rule.allowed(base)
    if worse > allowed:  # looks like a regression: the interval must clear zero
        half, room = worse - lo, worse
    else:  # looks fine: the interval must stay inside the tolerance
        half, room = hi - worse, allowed - worse
    return seeds_to_clear(half, room, n_seeds)


# -- the comparison ----------------------------------------------------------------------------------


@dataclass
class Comparison:
    """The result: one row per (method, scene, figure) (``COLUMNS``), and how it was judged."""

    base: str
    new: str
    rows: pd.DataFrame
    rules: list[Rule] = field(default_factory=list)
    level: float = DEFAULT_LEVEL
    n_resamples: int = DEFAULT_RESAMPLES
    #: Per compared (method, scene): each side's regime and budget, and why the budgets are not
    #: comparable (``results.regime.pair_summary``); shown beside the figures, never judged.
    regimes: list[dict] = field(default_factory=list)

    @property
    def regressions(self) -> pd.DataFrame:
        return self.rows[self.rows["verdict"].isin(FAILING)]

    @property
    def regressed(self) -> bool:
        return not self.regressions.empty

    @property
    def inconclusive(self) -> pd.DataFrame:
        return self.rows[self.rows["verdict"] == "inconclusive"]

    def counts(self) -> dict[str, int]:
        """Rows per verdict, in ``VERDICT_ORDER`` (verdicts with no row left out)."""
        counts = self.rows["verdict"].value_counts()
        known = [v for v in VERDICT_ORDER if counts.get(v, 0)]
        return {v: int(counts[v]) for v in known + sorted(set(counts.index) - set(known))}

    def headline(self) -> str:
        """What happened, counted by verdict (``3 regressed, 27 missing, 40 ok in 70 comparisons``): a
        BASE method not run in NEW is ``missing``, not counted as a regression of what did run."""
        counts = self.counts()
        parts = ", ".join(f"{n} {v}" for v, n in counts.items()) or "nothing compared"
        return f"{parts} in {len(self.rows)} comparisons"

    @property
    def status(self) -> str:
        """``FAIL`` (a row regressed, or is missing or failed), ``inconclusive: N rows (figures)`` (none
        failed but N gated rows could not be settled: not a pass), or ``pass``."""
        if self.regressed:
            return "FAIL"
        rows = self.inconclusive
        if not rows.empty:
            figures = ", ".join(dict.fromkeys(str(f) for f in rows["figure"]))
            return f"inconclusive: {len(rows)} row{'s' if len(rows) != 1 else ''} ({figures} too wide)"
        return "pass"

    def exit_status(self, fail_inconclusive: bool = False) -> int:
        """1 on a regression (or on an inconclusive row with ``fail_inconclusive``), else 0."""
        return 1 if self.regressed or (fail_inconclusive and not self.inconclusive.empty) else 0

    def to_dict(self) -> dict:

        return {
            "base": self.base, "new": self.new, "confidence": self.level, "resamples": self.n_resamples,
            "regressed": self.regressed, "n_regressions": len(self.regressions),
            "n_inconclusive": len(self.inconclusive), "n_compared": len(self.rows), "counts": self.counts(),
            "status": self.status,
            "rows": [{k: figure_value(v) for k, v in row.items()} for row in self.rows.to_dict(orient="records")],
            "rules": [asdict(r) for r in self.rules],
            "regimes": self.regimes,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    def to_markdown(self, only_changes: bool = False) -> str:
        rows = self.rows
        if only_changes:
            rows = rows[~rows["verdict"].isin(["ok", "info"])]
        level = f"{100 * self.level:g}%"
        lines = ["# scrbench compare", "", f"- base: {_md(self.base)}", f"- new: {_md(self.new)}",
                 f"- **{self.status}**: {self.headline()} ({level} intervals, "
                 f"{self.n_resamples} bootstrap resamples; how to read it: docs/compare.md)", ""]
        if rows.empty:
            return "\n".join(lines + self._regime_lines()) + "\n"
        header = ["method", "scene", "figure", "base", "new", "change", f"{level} CI", "tolerance", "verdict", "basis"]
        lines.append("| " + " | ".join(header) + " |")
        lines.append("|" + "|".join("---:" if h in ("base", "new", "change", f"{level} CI") else "---"
                                    for h in header) + "|")
        for r in rows.itertuples(index=False):
            text = f"**{r.verdict}**" if r.verdict in FAILING else r.verdict
            if r.verdict == "inconclusive" and r.settle:
                text += f" ({_md(r.settle)})"
            if r.note:
                text += f" ({_md(r.note)})"
            lines.append("| " + " | ".join([
                _md(r.method), _md(r.scene), _md(r.figure), _num(r.base), _num(r.new), _change(r),
                _interval(r.ci_low, r.ci_high), _md(r.tolerance), text, _md(r.basis),
            ]) + " |")
        return "\n".join(lines + self._regime_lines()) + "\n"

    def _regime_lines(self) -> list[str]:
        """The regime and budget of each compared pair (docs/profiles.md), under the figures."""
        if not self.regimes:
            return []
        return ["", "## Regime and budget", "", *(f"- {_md(pair_line(r))}" for r in self.regimes)]


def _md(value: object) -> str:
    """A name or text as one Markdown table cell: ``|`` would end the cell, and HTML in a name (``<img>``)
    would render where the Markdown is shown; both are escaped, and a newline becomes a space."""
    text = " ".join(str(value).splitlines())
    return html.escape(text, quote=False).replace("|", "\\|").replace("`", "\\`")


def _num(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.4g}"


def _signed(v: float) -> str:
    return ("+inf" if v > 0 else "-inf") if math.isinf(v) else f"{v:+.3g}"


def _interval(lo, hi) -> str:
    if lo is None or hi is None or pd.isna(lo) or pd.isna(hi):
        return "-"
    return f"[{_signed(lo)}, {_signed(hi)}]"


def _change(r) -> str:
    if r.kind == "ratio" and not pd.isna(r.ratio):
        return f"x{r.ratio:.3g}"
    if pd.isna(r.delta):
        return "-"
    return _signed(r.delta)


def compare_sides(base: Side, new: Side, rules: list[Rule], *, level: float = DEFAULT_LEVEL,
                  n_resamples: int = DEFAULT_RESAMPLES, seed: int = DEFAULT_SEED,
                  pair: bool = False) -> Comparison:
    """Compare per-(method, scene) figures. ``pair`` matches the single (method, scene) of each side
    regardless of its key (two run ids)."""
    if not (0.0 < level < 1.0):
        raise ScrbenchError(f"--confidence must lie strictly between 0 and 1, got {level}")
    groups_b, groups_n = base.groups(), new.groups()
    failed_n = dict(new.failed)
    same_scene = same_method = True
    if pair:
        if len(groups_b) != 1 or len(groups_n) != 1:
            raise ScrbenchError("comparing two runs needs one done run on each side")
        (kb, gb), (kn, gn) = next(iter(groups_b.items())), next(iter(groups_n.items()))
        (method_b, scene_b), (method_n, scene_n) = kb, kn
        key = (method_b if method_b == method_n else f"{method_b}->{method_n}",
               scene_b if scene_b == scene_n else f"{scene_b}->{scene_n}")
        same_scene, same_method = kb[1] == kn[1], method_b == method_n
        groups_b, groups_n = {key: gb}, {key: gn}
    figures = [f for f in base.figures() if f in set(new.figures())]
    accuracy = set(accuracy_figures())
    rows: list[dict] = []
    for key in sorted(set(groups_b) | set(groups_n)):
        method, scene = key
        if key not in groups_n:
            if key in groups_b:
                verdict = "failed" if key in failed_n else "missing"
                rows.append(_row(method, scene, "-", verdict=verdict, note=failed_n.get(key, ""),
                                 basis="no done run in NEW"))
            continue
        if key not in groups_b:
            rows.append(_row(method, scene, "-", verdict="added", basis="only in NEW"))
            continue
        gb, gn = groups_b[key], groups_n[key]
        intervals, boot_basis = ({}, "")
        seeds_b, seeds_n = [int(x) for x in gb["seed"]], [int(x) for x in gn["seed"]]
        # the same method with the same seeds on both sides: seed i means one model on both (item of
        # docs/compare.md, "Seeds paired"); two methods, or other seeds, stay unpaired
        pair_seeds = same_method and seeds_b == seeds_n
        diff = derived_difference(base, new, gb, gn, level=level, n_resamples=n_resamples,
                                  seed=stream_seed(seed, method, scene), same_scene=same_scene, pair_seeds=pair_seeds)
        if diff is not None:
            intervals, boot_basis = diff.intervals(level), diff.basis
        hosts_b, hosts_n = set(gb["host"]), set(gn["host"])
        same_host = len(hosts_b) == 1 and hosts_b == hosts_n
        calibration = (run_calibration(gb), run_calibration(gn))
        loads = (run_load(gb), run_load(gn))
        kinds = (machine_kind(gb), machine_kind(gn))
        other_kind = kinds[0] is not None and kinds[1] is not None and kinds[0] != kinds[1]
        for figure in figures:
            bv, nv = gb[figure].dropna(), gn[figure].dropna()
            if bv.empty or nv.empty:
                continue
            b, n = float(bv.mean()), float(nv.mean())
            rule = rule_for(figure, rules)
            ci = intervals.get(figure)
            note, settled = "", Settle()
            if rule is None:
                verdict, basis = "info", "not judged: no rule"
            elif rule.per_host and not same_host:
                verdict = "info"
                basis = f"not judged: different hosts ({', '.join(sorted(hosts_b))} vs {', '.join(sorted(hosts_n))})"
            elif rule.per_host and loads_differ(*loads):
                verdict = "info"
                basis = f"not comparable (load {_load(loads[0])} vs {_load(loads[1])} per core)"
            elif rule.per_host and calibrations_agree(*calibration) is False:
                verdict = "info"
                basis = f"not judged: machine state differed ({_gflops(calibration[0])} vs {_gflops(calibration[1])})"
            elif rule.per_host and calibrations_agree(*calibration):
                scale = float(calibration[1] or 1.0) / float(calibration[0] or 1.0)  # NEW's time at BASE's speed
                scaled = n * scale if figure.endswith("_s") else n / scale
                verdict = judge(b, scaled, rule)
                basis = (f"{_basis(figure, rule, ci, boot_basis, accuracy, hosts_b, calibration)}; NEW's time scaled "
                         f"by the calibrations (x{scale:.3g}: {_num(scaled)})")
            elif diff is not None and ci is not None and rule.kind != "ratio" and figure in diff.names:
                verdict, ci, note = _judge_interval(figure, b, n, rule, ci, diff, level)
                basis = boot_basis
                if other_kind:
                    basis += f"; other machine kind ({kinds[0]} vs {kinds[1]}): identical results not expected"
                if verdict == "inconclusive" and not diff.too_few and not note:
                    settled = settle_of(b, n, rule, ci, diff, figure, level)
            else:
                verdict = judge(b, n, rule, ci if rule.kind != "ratio" else None)
                basis = _basis(figure, rule, ci, boot_basis, accuracy, hosts_b, calibration)
            rows.append(_row(method, scene, figure, b, n, rule, verdict, basis=basis, ci=ci, seeds=settled.seeds,
                             n_seeds=(len(bv), len(nv)), note=note, settle=settled.text()))
    df = pd.DataFrame(rows, columns=COLUMNS)
    regimes = [pair_summary(m, s, _run_records(groups_b[(m, s)]), _run_records(groups_n[(m, s)]))
               for m, s in sorted(set(groups_b) & set(groups_n))]
    return Comparison(base.label, new.label, df, rules, level, int(n_resamples), regimes)


def _run_records(group: pd.DataFrame) -> list[dict]:
    """A group's runs as records with their ``extra`` (a baseline file's runs have none: unknown)."""
    return [{"extra": e} for e in group["extra"]] if "extra" in group else [{} for _ in range(len(group))]


def run_calibration(group: pd.DataFrame) -> float | None:
    """The median calibration (single-thread matmul GFLOP/s, ``perf.calibration``) the runs of a group
    recorded at their start in ``extra["machine"]``; None where none did (older runs, baselines)."""
    if "extra" not in group:
        return None
    found = [e.get("machine", {}).get("calibration_gflops") for e in group["extra"] if isinstance(e, dict)]
    found = [float(v) for v in found if v]
    return float(np.median(found)) if found else None


def run_load(group: pd.DataFrame) -> float | None:
    """The median 1-minute load average per core that the runs of a group recorded at their start
    (``extra["machine"]``: ``load_average``, and the machine kind's ``cores`` where recorded, else
    the raw load); None where none did."""
    if "extra" not in group:
        return None
    found = []
    for e in group["extra"]:
        machine = e.get("machine", {}) if isinstance(e, dict) else {}
        load = machine.get("load_average")
        if load is None:
            continue
        cores = (machine.get("kind") or {}).get("cores") or 1
        found.append(float(load) / max(int(cores), 1))
    return float(np.median(found)) if found else None


def loads_differ(a: float | None, b: float | None, band: float = LOAD_BAND) -> bool:
    """Whether two recorded loads (per core) are further apart than ``band`` (False when unknown)."""
    return a is not None and b is not None and abs(a - b) > band


def _load(value: float | None) -> str:
    return "unknown" if value is None else f"{value:.3g}"


def machine_kind(group: pd.DataFrame) -> str | None:
    """What decides the numerics of a group's runs (``extra["machine"]["kind"]``: CPU model, ISA
    flags, bf16 path, threads, torch, device; ``perf.machine.machine_kind``), as one line; None where a
    run recorded none (older runs), and the kinds joined when the runs differ."""
    if "extra" not in group:
        return None
    kinds = []
    for e in group["extra"]:
        kind = (e.get("machine", {}) if isinstance(e, dict) else {}).get("kind")
        if not kind:
            return None
        kinds.append(describe_kind(kind))
    return " + ".join(sorted(set(kinds))) if kinds else None


def describe_kind(kind: Mapping[str, Any]) -> str:
    """A machine kind in one line: ``AMD EPYC 9B14 avx2,avx512_bf16 bf16 1 thread torch 2.13.0 cpu``."""
    isa = ",".join(kind.get("isa") or []) or "no AVX2"
    threads = kind.get("threads")
    return (f"{kind.get('cpu', '?')} {isa} {'bf16' if kind.get('bf16') else 'fp32'} "
            f"{threads} thread{'s' if threads != 1 else ''} torch {kind.get('torch', '?')} {kind.get('device', '?')}")


def _judge_interval(figure: str, base: float, new: float, rule: Rule, ci: tuple[float, float], diff: RunDifference,
                    level: float) -> tuple[str, tuple[float, float], str]:
    """(verdict, interval, note) of an accuracy figure from its bootstrap: ``identical`` where seeds
    were paired and every resample is 0; inconclusive with "too few blocks" where the queries hold
    too few blocks to resample; a share at 0 or 100 % judged on Newcombe's score interval (its
    effective count: the resampling units), inconclusive "floor" / "ceiling" unless that decides."""
    if diff.identical(figure) and base == new:
        return "identical", (0.0, 0.0), ""
    if diff.too_few:
        return "inconclusive", ci, "too few blocks"
    bound = at_bound(figure, base, new)
    if bound is not None:
        units = max(diff.n_units, 1)
        score = newcombe_interval(new, base, units, units, level)
        verdict = judge(base, new, rule, score)
        note = f"{bound}: Newcombe score interval over {units} blocks"
        return (verdict if verdict != "inconclusive" else "inconclusive"), score, note
    return judge(base, new, rule, ci), ci, ""


def settle_of(base: float, new: float, rule: Rule, ci: tuple[float, float], diff: RunDifference, figure: str,
              level: float) -> Settle:
    """What would settle an inconclusive row (``bootstrap.settle``: seeds scale only the seed part)."""
    sign = 1.0 if rule.better == "lower" else -1.0
    worse = sign * (new - base)
    lo, hi = sorted((sign * ci[0], sign * ci[1]))
    allowed = rule.allowed(base)
    if worse > allowed:
        half, room = worse - lo, worse
    else:
        half, room = hi - worse, allowed - worse
    q_sd, s_sd = diff.parts(figure)
    return settle(half, room, q_sd, s_sd, diff.n_seeds, diff.n_queries, level)


def _gflops(value: float | None) -> str:
    return "no calibration" if value is None else f"{value:.0f} GFLOP/s"


def _basis(figure: str, rule: Rule, ci, boot_basis: str, accuracy: set[str], hosts: set[str],
           calibration: tuple[float | None, float | None] = (None, None)) -> str:
    if rule.kind == "ratio":
        if rule.per_host:
            host = f"same host ({next(iter(hosts))})"
            if calibrations_agree(*calibration):
                return f"{host}, calibrations agreed ({_gflops(calibration[0])} vs {_gflops(calibration[1])})"
            return f"{host}, machine state unknown (no calibration recorded)"
        return "within-run ratio" if figure.endswith("_ratio") else "tolerance"
    if rule.better == "equal":
        return "exact"
    if ci is not None:
        return boot_basis
    return "tolerance only: no per-query errors" if figure in accuracy else "tolerance only"


def _row(method, scene, figure, base=np.nan, new=np.nan, rule: Rule | None = None, verdict="ok", *, basis="",
         note="", ci=None, seeds=None, n_seeds=(0, 0), settle="") -> dict:
    delta = new - base if not (math.isinf(base) and math.isinf(new) and base == new) else 0.0
    ratio = new / base if base not in (0.0,) and math.isfinite(base) else np.nan
    return {"method": method, "scene": scene, "figure": figure, "base": base, "new": new, "delta": delta,
            "ratio": ratio, "ci_low": ci[0] if ci else np.nan, "ci_high": ci[1] if ci else np.nan,
            "kind": rule.kind if rule else "", "tolerance": rule.describe() if rule else "",
            "allowed": rule.allowed(base) if rule and rule.kind != "ratio" else np.nan, "verdict": verdict,
            "basis": basis, "seeds_needed": seeds, "n_seeds_base": n_seeds[0], "n_seeds_new": n_seeds[1],
            "note": note, "settle": settle}


def compare_stores(base_path: Path | str, new_path: Path | str, rules: list[Rule] | None = None,
                   suite: str | None = None, methods: list[str] | None = None, *, level: float = DEFAULT_LEVEL,
                   n_resamples: int = DEFAULT_RESAMPLES, seed: int = DEFAULT_SEED) -> Comparison:
    """Every done run of two files (optionally one suite / some methods of each): each a store, or a
    baseline file (``load_path_side``)."""
    for p in (base_path, new_path):
        if not Path(p).is_file():
            raise ScrbenchError(f"{p}: results database not found")
    with ExitStack() as stack:  # the stores stay open: errors are read only for results not kept there
        base = load_path_side(base_path, suite=suite, methods=methods, stack=stack)
        new = load_path_side(new_path, suite=suite, methods=methods, stack=stack)
        return compare_sides(base, new, rules or default_rules(), level=level, n_resamples=n_resamples, seed=seed)


def compare_in_store(store_path: Path | str, base: str, new: str, rules: list[Rule] | None = None,
                     methods: list[str] | None = None, *, level: float = DEFAULT_LEVEL,
                     n_resamples: int = DEFAULT_RESAMPLES, seed: int = DEFAULT_SEED) -> Comparison:
    """Two selections of one store: each a run id (an integer) or a suite name."""

    if not Path(store_path).is_file():
        raise ScrbenchError(f"{store_path}: results database not found")
    with ResultStore(store_path, migrate=False) as db:
        sides = [load_side(db, run_id=int(spec), lazy=True) if spec.isdigit()
                 else load_side(db, suite=spec, methods=methods, lazy=True) for spec in (base, new)]
        return compare_sides(sides[0], sides[1], rules or default_rules(), level=level, n_resamples=n_resamples,
                             seed=seed, pair=base.isdigit() and new.isdigit())
