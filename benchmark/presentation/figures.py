"""The figures the README quotes (demo time, peak memory, medians), kept in a file written by a real
run, so the README cannot go stale: ``scrbench run --record-figures FILE`` writes the file, this
module renders the README's block from it, and a test checks that the README holds exactly that
rendering of the committed file (``docs/figures.json``).

Refresh after a change that moves the numbers (on an idle machine):

    scrbench run --record-figures docs/figures.json
    python -m scrbench.benchmark.presentation.figures docs/figures.json README.md
"""

from __future__ import annotations

import json
import math
import os
import platform
import re
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from scrbench.benchmark.execution.cpus import affinity_cpus
from scrbench.benchmark.perf.machine import cpu_model
from scrbench.benchmark.presentation.tables.rows import REFERENCE_LABELS, reference_footnote
from scrbench.errors import DataError
from scrbench.files import atomic_write_text, ensure_folder
from scrbench.version import __version__

FIGURES_VERSION = 1
BLOCK_START = ("<!-- figures:start (generated from docs/figures.json by "
               "`python -m scrbench.benchmark.presentation.figures`) -->")
BLOCK_END = "<!-- figures:end -->"
#: The methods the README names, in its order, with the names it prints.
README_METHODS = {"ace": "ACE", "egfs": "EGFS", "ace-quad": "ACE (quad.)", "egfs-dual": "EGFS (dual)"}


def _finite(value: Any) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _peak_rss_mib() -> float | None:
    """Peak resident memory of this process and its finished children, in MiB (Linux reports KiB)."""
    try:
        # lazy: a POSIX-only module, and this module imports on every platform
        import resource
    except ImportError:  # pragma: no cover (not POSIX)
        return None
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    scale = 1 / 1024 if sys.platform != "darwin" else 1 / 2**20
    return max(own, children) * scale


def collect(rows: Sequence[dict], suite, wall_s: float, argv: Sequence[str] | None = None,
            machine: dict | None = None) -> dict[str, Any]:
    """The figures of one ``scrbench run``: what ran (command, suite, profile, seeds, machine, and the
    machine's calibration and load at the start, ``perf.calibration.calibrate``), how long the whole
    command took, its peak memory, and per method and scene the mean over seeds of the medians and
    the 5cm/5deg recall (with the seed count)."""

    medians: dict[str, dict[str, dict[str, Any]]] = {}
    grouped: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        if r.get("status") in ("done", "cached", "reused"):
            grouped.setdefault((r["method"], r["scene"]), []).append(r)
    for (method, scene), rs in sorted(grouped.items()):
        entry: dict[str, Any] = {"n_seeds": len(rs)}
        for key in ("median_t_cm", "median_r_deg", "recall_5cm_5deg_pct"):
            values = [_finite(r.get(key)) for r in rs]
            known = [v for v in values if v is not None]
            entry[key] = sum(known) / len(known) if len(known) == len(values) else None
        medians.setdefault(method, {})[scene] = entry
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    return {
        "figures_version": FIGURES_VERSION,
        "command": shlex.join(["scrbench", *(sys.argv[1:] if argv is None else argv)]),
        "suite": suite.name, "profile": suite.profile, "seeds": list(suite.seeds),
        "scrbench_version": __version__,
        "recorded_at": time.strftime("%Y-%m-%d %H:%M:%S %z"),
        "host": platform.node(), "cpu": cpu_model(), "cores": affinity_cpus(),
        "load_avg_1min_at_end": load,
        **({"calibration_gflops": machine.get("calibration_gflops"),
            "load_avg_1min_at_start": machine.get("load_average")} if machine else {}),
        "jobs": len(rows), "jobs_cached": sum(r.get("status") == "cached" for r in rows),
        "jobs_failed": sum(r.get("status") == "failed" for r in rows),
        "wall_s": float(wall_s), "peak_rss_mib": _peak_rss_mib(),
        "medians": medians,
    }


def write_figures(path: Path | str, figures: dict[str, Any]) -> Path:

    path = Path(path)
    ensure_folder(path.parent)
    atomic_write_text(path, json.dumps(figures, indent=1, sort_keys=True) + "\n")
    return path


def load_figures(path: Path | str) -> dict[str, Any]:
    path = Path(path)
    try:
        figures = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DataError(path, f"cannot read the recorded figures: {exc}") from None
    if not isinstance(figures, dict) or figures.get("figures_version") != FIGURES_VERSION:
        raise DataError(path, f"not a figures file of version {FIGURES_VERSION} (write it with "
                              "`scrbench run --record-figures FILE`)")
    return figures


def _minutes(seconds: float) -> str:
    minutes, secs = divmod(round(seconds), 60)
    return f"{minutes} min {secs} s" if minutes else f"{secs} s"


def _pair(entry: dict[str, Any] | None) -> str:
    if not entry or entry.get("median_t_cm") is None or entry.get("median_r_deg") is None:
        return "-"
    return f"{entry['median_t_cm']:.0f} / {entry['median_r_deg']:.1f}"


def _scene_order(scenes: set[str]) -> list[str]:
    """Outdoor first, as the README's sentences read, then the rest by name."""
    return sorted(scenes, key=lambda s: (0 if "outdoor" in s else 1 if "indoor" in s else 2, s))


def _machine_state(figures: dict[str, Any]) -> str:
    """How fast the machine ran during the recorded run: its calibration (single-thread fp32 matmul
    GFLOP/s, which ``scrbench run`` prints at its end too, so a slower run can be read against it)
    and the load; older files have no calibration, and say so."""
    gflops = figures.get("calibration_gflops")
    calibration = (f"calibration {gflops:.0f} GFLOP/s single-thread fp32 matmul" if gflops
                   else "no calibration recorded with this run")
    return f"{calibration}, load {figures['load_avg_1min_at_end']:.1f} at the end"


def render(figures: dict[str, Any]) -> str:
    """The README's block (between ``BLOCK_START`` and ``BLOCK_END``) for ``figures``."""
    medians = figures["medians"]
    scenes = _scene_order({s for per in medians.values() for s in per})
    others = sorted(set(medians) - set(README_METHODS) - set(REFERENCE_LABELS))
    references = [m for m in REFERENCE_LABELS if m in medians]  # last, marked, as in the tables
    methods = [m for m in README_METHODS if m in medians] + others + references
    fresh = figures["jobs"] - figures["jobs_cached"]
    lines = [
        f"`{figures['command']}` (suite `{figures['suite']}`, profile `{figures['profile']}`, "
        f"{len(figures['seeds'])} seed{'s' if len(figures['seeds']) != 1 else ''}) took "
        f"**{_minutes(figures['wall_s'])}** for {fresh} job{'s' if fresh != 1 else ''}"
        + (f" ({figures['jobs_cached']} more cached)" if figures["jobs_cached"] else "")
        + f" on {figures['cores']} cores ({figures['cpu']}, {_machine_state(figures)})"
        + (f", peak RSS {figures['peak_rss_mib']:.0f} MiB" if figures.get("peak_rss_mib") else "")
        + f"; scrbench {figures['scrbench_version']}, {figures['recorded_at'][:10]}.",
        "",
        "| method | " + " | ".join(f"{s} median cm / deg" for s in scenes) + " |",
        "| --- |" + " --- |" * len(scenes),
    ]
    for m in methods:
        label = README_METHODS.get(m) or REFERENCE_LABELS.get(m, m)
        lines.append(f"| {label} | " + " | ".join(_pair(medians[m].get(s)) for s in scenes) + " |")
    if references:
        lines += ["", reference_footnote(references) + "."]
    return "\n".join(lines)


def readme_block(text: str) -> str:
    """The generated block of a README's ``text`` (without its marker lines)."""
    match = re.search(re.escape(BLOCK_START) + r"\n(.*?)\n" + re.escape(BLOCK_END), text, re.S)
    if match is None:
        raise DataError(None, f"README has no figures block ({BLOCK_START} ... {BLOCK_END})")
    return match.group(1)


def update_readme(readme: Path | str, figures: dict[str, Any]) -> bool:
    """Rewrite the README's figures block from ``figures``; True when it changed."""
    readme = Path(readme)
    text = readme.read_text()
    old = readme_block(text)
    new = render(figures)
    if old == new:
        return False

    atomic_write_text(readme, text.replace(f"{BLOCK_START}\n{old}\n{BLOCK_END}", f"{BLOCK_START}\n{new}\n{BLOCK_END}"))
    return True


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 2:
        print("usage: python -m scrbench.benchmark.presentation.figures FIGURES.json README.md", file=sys.stderr)
        return 2
    changed = update_readme(args[1], load_figures(args[0]))
    print(f"{args[1]}: figures block {'updated' if changed else 'already up to date'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
