"""Checking and unpacking zip and tar archives that may be hostile: one policy for both formats.

What an archive may hold: regular files and folders, under relative names without ``..``. Links
(symbolic or hard) are refused outright, in zips and tars alike: no dataset release this project
downloads needs one (they are trees of images, poses and text files), and a link is the one member
that can make a later write, or a later read, land outside the folder. Devices, FIFOs and other
special files are refused too. Every member is vetted before the first byte is written, so a
refused archive leaves nothing behind, and the refusal is one line naming the member.

Unpacking then never follows a link, even one that appeared by other means (another process, an
earlier archive unpacked into the same folder): every member is created component by component,
each folder opened with ``O_NOFOLLOW | O_DIRECTORY`` relative to its parent's descriptor (``dir_fd``)
and each file created with ``O_CREAT | O_EXCL | O_NOFOLLOW``, so a link where a folder is expected
stops the unpack instead of redirecting it, and a member never overwrites anything. When the last
member is written, the whole tree is walked once more and every entry must be a regular file or a
folder whose resolved path lies in the destination.

Unpacking is bounded (``UnpackLimits``): the bytes written in total, and each member's ratio of
written to compressed bytes (once the member is past ``ratio_floor``), are counted as they are
written, not taken from the headers' claims, and the chunk that would pass a limit is refused
before it is written, with one line naming the member and the option that raises the limit.
Integrity is checked by reading every member to its end (zip: each member's CRC; tar: the whole
stream, so a gzip checksum error shows too), under the same limits, so a bomb is caught before
anything is unpacked.
"""

from __future__ import annotations

import bz2
import errno
import lzma
import os
import re
import shutil
import stat
import tarfile
import zipfile
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import IO, Any

from scrbench.errors import DataError
from scrbench.files import os_cause

_DRIVE = re.compile(r"^[A-Za-z]:")
#: What reading a damaged archive raises (RuntimeError: an encrypted zip member;
#: NotImplementedError: a compression method zipfile does not know).
_CORRUPT = (zipfile.BadZipFile, tarfile.TarError, EOFError, zlib.error, OSError, ValueError, RuntimeError,
            NotImplementedError)
CHUNK_SIZE = 1 << 20
MIB = 1 << 20
GIB = 1 << 30
_NOFOLLOW = os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)


@dataclass(frozen=True)
class UnpackLimits:
    """How much one archive (with the archives nested in it) may unpack.

    ``max_bytes``: bytes written in total. ``max_ratio``: a member's written bytes per compressed
    byte, checked once the member has written ``ratio_floor`` bytes (small text files may compress
    well; images, which make up the releases, barely compress at all). Each dataset's default is in
    ``catalog`` (docs/datasets.md gives the numbers behind them); ``--max-unpacked`` and
    ``--max-ratio`` raise them.
    """

    max_bytes: int = 32 * GIB
    max_ratio: float = 100.0
    ratio_floor: int = MIB

    def __post_init__(self) -> None:
        if self.max_bytes <= 0 or not self.max_ratio > 0 or self.ratio_floor < 0:
            raise ValueError(f"unpack limits must be positive, got {self}")


@dataclass
class UnpackBudget:
    """Bytes written so far under one set of limits, shared by an archive and the archives nested in
    it (7-Scenes ships a zip per sequence inside each scene's zip)."""

    limits: UnpackLimits = field(default_factory=UnpackLimits)
    used: int = 0

    def release(self, n_bytes: int) -> None:
        """Give back the bytes of a file removed again (a nested zip, once unpacked)."""
        self.used = max(0, self.used - n_bytes)


class UnpackLimitError(DataError):
    """An archive would unpack past a limit: not a damaged file, so a download is kept."""


def human_bytes(n: float) -> str:
    """``34359738368`` -> ``32 GiB``: how limits are shown (and ``parse_size`` reads)."""
    for unit in ("B", "KiB", "MiB", "GiB"):
        if abs(n) < 1024 or unit == "GiB":
            return f"{n:g} {unit}" if unit == "B" else f"{n:.3g} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


_SIZE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([KMGT]?)(?:i?B)?\s*$", re.IGNORECASE)


def parse_size(text: str) -> int:
    """``"64G"``, ``"500M"``, ``"2TiB"``, ``"1000000"`` -> bytes (units are powers of 1024)."""
    match = _SIZE.match(text)
    if match is None or float(match.group(1)) <= 0:
        raise ValueError(f"expected a positive size such as 64G or 500M, got {text!r}")
    power = " KMGT".index(match.group(2).upper() or " ")
    return int(float(match.group(1)) * 1024**power)


# --------------------------------------------------------------------------------------------- the policy


def archive_kind(path: Path) -> str:
    """``"zip"`` or ``"tar"`` (any compression tarfile reads), from the content, not the name."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "archive not found")
    if zipfile.is_zipfile(path):
        return "zip"
    try:
        if tarfile.is_tarfile(path):
            return "tar"
    except _CORRUPT:
        pass
    raise DataError(path, "not a zip or tar archive (corrupt or truncated download?)")


#: Compressed streams a tar may come in: magic bytes -> a new decompressor that knows where its stream ends.
_STREAMS: tuple[tuple[bytes, str, Callable[[], Any]], ...] = (
    (b"\x1f\x8b", "gzip", lambda: zlib.decompressobj(wbits=31)),
    (b"BZh", "bzip2", lambda: bz2.BZ2Decompressor()),
    (b"\xfd7zXZ\x00", "xz", lambda: lzma.LZMADecompressor()),
)
_TAR_END = 1024  # two zero blocks of 512 bytes close a tar
_END_CHUNK = 1 << 20


def end_problem(path: Path) -> str | None:
    """Why a file does not reach an archive's end (None: it does), for a download that arrived
    without a stated length, whose end is only the server closing the connection: a zip without its
    end-of-central-directory record, a compressed stream without its end-of-stream marker (read to
    its end, memory bounded by one chunk), a plain tar without its closing zero blocks."""
    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(8)
        if head.startswith(b"PK"):
            return None if zipfile.is_zipfile(path) else "a zip without its end record"
        for magic, name, new in _STREAMS:
            if head.startswith(magic):
                fh.seek(0)
                return _stream_end_problem(fh, name, new)
        fh.seek(0, os.SEEK_END)
        size = fh.tell()
        if size >= _TAR_END:
            fh.seek(size - _TAR_END)
            if not fh.read(_TAR_END).strip(b"\x00"):
                return None
    return "no zip, compressed stream or tar end found"


def _stream_end_problem(fh: IO[bytes], name: str, new: Callable[[], Any]) -> str | None:
    """Decode a compressed stream (every member of a multi-member one) to its end marker, each call
    inflating at most ``_END_CHUNK`` bytes, so a bomb costs time bounded by the transfer, not memory."""
    decoder = new()
    data = b""
    try:
        while True:
            if not data:
                data = fh.read(_END_CHUNK)
                if not data:
                    return f"a {name} stream without its end"
            decoder.decompress(data, _END_CHUNK)
            if hasattr(decoder, "unconsumed_tail"):  # zlib keeps what it did not take
                data = decoder.unconsumed_tail
            else:  # bz2 and lzma keep it inside: drain it in bounded steps
                data = b""
                while not decoder.eof and not decoder.needs_input:
                    decoder.decompress(b"", _END_CHUNK)
            if decoder.eof:
                data = decoder.unused_data + data
                while not data.strip(b"\x00"):  # the end, or zero padding up to it
                    data = fh.read(_END_CHUNK)
                    if not data:
                        return None
                decoder = new()  # another member follows
    except (OSError, EOFError, ValueError, zlib.error, lzma.LZMAError) as exc:
        return f"a {name} stream that does not decode ({exc})"


def unsafe_name(name: str) -> str | None:
    """Why a member name may not be unpacked, or None when it stays inside the target folder."""
    if "\x00" in name:
        return "NUL character in the name"
    normal = name.replace("\\", "/")
    if normal.startswith("/") or _DRIVE.match(normal):
        return "absolute path"
    if ".." in normal.split("/"):
        return "'..' path component"
    if not _components(name):
        return "empty name"
    return None


def _components(name: str) -> list[str]:
    """A vetted member name as path components (``\\`` is a separator too; ``.`` and empty dropped)."""
    return [part for part in name.replace("\\", "/").split("/") if part not in ("", ".")]


def _refuse(archive: Path, member: str, why: str) -> DataError:
    return DataError(archive, f"unsafe archive member {member!r} ({why}); nothing was unpacked")


@dataclass(frozen=True)
class _Entry:
    """One member as the policy sees it, whatever the format."""

    name: str
    kind: str  # "file", "dir", "symlink", "hardlink" or "special"
    size: int  # the header's claim (counted again while writing)
    target: str = ""


def _vet(archive: Path, entry: _Entry) -> None:
    """The one policy (see the module docstring): a DataError naming a member that may not be unpacked."""
    why = unsafe_name(entry.name)
    if why:
        raise _refuse(archive, entry.name, why)
    if entry.kind in ("symlink", "hardlink"):
        kind = "symbolic" if entry.kind == "symlink" else "hard"
        raise _refuse(archive, entry.name, f"{kind} link to {entry.target!r}; links are never unpacked")
    if entry.kind == "special":
        raise _refuse(archive, entry.name, "device, FIFO or other special file")


def _zip_entry(info: zipfile.ZipInfo) -> _Entry:
    mode = info.external_attr >> 16
    if info.filename.endswith("/"):  # not ZipInfo.is_dir(): it raises IndexError on an empty name
        kind = "dir"
    elif stat.S_ISLNK(mode):
        kind = "symlink"
    elif stat.S_IFMT(mode) in (0, stat.S_IFREG):  # zips written on Windows carry no Unix mode
        kind = "file"
    elif stat.S_ISDIR(mode):
        kind = "dir"
    else:
        kind = "special"
    return _Entry(info.filename, kind, info.file_size, "<stored in the member>" if kind == "symlink" else "")


def _tar_entry(member: tarfile.TarInfo) -> _Entry:
    if member.isfile():
        kind = "file"
    elif member.isdir():
        kind = "dir"
    elif member.issym():
        kind = "symlink"
    elif member.islnk():
        kind = "hardlink"
    else:
        kind = "special"
    return _Entry(member.name, kind, member.size, member.linkname)


# --------------------------------------------------------------------------------------------- the meter


class _Meter:
    """Counts the bytes one pass writes (or reads, when checking) and refuses the chunk that would pass
    a limit, before it is written: the total (with what the budget already holds), the member's ratio,
    and the whole archive's ratio (so that many small members, each under the ratio floor, cannot add
    up to a bomb). ``commit`` adds the bytes to the shared budget."""

    def __init__(self, archive: Path, budget: UnpackBudget, commit: bool):
        self.archive, self.budget, self.commit = archive, budget, commit
        self.total = budget.used
        self.local = 0  # bytes of this archive alone
        try:
            self.archive_bytes: int | None = Path(archive).stat().st_size
        except OSError:
            self.archive_bytes = None

    def stream(self, fh: IO[bytes], name: str, compressed: Callable[[], int],
               sink: Callable[[bytes], object] | None = None) -> int:
        """Copy ``fh`` to ``sink`` (or just read it) in chunks, within the limits; the bytes it held."""
        limits = self.budget.limits
        done = 0
        while chunk := fh.read(CHUNK_SIZE):
            if self.total + len(chunk) > limits.max_bytes:
                raise UnpackLimitError(self.archive, f"member {name!r} would take the unpacked size past "
                                       f"{human_bytes(limits.max_bytes)} (--max-unpacked raises it); stopped "
                                       "before writing past it")
            allowed = max(limits.ratio_floor, limits.max_ratio * max(compressed(), 1))
            if done + len(chunk) > allowed:
                raise UnpackLimitError(self.archive, f"member {name!r} inflates more than {limits.max_ratio:g} "
                                       f"times its compressed size (--max-ratio raises it); stopped before "
                                       "writing past it")
            if self.archive_bytes is not None and self.local + len(chunk) > max(
                    limits.ratio_floor, limits.max_ratio * self.archive_bytes):
                raise UnpackLimitError(self.archive, f"member {name!r} would take the archive past "
                                       f"{limits.max_ratio:g} times its size (--max-ratio raises it); "
                                       "stopped before writing past it")
            if sink is not None:
                sink(chunk)
            done += len(chunk)
            self.local += len(chunk)
            self.total += len(chunk)
            if self.commit:
                self.budget.used += len(chunk)
        return done


@dataclass
class _Member:
    entry: _Entry
    open: Callable[[], IO[bytes]]
    compressed: Callable[[], int]


@contextmanager
def _members(path: Path, kind: str) -> Iterator[Iterator[_Member]]:
    """The members of an archive in order, each with a reader of its bytes and a count of the
    compressed bytes behind them (zip: the member's compressed size; tar: how far the stream
    has advanced since the member began)."""
    if kind == "zip":
        with zipfile.ZipFile(path) as zf:
            yield (_Member(_zip_entry(info), partial(zf.open, info),
                           lambda info=info: info.compress_size)  # type: ignore[misc]  # default binds the loop's value
                   for info in zf.infolist())
        return
    with open(path, "rb") as raw, tarfile.open(fileobj=raw, mode="r:*") as tf:
        def tar_members() -> Iterator[_Member]:
            for member in tf:
                start = raw.tell()
                # opened only for regular files (entry kind "file"), for which extractfile never returns None
                yield _Member(_tar_entry(member), lambda member=member: tf.extractfile(member),  # type: ignore[misc, arg-type]
                              lambda start=start: raw.tell() - start)  # type: ignore[misc]  # default binds the loop's value
        yield tar_members()


def _corrupt(path: Path, kind: str, exc: BaseException) -> DataError:
    return DataError(path, f"corrupt {kind} archive ({exc.__class__.__name__}: {exc})")


def _scan(path: Path, kind: str, content: bool, budget: UnpackBudget) -> list[_Entry]:
    """Vet every member (and, with ``content``, read each to its end under the limits)."""
    entries: list[_Entry] = []
    claimed = budget.used
    meter = _Meter(path, budget, commit=False)
    try:
        with _members(path, kind) as members:
            for member in members:
                _vet(path, member.entry)
                claimed += member.entry.size
                if claimed > budget.limits.max_bytes:  # a header's claim already passes it: no need to read on
                    raise UnpackLimitError(path, f"member {member.entry.name!r} would take the unpacked size "
                                           f"past {human_bytes(budget.limits.max_bytes)} (--max-unpacked "
                                           "raises it); nothing was unpacked")
                if content and member.entry.kind == "file":
                    with member.open() as fh:
                        meter.stream(fh, member.entry.name, member.compressed)
                entries.append(member.entry)
    except DataError:
        raise
    except _CORRUPT as exc:
        raise _corrupt(path, kind, exc) from None
    return entries


def check_archive(path: Path, content: bool = True, limits: UnpackLimits | None = None) -> str:
    """Check every member against the policy (and, with ``content``, its integrity, within
    ``limits``; see the module docstring); the archive's kind.

    ``content=False`` checks the names only (for an archive whose content was just checked).
    """
    kind = archive_kind(path)
    _scan(Path(path), kind, content, UnpackBudget(limits or UnpackLimits()))
    return kind


# --------------------------------------------------------------------------------------------- writing


def _write_error(archive: Path, name: str, exc: OSError) -> DataError:
    if exc.errno in (errno.ELOOP, errno.ENOTDIR, errno.EMLINK):
        return DataError(archive, f"member {name!r} would be written through a link or a file in its path; "
                                  "unpacking stopped")
    if exc.errno == errno.EEXIST:
        return DataError(archive, f"member {name!r} is listed twice (or names an existing file); unpacking stopped")
    return DataError(archive, f"cannot write member {name!r} ({os_cause(exc)})")


def _open_folder(parent_fd: int, parts: list[str]) -> int:
    """A descriptor of ``parent/parts...``, each folder created if missing and opened without
    following a link (``ELOOP`` / ``ENOTDIR`` when one is in the way)."""
    fd = os.dup(parent_fd)
    try:
        for part in parts:
            with suppress(FileExistsError):
                os.mkdir(part, 0o755, dir_fd=fd)
            child = os.open(part, os.O_RDONLY | os.O_DIRECTORY | _NOFOLLOW, dir_fd=fd)
            os.close(fd)
            fd = child
    except BaseException:
        os.close(fd)
        raise
    return fd


def _write_member(archive: Path, root_fd: int, member: _Member, meter: _Meter) -> None:
    """Create one member under ``root_fd`` without following a link; an OSError of the writing side
    (not of reading the archive) becomes one line naming the member."""
    name = member.entry.name
    parts = _components(name)
    try:
        if member.entry.kind == "dir":
            os.close(_open_folder(root_fd, parts))
            return
        folder = _open_folder(root_fd, parts[:-1])
        try:
            fd = os.open(parts[-1], os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW, 0o644, dir_fd=folder)
        finally:
            os.close(folder)
    except OSError as exc:
        raise _write_error(archive, name, exc) from None
    with os.fdopen(fd, "wb") as out, member.open() as fh:
        def write(chunk: bytes) -> None:
            try:
                out.write(chunk)
            except OSError as exc:
                raise _write_error(archive, name, exc) from None

        meter.stream(fh, name, member.compressed, write)
        try:
            out.flush()
        except OSError as exc:
            raise _write_error(archive, name, exc) from None


def _verify_tree(archive: Path, target: Path) -> None:
    """After the last member: every entry under ``target`` is a regular file or a folder whose resolved
    path lies in it (nothing can have made a link meanwhile; if something did, this says so)."""
    root = os.path.realpath(target)
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            path = os.path.join(folder, name)
            mode = os.lstat(path).st_mode
            inside = os.path.commonpath([os.path.realpath(path), root]) == root
            if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)) or not inside:
                raise DataError(archive, f"{os.path.relpath(path, root)!r} is a link or special file after "
                                         "unpacking; refused")


def unpack_archive(path: Path, target: Path, check_content: bool = True, budget: UnpackBudget | None = None) -> None:
    """Check ``path`` (see ``check_archive``), then unpack it into the folder ``target``.

    Member names are always checked first; ``check_content=False`` skips the separate integrity
    pass for an archive ``check_archive`` has just read (unpacking checks each CRC again anyway).
    ``budget`` carries the limits and the bytes already written (shared with nested archives).

    A failure while unpacking removes what this call wrote into ``target`` only when ``target``
    did not exist before; callers unpack into a fresh temporary folder and rename it.
    """
    path, target = Path(path), Path(target)
    budget = budget if budget is not None else UnpackBudget()
    kind = archive_kind(path)
    _scan(path, kind, check_content, budget)
    existed = target.exists()
    target.mkdir(parents=True, exist_ok=True)
    meter = _Meter(path, budget, commit=True)
    try:
        root_fd = os.open(target, os.O_RDONLY | os.O_DIRECTORY)
        try:
            with _members(path, kind) as members:
                for member in members:
                    _vet(path, member.entry)  # the same policy again: the file may have changed since
                    _write_member(path, root_fd, member, meter)
        finally:
            os.close(root_fd)
        _verify_tree(path, target)
    except DataError:
        if not existed:
            shutil.rmtree(target, ignore_errors=True)
        raise
    except _CORRUPT as exc:
        if not existed:
            shutil.rmtree(target, ignore_errors=True)
        raise DataError(path, f"cannot unpack ({exc.__class__.__name__}: {exc})") from None
    except BaseException:
        if not existed:
            shutil.rmtree(target, ignore_errors=True)
        raise


def archive_stem(name: str) -> str:
    """``ShopFacade.zip`` -> ``ShopFacade``; ``wayspots.tar.gz`` -> ``wayspots``."""
    for suffix in (".tar.gz", ".tar.bz2", ".tar.xz", ".tgz", ".zip", ".tar"):
        if name.lower().endswith(suffix):
            return name[: -len(suffix)]
    return Path(name).stem
