"""provenance: the harness's version, commit and dirty flag, from a real git checkout or none."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from scrbench.benchmark.execution.harness import git_state, harness_info, run_harness, short_commit, source_folders
from scrbench.version import __version__

needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def _git(cwd: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(cwd), "-c", "user.name=t", "-c", "user.email=t@example.org", *args],
                          capture_output=True, text=True, check=True).stdout


@pytest.fixture
def checkout(tmp_path):
    repo = tmp_path / "repo"
    (repo / "pkg").mkdir(parents=True)
    (repo / "pkg" / "a.py").write_text("x = 1\n")
    (repo / "notes.txt").write_text("outside the package\n")
    _git(repo, "init", "-q")
    _git(repo, "add", ".")
    _git(repo, "commit", "-q", "-m", "first")
    return repo


@needs_git
def test_clean_then_dirty_checkout(checkout):
    pkg = checkout / "pkg"
    head = _git(checkout, "rev-parse", "HEAD").strip()
    assert git_state([pkg]) == (head, False)
    (checkout / "notes.txt").write_text("changed, but not in the package's folder\n")
    assert git_state([pkg]) == (head, False)
    (pkg / "a.py").write_text("x = 2\n")
    assert git_state([pkg]) == (head, True)
    _git(checkout, "checkout", "-q", "--", "pkg")
    (pkg / "new.py").write_text("y = 1\n")  # an untracked module is a change of the code too
    assert git_state([pkg]) == (head, True)


@needs_git
def test_outside_git_and_untracked_folders_have_no_commit(tmp_path, checkout):
    plain = tmp_path / "plain"
    plain.mkdir()
    assert git_state([plain]) == (None, None)
    # a package installed into a virtual environment that happens to sit inside a checkout
    installed = checkout / ".venv" / "site-packages" / "pkg"
    installed.mkdir(parents=True)
    (installed / "a.py").write_text("x = 1\n")
    assert git_state([installed]) == (None, None)
    assert git_state([]) == (None, None)


def test_harness_info_of_this_process():
    info = harness_info()
    assert info["version"] == __version__
    assert harness_info() is info  # once per process
    folders = source_folders()
    assert {f.name for f in folders} >= {"scrbench", "methods", "datasets"}
    if info["commit"] is not None:
        assert len(info["commit"]) == 40 and int(info["commit"], 16) >= 0
        assert isinstance(info["dirty"], bool)
    else:
        assert info["dirty"] is None


def test_run_harness_and_short_commit():
    assert run_harness({"model_meta": {}}) == {"version": None, "commit": None, "dirty": None}
    assert run_harness("not a dict") == {"version": None, "commit": None, "dirty": None}
    info = run_harness({"harness": {"version": "0.1.0", "commit": "0123456789abcdef" * 2 + "01234567", "dirty": True}})
    assert short_commit(info) == "01234567+"
    assert short_commit({**info, "dirty": False}) == "01234567"
    assert short_commit({"commit": None}) == "-"
