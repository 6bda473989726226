"""Outputs never destroy their inputs or the machine's files (issue 33 item 2): an output that is an
input of its command (the same file, also through a symbolic or hard link), or an existing file that
is not a regular one, is refused with one line; a character device is written into, never replaced.
The rule lives in the one writer module (``scrbench.files``), so every output gets it."""

from __future__ import annotations

import hashlib
import os
import stat
import sys

import pytest
from helpers.store import make_results, make_run

from scrbench.benchmark.cli import main
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.metrics import summarize
from scrbench.errors import DataError
from scrbench.files import atomic_output, atomic_write_bytes, check_output, command_inputs, note_input

NOT_ROOT = "making a character device node (os.mknod) needs root"


def _store(path):
    res = make_results(n=6, n_failed=1)
    with ResultStore(path) as db:
        db.record(make_run(suite="demo"), res, summarize(*res.errors(), res.seconds))
    return path


def _digest(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def _one_error(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.fixture
def store(tmp_path):
    return _store(tmp_path / "s.sqlite")


def _aliases(store, how):
    """``store`` under another name: itself, a symbolic link to it, a hard link of it."""
    if how == "same":
        return store
    alias = store.with_name(f"alias-{how}.csv")
    if how == "symlink":
        alias.symlink_to(store)
    else:
        os.link(store, alias)
    return alias


@pytest.mark.parametrize("how", ["same", "symlink", "hardlink"])
def test_export_over_its_own_store_is_refused(how, store, capsys):
    before = _digest(store)
    out = _aliases(store, how)
    assert main(["export", str(out), "--store", str(store)]) == 2
    assert "is an input of this command" in _one_error(capsys)
    assert _digest(store) == before and stat.S_ISREG(os.lstat(store).st_mode)
    with ResultStore(store) as db:
        assert len(db.runs()) == 1


@pytest.mark.parametrize("how", ["same", "symlink"])
def test_baseline_update_over_its_store_is_refused_before_anything_runs(how, store, capsys):
    before = _digest(store)
    out = _aliases(store, how)
    argv = ["baseline", "update", "--suite", "ci", "--reason", "x", "--store", str(store), "--file", str(out)]
    assert main(argv) == 2
    assert "is an input of this command" in _one_error(capsys)
    assert _digest(store) == before


def test_history_plot_over_its_store_is_refused(store, capsys):
    before = _digest(store)
    link = store.with_name("plot.png")
    link.symlink_to(store)
    assert main(["history", "--store", str(store), "--figure", "n_queries", "--out", str(link)]) == 2
    assert "is an input of this command" in _one_error(capsys)
    assert _digest(store) == before


def test_any_output_over_a_store_the_command_opened_is_refused(store, tmp_path):
    """Not only the three commands' own checks: the writer refuses it inside any command."""
    before = _digest(store)
    with command_inputs():
        with ResultStore(store, migrate=False):
            pass
        with pytest.raises(DataError, match="is an input of this command"):
            atomic_write_bytes(store, b"x")
        with pytest.raises(DataError, match="is an input of this command"), atomic_output(store) as tmp:
            tmp.write_bytes(b"x")
        note_input(tmp_path / "poses.txt")
        (tmp_path / "poses.txt").write_text("1")
        with pytest.raises(DataError, match="is an input"):
            atomic_write_bytes(tmp_path / "poses.txt", b"x")
    assert _digest(store) == before
    atomic_write_bytes(tmp_path / "poses.txt", b"x")  # outside that command, a plain output again


@pytest.mark.parametrize("command", ["export", "history", "baseline"])
def test_a_fifo_is_refused_never_replaced(command, store, tmp_path, capsys):
    fifo = tmp_path / ("out.png" if command == "history" else "out.csv")
    os.mkfifo(fifo)
    argv = {"export": ["export", str(fifo), "--store", str(store)],
            "history": ["history", "--store", str(store), "--figure", "n_queries", "--out", str(fifo)],
            "baseline": ["baseline", "update", "--suite", "ci", "--reason", "x", "--store", str(store),
                         "--file", str(fifo)]}[command]
    assert main(argv) == 2
    assert "not a regular file" in _one_error(capsys)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_a_folder_is_refused_as_an_output_file(tmp_path):
    with pytest.raises(DataError, match="is a directory"):
        atomic_write_bytes(tmp_path, b"x")


def _null_device(tmp_path):
    """A private character device node with /dev/null's numbers (1, 3), in a tmp folder."""
    if os.geteuid() != 0:
        pytest.skip(NOT_ROOT)
    node = tmp_path / "null"
    try:
        os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except PermissionError as exc:  # root without CAP_MKNOD (some containers)
        pytest.skip(f"os.mknod refused here: {exc}")
    return node


@pytest.mark.skipif(sys.platform == "win32", reason="device nodes are POSIX")
def test_export_to_a_character_device_writes_into_it(store, tmp_path, capsys):
    node = _null_device(tmp_path)
    before = os.lstat(node)
    assert main(["export", str(node), "--store", str(store)]) == 0, capsys.readouterr().err
    after = os.lstat(node)
    assert stat.S_ISCHR(after.st_mode) and (after.st_ino, after.st_rdev) == (before.st_ino, before.st_rdev)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null", "s.sqlite"]  # no temporary left behind


@pytest.mark.skipif(sys.platform == "win32", reason="device nodes are POSIX")
def test_every_writer_writes_into_a_character_device(tmp_path):
    node = _null_device(tmp_path)
    ino = os.lstat(node).st_ino
    assert check_output(node) is True
    atomic_write_bytes(node, b"abc")
    with atomic_output(node) as tmp:
        tmp.write_bytes(b"abc")
    assert stat.S_ISCHR(os.lstat(node).st_mode) and os.lstat(node).st_ino == ino
    link = tmp_path / "link.csv"  # also through a link: the device is written, the link stays
    link.symlink_to(node)
    atomic_write_bytes(link, b"abc")
    assert link.is_symlink() and stat.S_ISCHR(os.lstat(node).st_mode)
