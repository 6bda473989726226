"""Which code produced a run: the harness's version and, when scrbench runs from a git checkout, the
commit and whether the package's source folders held uncommitted changes (which method parts made
a run, its backbone, expander and solver, is ``benchmark.results.provenance``).

Why: a history of a figure (``scrbench history``) is only readable against the code that produced each
point; the version number alone does not change between two commits. The runner stores
``harness_info()`` in every run's ``extra`` JSON (``extra["harness"]``), so the store needs no new
column.

Computed once per process (two ``git`` calls, a few milliseconds); ``None`` for commit and dirty when
the package is not in a git checkout (an installed wheel), git is missing, or it fails.
"""

from __future__ import annotations

import functools
import shutil
import subprocess
from pathlib import Path
from typing import Any

from scrbench.version import __version__

#: The key of ``extra`` that holds the harness's provenance.
EXTRA_KEY = "harness"
_GIT_TIMEOUT_S = 10.0


def source_folders() -> list[Path]:
    """The folders the installed ``scrbench`` package is read from (``scrbench``, and the ``benchmark``,
    ``methods`` and ``datasets`` folders setup.py maps under it), located without importing them."""
    import importlib.util

    folders = []
    for name in ("scrbench", "scrbench.benchmark", "scrbench.methods", "scrbench.datasets"):
        spec = importlib.util.find_spec(name)
        for location in (spec.submodule_search_locations or []) if spec else []:
            path = Path(location).resolve()
            if path not in folders:
                folders.append(path)
    return folders


def _git(cwd: Path, *args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(cwd), *args], capture_output=True, text=True,
                              timeout=_GIT_TIMEOUT_S, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None


def git_state(folders: list[Path]) -> tuple[str | None, bool | None]:
    """(commit, dirty) of the checkout holding ``folders``; (None, None) when they are not tracked files
    of one git checkout (e.g. a wheel installed into a virtual environment that sits in a checkout)."""
    if not folders or shutil.which("git") is None:
        return None, None
    top = _git(folders[0], "rev-parse", "--show-toplevel")
    if top is None:
        return None, None
    top_path = Path(top.strip()).resolve()
    if any(top_path not in (f, *f.parents) for f in folders):
        return None, None
    paths = [str(f) for f in folders]
    tracked = _git(top_path, "ls-files", "--", *paths)
    if not tracked or not tracked.strip():
        return None, None
    commit = _git(top_path, "rev-parse", "HEAD")
    status = _git(top_path, "status", "--porcelain", "--", *paths)
    if commit is None or status is None:
        return None, None
    return commit.strip(), bool(status.strip())


@functools.cache
def harness_info() -> dict[str, Any]:
    """``{"version", "commit", "dirty"}`` of the running harness (cached for the process)."""
    commit, dirty = git_state(source_folders())
    return {"version": __version__, "commit": commit, "dirty": dirty}


def run_harness(extra: Any) -> dict[str, Any]:
    """The harness record of a stored run's ``extra`` (empty values for runs recorded before it was kept)."""
    info = extra.get(EXTRA_KEY) if isinstance(extra, dict) else None
    info = info if isinstance(info, dict) else {}
    return {"version": info.get("version"), "commit": info.get("commit"), "dirty": info.get("dirty")}


def short_commit(info: dict[str, Any], length: int = 8) -> str:
    """``abc12345`` (``abc12345+`` when the tree was dirty), or "-" without a commit."""
    commit = info.get("commit")
    if not commit:
        return "-"
    return commit[:length] + ("+" if info.get("dirty") else "")
