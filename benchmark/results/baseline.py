"""Baselines: a suite's results as a small versioned text file (``results/baselines/<suite>.json``), and
the regression gate that runs the suite again and compares against it (docs/compare.md).

Why a text export and not a store: a baseline lives in git. JSON diffs, reviews and merges; a SQLite
file does none of that, and a baseline holds little (per run: the summary, the provenance, and the
per-query errors that the compare's paired bootstrap needs).

The file (``FORMAT``, ``FORMAT_VERSION``):

- ``suite``: the suite's name and definition (methods, scenes, seeds, profile, overrides) when written;
- ``updates``: every refresh, newest last: date, reason, harness version, commit, dirty, host;
- ``absent_scenes``: scenes the suite names that were not present when it was written;
- ``runs``: one object per run (one line each, so a diff shows which runs changed): method, scene, seed,
  provenance (config hash, profile, host, device, times, harness), ``summary`` (every stored key) and
  ``queries`` (frame ids, t_err_m, r_err_deg; ``null`` for a failed query, whose error is infinite).

Non-finite summary values are written as the strings ``"inf"`` / ``"-inf"`` (JSON has no infinity)
and NaN as ``null``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from scrbench.benchmark.results.harness import harness_info, run_harness
from scrbench.benchmark.results.store import this_host
from scrbench.errors import DataError, ScrbenchError
from scrbench.files import atomic_write_text
from scrbench.names import file_name

FORMAT = "scrbench-baseline"
FORMAT_VERSION = 1
#: Where ``scrbench baseline`` reads and writes a suite's baseline (relative to the working directory).
BASELINE_DIR = Path("results") / "baselines"
#: Run fields a baseline keeps (beside the summary, the queries and the harness record).
RUN_FIELDS = ("method", "scene", "seed", "suite", "dataset", "config_hash", "profile", "code_version", "host",
              "device", "backbone", "started_at", "finished_at", "mapping_s", "model_bytes")


def baseline_path(suite: str) -> Path:
    return BASELINE_DIR / file_name(suite, suffix=".json")


def _number(value: Any) -> Any:
    """A summary value as JSON: finite floats as they are, infinities as strings, NaN as null."""
    if value is None:
        return None
    v = float(value)
    if math.isnan(v):
        return None
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return int(v) if isinstance(value, int) else v


def _unnumber(value: Any) -> float:
    if value is None:
        return math.nan
    if isinstance(value, str):
        if value in ("inf", "-inf"):
            return float(value)
        raise ValueError(f"not a number: {value!r}")
    return float(value)


def _is_nan(value: Any) -> bool:
    return isinstance(value, float) and math.isnan(value)


def _machine_kind(extra: Any) -> dict[str, Any] | None:
    """The machine kind a run recorded (``extra["machine"]["kind"]``, ``perf.machine.machine_kind``)."""
    machine = extra.get("machine") if isinstance(extra, dict) else None
    kind = machine.get("kind") if isinstance(machine, dict) else None
    return kind if isinstance(kind, dict) else None


def _error(value: float) -> float | None:
    return None if not math.isfinite(value) else float(value)


# -- writing ------------------------------------------------------------------------------------------------


def baseline_document(store, suite, *, reason: str, absent: list[str] | None = None,
                      previous: dict | None = None) -> dict[str, Any]:
    """The baseline of ``suite`` (a ``Suite``) from the latest done runs of its name in ``store``."""
    if not reason or not reason.strip():
        raise ScrbenchError("a baseline update needs a --reason (it is recorded in the file)")
    runs = store.latest_runs(scored=True, suite=suite.name)
    runs = runs[runs["seed"].isin(suite.seeds) & runs["method"].isin(suite.methods)]  # the suite as it is now
    if runs.empty:
        raise ScrbenchError(f"{store.path}: no done runs of suite {suite.name!r} (methods {', '.join(suite.methods)}, "
                            f"seeds {', '.join(map(str, suite.seeds))}) to make a baseline of")

    skip = set(RUN_FIELDS) | {"run_id", "status", "error", "family", "config", "extra", "scene_path", "size_mib",
                              "mapping_min"}
    records = []
    for run in runs.sort_values(["method", "scene", "seed"]).to_dict(orient="records"):
        q = store.queries(int(run["run_id"])).sort_values("frame_id", kind="stable")
        summary = {k.removeprefix("summary_"): _number(v) for k, v in run.items()
                   if k not in skip and isinstance(v, (int, float)) and not isinstance(v, bool) and not pd.isna(v)}
        record = {k: run.get(k) for k in RUN_FIELDS}  # method, scene, seed first: a line reads as its run
        for k in ("started_at", "finished_at", "mapping_s"):
            record[k] = _number(record[k])
        record["model_bytes"] = None if pd.isna(record["model_bytes"]) else int(record["model_bytes"])
        record["seed"] = int(record["seed"])
        # a text field the run has none of (the backbone of a method without one: stored NULL, read back as
        # NaN) is null, not a NaN that the strict JSON cannot hold
        record.update({k: None for k, v in record.items() if _is_nan(v)})
        record["harness"] = run_harness(run.get("extra"))
        kind = _machine_kind(run.get("extra"))
        if kind:
            record["machine_kind"] = kind  # compare says "other machine kind" against a run of another
        record["summary"] = summary
        record["queries"] = {"frame_id": [str(f) for f in q["frame_id"]],
                             "t_err_m": [_error(x) for x in q["t_err_m"].astype(float)],
                             "r_err_deg": [_error(x) for x in q["r_err_deg"].astype(float)]}
        records.append(record)
    info = harness_info()
    update = {"date": time.strftime("%Y-%m-%d %H:%M:%S %z"), "reason": reason.strip(), "version": info["version"],
              "commit": info["commit"], "dirty": info["dirty"], "host": this_host(), "store": str(store.path)}
    updates = list(previous.get("updates", [])) if previous else []
    return {
        "format": FORMAT, "format_version": FORMAT_VERSION,
        "suite": {"name": suite.name, "methods": list(suite.methods), "scenes": list(suite.scenes),
                  "seeds": list(suite.seeds), "profile": suite.profile,
                  "profile_overrides": dict(suite.profile_overrides)},
        "updates": [*updates, update],
        "absent_scenes": list(absent or []),
        "runs": records,
    }


def write_baseline(document: dict[str, Any], out: Path | str) -> Path:
    """Write ``document`` as JSON, one line per run and per update (a diff shows what changed),
    through a temporary file (an interrupted write leaves the old file)."""
    out = Path(out)
    parts = []
    for key, value in document.items():
        if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):  # updates, runs
            items = ",\n".join("  " + json.dumps(v, allow_nan=False) for v in value)
            parts.append(f" {json.dumps(key)}: [\n{items}\n ]")
        else:
            parts.append(f" {json.dumps(key)}: {json.dumps(value, allow_nan=False)}")
    text = "{\n" + ",\n".join(parts) + "\n}\n"
    atomic_write_text(out, text)
    return out


# -- reading ------------------------------------------------------------------------------------------------


@dataclass
class Baseline:
    """A baseline file read back: its runs in the columns of ``ResultStore.runs`` (with made-up run ids
    1, 2, ...), each run's per-query errors, and the file's header."""

    path: Path
    document: dict[str, Any]
    runs: pd.DataFrame
    errors: dict[int, pd.DataFrame] = field(default_factory=dict)

    @property
    def suite(self) -> str:
        return str(self.document["suite"]["name"])

    @property
    def updates(self) -> list[dict[str, Any]]:
        return list(self.document.get("updates", []))

    @property
    def versions(self) -> list[str]:
        """The scrbench versions that computed the baseline's runs (from each run's harness record,
        else the last update's): the gate says so when it is not this scrbench's."""
        found = {str((run.get("harness") or {}).get("version") or "") for run in self.document["runs"]}
        found.discard("")
        if not found and self.updates:
            found = {str(self.updates[-1].get("version", ""))} - {""}
        return sorted(found)


def is_baseline_file(path: Path | str) -> bool:
    """True for a file that starts like a baseline (JSON), as opposed to a store (SQLite)."""
    path = Path(path)
    if not path.is_file():
        return False
    with open(path, "rb") as fh:
        head = fh.read(64).lstrip()
    return head.startswith(b"{")


def read_baseline(path: Path | str) -> Baseline:
    """Read and check a baseline file (one line naming the file and the problem otherwise)."""
    path = Path(path)
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DataError(path, f"cannot read baseline: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise DataError(path, f"not a baseline file (malformed JSON: {exc})") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise DataError(path, f"not a baseline file (no \"format\": \"{FORMAT}\")")
    if int(document.get("format_version", 0)) > FORMAT_VERSION:
        raise DataError(path, f"baseline format version {document.get('format_version')} is newer than this "
                              f"scrbench's {FORMAT_VERSION}; upgrade scrbench to read it")
    rows, errors = [], {}
    try:
        suite = str(document["suite"]["name"])
        if not isinstance(document["runs"], list):
            raise ValueError(f"\"runs\" is a {type(document['runs']).__name__}, not a list")
        if not document["runs"]:  # a gate against it would compare nothing, and pass
            raise ValueError("it holds no runs (refresh it with `scrbench baseline update --reason ...`)")
        for run_id, run in enumerate(document["runs"], start=1):
            q = run["queries"]
            frames, t, r = q["frame_id"], q["t_err_m"], q["r_err_deg"]
            what = f"run {run_id} ({run['method']} @ {run['scene']}, seed {run['seed']})"
            if not (len(frames) == len(t) == len(r)):
                raise ValueError(f"{what} has "
                                 f"{len(frames)} frame ids, {len(t)} translation and {len(r)} rotation errors")
            for name, values in (("t_err_m", t), ("r_err_deg", r)):
                bad = next((v for v in values if v is not None and not float(v) >= 0), None)
                if bad is not None:  # an error is a distance or an angle: >= 0, or null for a failed query
                    raise ValueError(f"{what} has {name} {bad!r}; errors are >= 0 (null for a failed query)")
            errors[run_id] = pd.DataFrame({
                "frame_id": [str(f) for f in frames],
                "t_err_m": [math.inf if v is None else float(v) for v in t],
                "r_err_deg": [math.inf if v is None else float(v) for v in r],
            }).sort_values("frame_id", kind="stable").reset_index(drop=True)
            row = {k: run.get(k) for k in RUN_FIELDS}
            row.update(run_id=run_id, status="done", suite=run.get("suite") or suite, seed=int(run["seed"]),
                       method=str(run["method"]), scene=str(run["scene"]),
                       extra={"harness": run.get("harness") or {},
                              **({"machine": {"kind": run["machine_kind"]}} if run.get("machine_kind") else {})})
            row.update({k: _unnumber(v) for k, v in run["summary"].items()})
            rows.append(row)
    except (KeyError, TypeError, ValueError) as exc:
        detail = f"missing {exc}" if isinstance(exc, KeyError) else str(exc)
        raise DataError(path, f"malformed baseline: {detail}") from None
    runs = pd.DataFrame(rows)
    for col in ("mapping_s", "started_at", "finished_at", "model_bytes"):
        if col in runs.columns:
            runs[col] = pd.to_numeric(runs[col].map(lambda v: _unnumber(v) if v is not None else math.nan))
    if "model_bytes" in runs.columns:
        runs["size_mib"] = runs["model_bytes"].astype(float) / 2**20
    return Baseline(path, document, runs, errors)
