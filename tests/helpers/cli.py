"""``scrbench`` run as a user runs it: a fresh interpreter on ``python -m scrbench.benchmark.cli``, so
the installed package, its entry points and the process's exit status are what is tested."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import pytest


def run_cli(args: Sequence[str], cwd: Path, env: Mapping[str, str] | None = None,
            timeout: float = 600) -> subprocess.CompletedProcess:
    """The finished command (text output captured, stdin empty: a command that waits for input fails
    instead of hanging); a command still running after ``timeout`` seconds fails the test."""
    try:
        return subprocess.run([sys.executable, "-m", "scrbench.benchmark.cli", *args], cwd=cwd,
                              env=None if env is None else dict(env), capture_output=True, text=True,
                              timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        pytest.fail(f"scrbench {' '.join(map(str, args))} still ran after {timeout} s")


#: Run by ``modules_after``: the command through ``main`` (as the console script calls it), then the
#: loaded top-level packages written as JSON to the file named by the first argument.
_MODULES_PROBE = """
import json, sys
from scrbench.benchmark.cli import main
status = main(sys.argv[2:])
loaded = sorted({name.split(".")[0] for name in sys.modules} | {n for n in sys.modules if n.startswith("scrbench.")})
with open(sys.argv[1], "w") as f:
    json.dump({"status": status, "modules": loaded}, f)
"""


def modules_after(args: Sequence[str], cwd: Path, timeout: float = 600) -> tuple[int, set[str], str]:
    """``scrbench ARGS`` in a fresh interpreter: its exit status, the modules it had imported when it
    finished (top-level packages, and every ``scrbench.*`` module), and its stderr."""
    report = Path(cwd) / ".modules.json"
    try:
        proc = subprocess.run([sys.executable, "-c", _MODULES_PROBE, str(report), *args], cwd=cwd,
                              capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        pytest.fail(f"scrbench {' '.join(map(str, args))} still ran after {timeout} s")
    if not report.is_file():
        pytest.fail(f"scrbench {' '.join(map(str, args))} ended without its module list: {proc.stderr[-2000:]}")
    found = json.loads(report.read_text())
    report.unlink()
    return int(found["status"]), set(found["modules"]), proc.stderr
