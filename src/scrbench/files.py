"""Reading and writing files safely: open only regular files, write atomically.

Why here, below the three layers: scenes, suites, poses files, tables and reports all read or write
files a user points at, and each must behave the same way on the same trouble. A FIFO or a device
given where a file is expected would block the reader forever (opening a FIFO waits for a writer),
so readers open with ``O_NONBLOCK`` and refuse anything that is not a regular file. A full disk or
a folder that cannot be created would leave a truncated or empty output behind, so writers write a
hidden temporary file beside the target and rename it over the target only once it is complete.
Every failure is a one-line ``DataError`` naming the file and the cause.
"""

from __future__ import annotations

import errno
import io
import os
import shutil
import stat
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any, BinaryIO

from scrbench.errors import DataError, ScrbenchError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: What an ``OSError``'s errno says to a user, where its own text is vague or long.
_CAUSES = {
    errno.ENOSPC: "disk full",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "permission denied",
    errno.ENOTDIR: "a parent is not a folder",
    errno.EISDIR: "is a folder",
    errno.ENAMETOOLONG: "file name too long",
    errno.ELOOP: "a symbolic link loop",
}


def os_cause(exc: OSError) -> str:
    """A short cause of an ``OSError`` (``disk full``, ``read-only file system``, ...)."""
    return _CAUSES.get(exc.errno or 0) or (exc.strerror or type(exc).__name__).lower()


#: The UTF-8 byte-order mark some editors and spreadsheet programs write first: not part of the text.
_BOM = b"\xef\xbb\xbf"


def missing_reason(path: str | Path, what: str = "not found") -> str:
    """Why ``path``, which does not exist as far as ``Path.exists`` says, is not there: ``what`` when
    nothing is, else the symbolic link that is (a loop, or a link to a missing target), so the message
    points at the link instead of at a file the user can see listed."""
    path = Path(path)
    if not path.is_symlink():
        return what
    try:
        path.resolve(strict=True)
    except RuntimeError:  # Python < 3.13 reports a loop so
        return "is a symbolic link loop"
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "is a symbolic link loop"
    return f"is a symbolic link to {os.readlink(path)}, which does not exist"


# --------------------------------------------------------------------------------------------- reading


def _open_regular(path: Path) -> int:
    """A read-only descriptor of ``path``, which must be a regular file (never blocks on a FIFO)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise DataError(path, missing_reason(path, "file not found")) from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise DataError(path, missing_reason(path, "is a symbolic link loop")) from None
        raise DataError(path, f"cannot read file ({os_cause(exc)})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise DataError(path, "is a folder, not a file" if stat.S_ISDIR(mode) else
                            "not a regular file (a pipe, socket or device)")
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def read_regular_bytes(path: str | Path, max_bytes: int | None = None) -> bytes:
    """The bytes of a regular file; ``max_bytes`` refuses a larger one before reading it.

    Read with ``os.read`` on the descriptor, asking for the size the file has (+1, to see it grow), not
    for ``max_bytes``: a scene reads tens of thousands of 200-byte pose files under a 1 MiB limit, and a
    buffered read of the limit allocates it each time (3x slower per file)."""
    path = Path(path)
    fd = _open_regular(path)
    chunks: list[bytes] = []
    try:
        size = os.fstat(fd).st_size
        if max_bytes is not None and size > max_bytes:
            raise DataError(path, f"file is too large ({size} bytes; at most {max_bytes})")
        total = 0
        while True:
            want = size + 1 - total if total <= size else 1 << 16  # past the stat'ed size: it grew
            if max_bytes is not None:
                want = min(want, max_bytes + 1 - total)
            chunk = os.read(fd, want) if want > 0 else b""
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
    except OSError as exc:
        raise DataError(path, f"cannot read file ({os_cause(exc)})") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if max_bytes is not None and len(data) > max_bytes:  # it grew while we read it
        raise DataError(path, f"file is too large (more than {max_bytes} bytes)")
    return data


def read_regular_text(path: str | Path, max_bytes: int | None = None) -> str:
    """The UTF-8 text of a regular file (a DataError for a binary one)."""
    data = read_regular_bytes(path, max_bytes)
    try:
        return data.decode("utf-8-sig")  # a UTF-8 byte-order mark is no part of the text
    except UnicodeDecodeError:
        raise DataError(path, "not a text file (not UTF-8)") from None


def parse_toml(text: str, source: str | Path, what: str) -> dict[str, Any]:
    """The mapping a TOML text holds, or one DataError at ``source``: ``"<what>: <the parser's first
    line>"``. The one TOML reader of suites and claims files. Why here: ``tomllib`` descends
    recursively into arrays and inline tables, so a file nested a few hundred levels deep (``a =
    [[[[...]]]]``) ends in a RecursionError and its traceback, not in a TOMLDecodeError; both are
    one line here."""
    try:
        data: dict[str, Any] = tomllib.loads(text)
        return data
    except tomllib.TOMLDecodeError as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DataError(source, f"{what}: {first}") from None
    except RecursionError:
        raise DataError(source, f"{what}: arrays or inline tables nested too deeply for the TOML parser "
                                "(hundreds of levels)") from None


def iter_regular_lines(path: str | Path, *, max_bytes: int, max_line: int, max_lines: int) -> Iterator[str]:
    """The lines of a regular text file, streamed (no line ending), within limits: the file's size,
    one line's length and the number of lines, each refused with one line naming the file. Memory
    stays at one line, whatever the file holds (a multi-gigabyte file of newlines or zeros)."""
    path = Path(path)
    fd = _open_regular(path)
    with os.fdopen(fd, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        if size > max_bytes:
            raise DataError(path, f"file is too large ({size} bytes; at most {max_bytes})")
        for number in range(1, max_lines + 2):
            try:
                raw = fh.readline(max_line + 1)
            except OSError as exc:
                raise DataError(path, f"cannot read file ({os_cause(exc)})") from None
            if not raw:
                return
            if number > max_lines:
                raise DataError(path, f"more than {max_lines} lines; is this the right file?")
            if len(raw) > max_line and not raw.endswith(b"\n"):
                raise DataError(f"{path}:{number}", f"line is longer than {max_line} bytes")
            if number == 1:
                raw = raw.removeprefix(_BOM)  # spreadsheet programs start UTF-8 CSVs with one
            try:
                yield raw.decode("utf-8").rstrip("\r\n")
            except UnicodeDecodeError:
                raise DataError(path, "not a text file") from None


# --------------------------------------------------------------------------------------------- outputs

#: The files the running command reads (its store, ...), while ``command_inputs`` is active: an output
#: that is one of them, by any name (a link, a hard link), is refused (``check_output``). None: no
#: command is running (a library call), nothing is noted and only the inputs a caller names count.
_INPUTS: list[set[str]] = []


@contextmanager
def command_inputs() -> Iterator[None]:
    """The scope of one command (``cli.main``): inputs noted inside it (``note_input``) are checked
    against every output written inside it, then forgotten."""
    _INPUTS.append(set())
    try:
        yield
    finally:
        _INPUTS.pop()


def note_input(path: str | Path) -> None:
    """Say that the running command reads ``path`` (a results store notes itself when it opens), so
    no output of that command may be written over it."""
    if _INPUTS:
        _INPUTS[-1].add(os.fspath(path))


def _same_file(a: os.stat_result, path: str | Path) -> bool:
    try:
        b = os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def check_output(path: str | Path, inputs: tuple[str | Path, ...] | list[str | Path] = ()) -> bool:
    """Refuse, with one line, an output ``path`` that would destroy what is there: an input of the
    command (``inputs``, and what the running command noted, ``note_input``; the same file also
    through a symbolic or hard link) or an existing file that is not a regular one (a FIFO, a
    socket, a block device, a folder), which renaming a temporary file over it would replace.
    Returns True for a character device (``/dev/null``, a terminal): it is written into, never
    replaced; False for a regular file or a new one."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False  # a new file (or a link to nothing, replaced as a link)
    except OSError as exc:
        raise DataError(path, f"cannot write file ({missing_reason(path, os_cause(exc))})") from None
    if stat.S_ISCHR(st.st_mode):
        return True
    if stat.S_ISDIR(st.st_mode):
        raise DataError(path, "is a directory, not a file: give a file name to write the output to")
    if not stat.S_ISREG(st.st_mode):
        raise DataError(path, "is not a regular file (a pipe, socket or block device): refusing to replace it "
                              "with the output")
    for source in [*inputs, *(_INPUTS[-1] if _INPUTS else ())]:
        if _same_file(st, source):
            shown = "" if os.path.abspath(source) == os.path.abspath(path) else f" ({source})"
            raise DataError(path, f"is an input of this command{shown}: writing the output there would destroy "
                                  "it; choose another output file")
    return False


def _write_into_device(path: Path, data: bytes | BinaryIO) -> None:
    """Write ``data`` into the character device ``path`` (opened without creating or truncating, and
    checked to be one after opening), never renaming anything over it."""
    try:
        fd = os.open(path, os.O_WRONLY | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise DataError(path, f"cannot write file ({os_cause(exc)})") from None
    with os.fdopen(fd, "wb") as fh:
        if not stat.S_ISCHR(os.fstat(fd).st_mode):  # swapped since it was checked
            raise DataError(path, "changed while it was being written: not a character device any more")
        try:
            if isinstance(data, bytes):
                fh.write(data)
            else:
                shutil.copyfileobj(data, fh)
        except OSError as exc:
            raise DataError(path, f"cannot write file ({os_cause(exc)})") from None


# --------------------------------------------------------------------------------------------- writing


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp{os.getpid()}")


def ensure_folder(path: str | Path, what: str = "output folder") -> Path:
    """Create ``path`` (and its parents) or raise one line saying why not (a file in the way, a
    read-only file system, ...)."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise DataError(path, f"cannot create the {what}: a file of that name is in the way") from None
    except OSError as exc:
        raise DataError(path, f"cannot create the {what} ({os_cause(exc)})") from None
    return path


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write to a hidden temporary file, then rename: a reader never sees a partial file, and a
    failed write (a full disk) leaves the previous file, or none, never a truncated one."""
    path = Path(path)
    if check_output(path):
        _write_into_device(path, data)
        return
    ensure_folder(path.parent, "folder")
    tmp = _tmp_path(path)
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except OSError as exc:
        raise DataError(path, f"cannot write file ({os_cause(exc)})") from None
    finally:
        tmp.unlink(missing_ok=True)


@contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """For a library that writes a file itself (``torch.save``): yields a path *of the same name*
    in a hidden temporary folder beside ``path``, and renames the file into place when the block
    ends without an error (the folder is removed either way). The same name matters: ``torch.save``
    names its archive's records after the file, so the bytes are those of a save to ``path``."""
    path = Path(path)
    device = check_output(path)
    if device:  # written beside the device's folder would need it writable: a temporary folder instead
        with tempfile.TemporaryDirectory(prefix="scrbench-out-") as scratch:
            yield Path(scratch) / path.name
            with open(Path(scratch) / path.name, "rb") as fh:
                _write_into_device(path, fh)
        return
    ensure_folder(path.parent, "folder")
    folder = path.with_name(f".{path.name}.tmp{os.getpid()}.d")
    try:
        folder.mkdir()
        yield folder / path.name
        os.replace(folder / path.name, path)
    except OSError as exc:
        raise DataError(path, f"cannot write file ({os_cause(exc)})") from None
    finally:
        (folder / path.name).unlink(missing_ok=True)
        with suppress(OSError):
            folder.rmdir()


#: SVGs keep their text as text and no random ids or dates, so a figure drawn twice is byte-identical.
# keys typed Any: matplotlib types rc_context's keys as a Literal of every rc name
SVG_RC: dict[Any, Any] = {"svg.fonttype": "none", "svg.hashsalt": "scrbench", "path.simplify": True}


def save_figure(fig: Any, out: str | Path, dpi: int = 110) -> Path:
    """Write a matplotlib ``fig`` as PNG or SVG (by the suffix of ``out``), atomically (a full disk
    leaves no truncated figure), through the Agg canvas (no pyplot state). The one figure saver of
    the project: plots, the report, the semantic breakdown and EGFS's mask pictures use it."""

    # lazy: loads matplotlib ~1.9 s (cold); not every user of this module needs it
    import matplotlib as mpl
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    out = Path(out)
    FigureCanvasAgg(fig)
    suffix = out.suffix.lower()
    buffer = io.BytesIO()
    if suffix == ".svg":
        with mpl.rc_context(SVG_RC):
            fig.savefig(buffer, format="svg", metadata={"Date": None})
    elif suffix == ".png":
        fig.savefig(buffer, format="png", dpi=dpi)
    else:
        raise ScrbenchError(f"{out}: figures are written as .svg or .png")
    atomic_write_bytes(out, buffer.getvalue())
    return out


def atomic_write_text(path: str | Path, text: str) -> None:
    """``atomic_write_bytes`` of UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"))


@contextmanager
def atomic_stream(path: str | Path) -> Iterator[BinaryIO]:
    """A binary file to write ``path`` piece by piece (an export of millions of rows, never held whole
    in memory): a hidden temporary file beside it, renamed into place when the block ends without an
    error and deleted otherwise, so ``path`` is the previous file, or none, until the whole one is
    written (``atomic_output``'s temporary path, opened for writing)."""
    with atomic_output(path) as tmp, open(tmp, "wb") as fh:
        yield fh


def _mirror(source: Path, target: Path) -> None:
    """``target`` made to hold every file of ``source`` under the same names, as hard links where the
    file system has them (copies elsewhere): the staging folder of ``atomic_folder`` starts as the
    previous version, so incremental writers find what they keep. Writers replace files by rename
    (this module), so a linked file is never changed in place under the previous version. Symbolic
    links are not carried over, to files or to folders: the new version's writers would follow them
    (write into, or delete from, what a link at ``data/`` points at), so nothing outside the folder
    is ever changed through one; what they point at is left as it is. Only regular files and folders
    are mirrored (a FIFO or a device inside is left behind too)."""
    for folder, dirs, files in os.walk(source):  # os.walk lists a link to a folder without entering it
        rel = Path(folder).relative_to(source)
        (target / rel).mkdir(parents=True, exist_ok=True)
        for name in files:
            src, dst = Path(folder) / name, target / rel / name
            if not stat.S_ISREG(os.lstat(src).st_mode):
                continue
            try:
                os.link(src, dst)
            except OSError:
                shutil.copy2(src, dst)
        dirs[:] = [d for d in dirs if not (Path(folder) / d).is_symlink()]


@contextmanager
def atomic_folder(path: str | Path) -> Iterator[Path]:
    """Replace the folder ``path`` as a whole: yields a hidden staging folder beside it, filled with
    the current folder's files (hard links), and when the block ends without an error swaps it into
    place (two renames: the old folder aside, the new one in, then the old one deleted). An
    interrupted block leaves the previous folder as it was (its staging folder is removed the next
    time), so a reader never sees half the old version and half the new. One process at a time per
    folder (a lock beside it)."""
    path = Path(path)
    parent = ensure_folder(path.parent, "folder")
    if path.exists() and not path.is_dir():
        raise DataError(path, "cannot write the folder: a file of that name is in the way")
    with exclusive_lock(parent / f".{path.name}.lock"):
        for stale in [*parent.glob(f".{path.name}.new-*"), *parent.glob(f".{path.name}.old-*")]:
            shutil.rmtree(stale, ignore_errors=True)  # left by an interrupted replacement
        stage = parent / f".{path.name}.new-{os.getpid()}"
        old = parent / f".{path.name}.old-{os.getpid()}"
        try:
            stage.mkdir()
            if path.is_dir():
                _mirror(path, stage)
            yield stage
            if path.is_dir():
                os.rename(path, old)
            os.rename(stage, path)
        except OSError as exc:
            raise DataError(path, f"cannot replace the folder ({os_cause(exc)})") from None
        finally:
            shutil.rmtree(stage, ignore_errors=True)
            shutil.rmtree(old, ignore_errors=True)


# --------------------------------------------------------------------------------------------- locking


@contextmanager
def exclusive_lock(path: str | Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``path`` (created if missing) for the ``with`` block.

    For read-modify-write of a file several processes share (the download manifest): the kernel
    drops the lock when its holder dies, SIGKILL included, so a killed process never leaves a stale
    lock. Where locks are unavailable (not POSIX, some NFS mounts) the block runs unlocked.
    """
    try:
        # lazy: a POSIX-only module, and this module imports on every platform
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    path = Path(path)
    ensure_folder(path.parent, "folder")
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
    except OSError as exc:
        raise DataError(path, f"cannot create the lock file ({os_cause(exc)})") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:
            yield
            return
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
