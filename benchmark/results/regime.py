"""A stored run's regime and budget as the listings, tables, report and compare show them.

The runner stores ``runs.extra["regime"]`` and ``runs.extra["budget"]`` (``scrbench.methods.regime``
says what they hold and why). Here they are read back, and only read: a run stored before they
existed, an imported run or a plugin that cannot measure them has no verdict, and every reader
treats a missing or malformed record as *unknown* (``ok`` None), never as a pass.

Budgets: the paper trains EGFS 20 epochs to ACE's 16 over the same buffer (a head of a quad or dual
ensemble counts as one head), so a pair of ACE- and EGFS-schedule runs is in the paper's ratio when
their epochs are 20 : 16 within ``RATIO_TOLERANCE`` and their buffers and batches are equal; two runs
of one schedule are comparable when their budgets are equal.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from typing import Any

#: The paper's epochs per training schedule (ACE 16; EGFS 20, in rounds of 5).
PAPER_EPOCHS = {"ace": 16, "egfs": 20}
#: How far an EGFS : ACE epoch ratio may be from the paper's 1.25 and still count as the paper's
#: (``cpu``'s 120 : 100 is 1.20, 4 % off: about the paper's ratio, and said so in docs/profiles.md).
RATIO_TOLERANCE = 0.05
#: Shown for a run without a verdict.
UNKNOWN = "unknown"
#: The mark of a table row with any run out of regime, and its footnote's opening.
OUT_MARK = "†"
#: ``failed`` of a run that ended before its figures were measured (``methods.regime.INCOMPLETE``,
#: spelt here too: this module must not load the methods, which load NumPy).
INCOMPLETE = "incomplete"
#: The fields of a budget a comparison reads.
BUDGET_FIELDS = ("schedule", "epochs", "steps_per_head", "heads", "presentations_per_frame")
#: Profile keys that set one training schedule's epochs (the suites' flat names).
SCHEDULE_KEYS = {"ace": ("epochs",), "egfs": ("egfs_epochs", "egfs_round_epochs")}


def _extra(run_or_extra: Any) -> dict[str, Any]:
    """A run's ``extra`` (a run's mapping with an ``extra`` key, or the extra itself; JSON text read)."""
    extra = run_or_extra.get("extra", run_or_extra) if isinstance(run_or_extra, Mapping) else run_or_extra
    if isinstance(extra, str):
        try:
            extra = json.loads(extra)
        except ValueError:
            return {}
    return dict(extra) if isinstance(extra, Mapping) else {}


def run_regime(run_or_extra: Any) -> dict[str, Any]:
    """The run's regime record; a missing or malformed one is unknown (``ok`` None) with a note,
    except for a failed run (a mapping with ``status`` "failed"), which is never in regime."""
    regime = _extra(run_or_extra).get("regime")
    if not isinstance(regime, Mapping) or regime.get("ok") not in (True, False, None):
        if isinstance(run_or_extra, Mapping) and run_or_extra.get("status") == "failed":
            return {"ok": False, "failed": [INCOMPLETE], "note": "a failed run: its regime was never measured"}
        return {"ok": None, "failed": [], "note": "no regime recorded (a run stored before the check, or imported)"}
    out = dict(regime)
    out["failed"] = [str(f) for f in out.get("failed") or []]
    return out


def regime_ok(run_or_extra: Any) -> bool | None:
    """True, False, or None (unknown)."""
    return run_regime(run_or_extra)["ok"]


def regime_text(regime: Mapping[str, Any]) -> str:
    """``ok``, ``out (clamp_mid, mapping_median)`` or ``unknown``."""
    if regime.get("ok") is None:
        return UNKNOWN
    if regime["ok"]:
        return "ok"
    return f"out ({', '.join(regime.get('failed') or [])})"


def figures_text(regime: Mapping[str, Any]) -> str:
    """The figures in one line (``clamp 12% mid / 3% end, mapping median 14.2 px (1.8 cells), 9% of
    cells within 5 px; queries: median 31 inliers, 12% within 5 deg``); empty when none was measured."""
    def pct(v: Any) -> str:
        return "-" if v is None else f"{100 * float(v):.0f}%"

    def num(v: Any, unit: str = "") -> str:
        return "inf" if v is None else f"{float(v):.3g}{unit}"

    parts = []
    if "clamp_share_mid" in regime:
        mid, end = pct(regime.get("clamp_share_mid")), pct(regime.get("clamp_share_end"))
        parts.append(f"inside the clamp {mid} mid / {end} end")
    if "mapping_median_px" in regime:
        threshold = regime.get("inlier_threshold_px")
        parts.append(f"mapping median {num(regime.get('mapping_median_px'), ' px')} "
                     f"({num(regime.get('mapping_median_cells'))} cells), {pct(regime.get('mapping_inlier_share'))} "
                     f"of cells within {num(threshold, ' px')}")
    query = regime.get("query")
    if isinstance(query, Mapping):
        inl, r5 = query.get("median_inliers"), query.get("within_5deg_pct")
        parts.append("queries (not part of the check): median "
                     f"{'-' if inl is None else f'{float(inl):.0f}'} inliers, "
                     f"{'-' if r5 is None else f'{float(r5):.0f}'}% within 5 deg")
    return "; ".join(parts)


def run_budget(run_or_extra: Any) -> dict[str, Any] | None:
    """The run's budget, or None when none was recorded (or it is malformed)."""
    budget = _extra(run_or_extra).get("budget")
    if not isinstance(budget, Mapping) or not all(k in budget for k in BUDGET_FIELDS):
        return None
    return dict(budget)


def budget_text(budget: Mapping[str, Any] | None) -> str:
    """``ace 20 ep, 580 steps/head x1, 19.8k presentations/frame`` (``-`` when unknown)."""
    if not budget:
        return "-"
    return (f"{budget['schedule']} {budget['epochs']} ep, {budget['steps_per_head']} steps/head "
            f"x{budget['heads']}, {float(budget['presentations_per_frame']):.3g} presentations/frame")


def budget_key(budget: Mapping[str, Any]) -> tuple:
    """What makes two budgets of one schedule the same."""
    return tuple(budget.get(k) for k in ("schedule", "epochs", "steps_per_head", "batch_size", "buffer_size"))


def pair_note(a: Mapping[str, Any] | None, b: Mapping[str, Any] | None) -> str | None:
    """Why the budgets of a compared pair are not comparable (None when they are, or one is unknown):
    two runs of one schedule with other budgets, or an ACE- and an EGFS-schedule run not in the
    paper's 20 : 16 epochs over one buffer (heads of an ensemble count singly)."""
    if not a or not b:
        return None
    if a["schedule"] == b["schedule"]:
        if budget_key(a) == budget_key(b):
            return None
        return f"budgets differ: {budget_text(a)} vs {budget_text(b)}"
    schedules = {a["schedule"]: a, b["schedule"]: b}
    if set(schedules) != set(PAPER_EPOCHS):
        return None  # a schedule the paper gives no ratio for
    ace, egfs = schedules["ace"], schedules["egfs"]
    paper = PAPER_EPOCHS["egfs"] / PAPER_EPOCHS["ace"]
    ratio = float(egfs["epochs"]) / max(1.0, float(ace["epochs"]))
    problems = []
    if abs(ratio / paper - 1.0) > RATIO_TOLERANCE:
        problems.append(f"EGFS : ACE epochs {egfs['epochs']} : {ace['epochs']} ({ratio:.2f}), not the paper's "
                        f"{PAPER_EPOCHS['egfs']} : {PAPER_EPOCHS['ace']} ({paper:.2f})")
    for key in ("buffer_size", "batch_size"):
        if ace.get(key) != egfs.get(key):
            problems.append(f"{key.replace('_', ' ')} {egfs.get(key)} (EGFS) vs {ace.get(key)} (ACE)")
    return "; ".join(problems) or None


def table_budget_notes(runs: Iterable[Mapping[str, Any]]) -> list[str]:
    """The budget footnotes of a table fed by ``runs`` (each with ``extra`` and ``config``): each
    schedule's budgets, the EGFS : ACE ratio where it is not the paper's, and every profile override
    that set one schedule's epochs alone."""
    # lazy: the provenance reader loads the method profiles, which the listing does not need
    from scrbench.benchmark.results.provenance import profile_changes

    runs = list(runs)
    by_schedule: dict[str, dict[tuple, dict[str, Any]]] = {}
    changed: set[str] = set()
    for run in runs:
        budget = run_budget(run)
        if budget is not None:
            by_schedule.setdefault(str(budget["schedule"]), {})[budget_key(budget)] = budget
        changed |= set(profile_changes(run))
    notes = []
    for schedule, budgets in sorted(by_schedule.items()):
        epochs = sorted({b["epochs"] for b in budgets.values()})
        steps = sorted({b["steps_per_head"] for b in budgets.values()})
        notes.append(f"{schedule.upper()}-schedule rows: {', '.join(map(str, epochs))} epochs, "
                     f"{', '.join(map(str, steps))} steps per head")
    if "ace" in by_schedule and "egfs" in by_schedule:
        pairs = {pair_note(a, e) for a in by_schedule["ace"].values() for e in by_schedule["egfs"].values()}
        notes += sorted(n for n in pairs if n)
    for schedule, keys in SCHEDULE_KEYS.items():
        others = {k for s, ks in SCHEDULE_KEYS.items() if s != schedule for k in ks}
        mine = sorted(changed & set(keys))
        if mine and not changed & others:
            notes.append(f"the override of {', '.join(mine)} sets the {schedule.upper()} schedule's budget alone "
                         f"(rows of the other schedule keep their profile's epochs)")
    return notes


def group_regime(runs: Iterable[Any]) -> dict[str, Any]:
    """The regime of several runs (a table row's seeds and scenes): ``out`` runs out of regime with
    the union of their ``failed`` checks, ``unknown`` runs without a verdict, ``n`` runs."""
    out = unknown = n = 0
    failed: list[str] = []
    for run in runs:
        regime = run_regime(run)
        n += 1
        if regime["ok"] is None:
            unknown += 1
        elif not regime["ok"]:
            out += 1
            failed += [f for f in regime["failed"] if f not in failed]
    return {"out": out, "unknown": unknown, "n": n, "failed": failed}


def group_text(summary: Mapping[str, Any]) -> str:
    """``out of regime in 2/3 runs (clamp_mid, mapping_median)``, ``regime unknown in 1/3 runs``,
    ``in regime`` or empty (no runs)."""
    n = summary["n"]
    if not n:
        return ""
    parts = []
    if summary["out"]:
        parts.append(f"out of regime in {summary['out']}/{n} runs ({', '.join(summary['failed'])})")
    if summary["unknown"]:
        parts.append(f"regime unknown in {summary['unknown']}/{n} runs")
    return "; ".join(parts) or "in regime"


def pair_summary(method: str, scene: str, base_runs: Iterable[Any], new_runs: Iterable[Any]) -> dict[str, Any]:
    """What ``compare`` says of a compared pair beside its figures: each side's regime (``group_text``)
    and budgets, and ``budget_flag``, why the two budgets are not comparable (``pair_note``; None when
    they are or a side's is unknown)."""
    base_runs, new_runs = list(base_runs), list(new_runs)
    sides: dict[str, dict[str, Any]] = {}
    budgets: dict[str, dict[str, Any] | None] = {}
    for side, runs in (("base", base_runs), ("new", new_runs)):
        found = [b for b in (run_budget(r) for r in runs) if b is not None]
        budgets[side] = found[0] if found else None
        sides[side] = {"regime": group_text(group_regime(runs)) or UNKNOWN,
                       "regime_ok": _all_ok(runs), "budget": budgets[side]}
    flag = pair_note(budgets["base"], budgets["new"])
    return {"method": method, "scene": scene, **{f"{k}_{f}": v for k, s in sides.items() for f, v in s.items()},
            "budget_flag": flag}


def _all_ok(runs: list[Any]) -> bool | None:
    """True when every run is in regime, False when any is out, None when any is unknown (and none out)."""
    verdicts = [regime_ok(r) for r in runs]
    if any(v is False for v in verdicts):
        return False
    if not verdicts or any(v is None for v in verdicts):
        return None
    return True


def pair_line(summary: Mapping[str, Any]) -> str:
    """One line of ``compare``'s regime section."""
    text = (f"{summary['method']} @ {summary['scene']}: base {summary['base_regime']}, "
            f"budget {budget_text(summary['base_budget'])}; new {summary['new_regime']}, "
            f"budget {budget_text(summary['new_budget'])}")
    if summary.get("budget_flag"):
        text += f" — budgets not comparable: {summary['budget_flag']}"
    return text
