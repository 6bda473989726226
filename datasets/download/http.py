"""Streaming HTTP downloads that survive interruptions, with the standard library only.

A download goes to ``<file>.part`` and is renamed when complete, so a file without ``.part`` is
always whole. After a dropped connection (in this run or an earlier one) it resumes with an HTTP
Range request, and trusts the answer only when the server replies 206 with a Content-Range that
starts at the byte reached (and, via If-Range, only for the same remote file); any other answer
restarts the file from zero. The announced size (Content-Length, or Content-Range's total) is
checked at the end.

What arrived is kept: the body is read with ``read1`` (whatever the socket has, never a fixed-size
block that a stall would throw away) and flushed to the part file as it comes, so a stalled or
dropped connection resumes at the last byte received. Every transfer is bounded in time
(``TransferLimits``): an overall deadline over all its connections, and a minimum rate over a
sliding window, so a server that drips a byte a second is dropped (and resumed) rather than waited
for; a stall is caught by the socket timeout, never longer than the window. Redirects are followed
to http(s) URLs only, and the URL the bytes finally came from is returned, so that a redirect to
another host is recorded with the scene. A failed write (a full disk) is one line naming the part
file, and an empty part file is never left behind.

Every transfer is bounded in size too (``TransferLimits.max_bytes``; the pipeline gives each
dataset's cap): an announced size above it is refused before a byte is written, and a body without
a stated length stops at it, the chunk that would pass it never written. A body shorter than its
stated length is incomplete and resumed; a body *without* a stated length ends only when the server
closes the connection, which a cut connection does too, so the caller's ``complete`` check (for
archives, ``archives.end_problem``: the archive's end record or end-of-stream marker) decides, and a
file without its end is resumed like a dropped connection, never renamed as whole.
"""

from __future__ import annotations

import http.client
import json
import os
import re
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit, urlunsplit

from scrbench.datasets.download.archives import human_bytes
from scrbench.errors import DataError, ScrbenchError
from scrbench.files import atomic_write_text, ensure_folder, os_cause
from scrbench.progress import progress_bar
from scrbench.version import __version__

CHUNK_SIZE = 1 << 20
USER_AGENT = f"scrbench/{__version__} (+urllib)"
_CONTENT_RANGE = re.compile(r"^bytes\s+(\d+)-(\d+)/(\d+|\*)$")
_UNSATISFIED_RANGE = re.compile(r"^bytes\s+\*/(\d+)$")
#: Errors of the connection itself, worth a retry (HTTP errors with a status are answers).
_TRANSIENT = (http.client.IncompleteRead, http.client.RemoteDisconnected, ConnectionError, TimeoutError,
              urllib.error.URLError, OSError)


def mirrored(url: str, mirror: str | None) -> str:
    """``url`` with its scheme and host replaced by ``mirror``'s (whose path, if any, is prefixed).

    ``mirrored("https://host/a/b.zip", "http://127.0.0.1:8000/m/")`` is
    ``"http://127.0.0.1:8000/m/a/b.zip"``.
    """
    if not mirror:
        return url
    base = urlsplit(mirror)
    if base.scheme not in ("http", "https") or not base.netloc:
        raise ScrbenchError(f"mirror must be an http(s) URL such as https://mirror.example.org/, got {mirror!r}")
    original = urlsplit(url)
    return urlunsplit((base.scheme, base.netloc, base.path.rstrip("/") + original.path, original.query, ""))


@dataclass(frozen=True)
class TransferLimits:
    """How long a download may take. ``deadline``: seconds for the whole download, every connection
    and wait included (None: none). ``min_rate``: bytes per second, averaged over ``rate_window``
    seconds of one connection; a slower connection is dropped and resumed (it counts as a retry).
    ``timeout``: the longest wait for a connection or for the next bytes (capped by the window).
    ``max_bytes``: the most bytes the downloaded file may hold (None: no cap; ``scrbench download``
    always gives one, its dataset's)."""

    deadline: float | None = 24 * 3600.0
    min_rate: float = 1024.0
    rate_window: float = 60.0
    timeout: float = 60.0
    max_bytes: int | None = None

    def __post_init__(self) -> None:
        if (self.deadline is not None and not self.deadline > 0) or self.min_rate < 0 or not self.rate_window > 0 \
                or not self.timeout > 0 or (self.max_bytes is not None and self.max_bytes <= 0):
            raise ValueError(f"transfer limits must be positive, got {self}")


@dataclass
class Fetched:
    """What a download did: bytes taken over from an earlier partial file, connection attempts, and
    the URL the bytes came from (after redirects)."""

    path: Path
    size: int
    resumed_from: int
    attempts: int
    final_url: str = ""


class _TooSlow(Exception):
    """A connection fell below the minimum rate: dropped and resumed like a lost one."""


class _Redirects(urllib.request.HTTPRedirectHandler):
    """Follow redirects to http(s) URLs only (urllib would also follow one to ftp)."""

    def redirect_request(self, req, fp, code, msg, headers, newurl):
        if urlsplit(newurl).scheme not in ("http", "https"):
            raise DataError(req.full_url, f"redirected to {newurl!r}, which is not an http(s) URL; refused")
        return super().redirect_request(req, fp, code, msg, headers, newurl)


_OPENER = urllib.request.build_opener(_Redirects())


class _Pace:
    """The deadline of a whole download and the rate of one connection."""

    def __init__(self, limits: TransferLimits, deadline_at: float | None):
        self.limits, self.deadline_at = limits, deadline_at
        self.window_start, self.window_bytes = time.monotonic(), 0

    def remaining(self) -> float | None:
        return None if self.deadline_at is None else self.deadline_at - time.monotonic()

    def socket_timeout(self) -> float:
        """The longest a single wait may take: never past the window (a stall is a slow connection)
        nor past the deadline."""
        wait = min(self.limits.timeout, self.limits.rate_window)
        left = self.remaining()
        return max(0.01, wait if left is None else min(wait, left))

    def expired(self) -> bool:
        left = self.remaining()
        return left is not None and left <= 0

    def add(self, n_bytes: int) -> None:
        """Count bytes received; ``_TooSlow`` when the last full window was below the minimum rate."""
        self.window_bytes += n_bytes
        now = time.monotonic()
        elapsed = now - self.window_start
        if elapsed >= self.limits.rate_window:
            if self.window_bytes < self.limits.min_rate * elapsed:
                raise _TooSlow(f"slower than {self.limits.min_rate:g} bytes/s for {elapsed:.3g} s")
            self.window_start, self.window_bytes = now, 0


def _part_paths(dest: Path) -> tuple[Path, Path]:
    return dest.with_name(dest.name + ".part"), dest.with_name(dest.name + ".part.json")


def _load_state(state_path: Path, url: str) -> dict[str, Any]:
    try:
        state = json.loads(state_path.read_text())
    except (OSError, ValueError):
        return {}
    return state if isinstance(state, dict) and state.get("url") == url else {}


def _content_range(value: str | None) -> tuple[int, int, int | None] | None:
    match = _CONTENT_RANGE.match((value or "").strip())
    if match is None:
        return None
    start, end, total = match.groups()
    return int(start), int(end), None if total == "*" else int(total)


def _length(value: str | None) -> int | None:
    try:
        return int(value) if value is not None else None
    except ValueError:
        return None


def _discard(*paths: Path) -> None:
    for path in paths:
        path.unlink(missing_ok=True)


def download(
    url: str,
    dest: Path,
    *,
    progress: bool = True,
    retries: int = 5,
    backoff: float = 1.0,
    limits: TransferLimits | None = None,
    complete: Callable[[Path], str | None] | None = None,
) -> Fetched:
    """Download ``url`` to ``dest`` (see the module docstring); a DataError naming the URL on failure.

    ``retries`` counts reconnections after a dropped, stalled or too slow connection or a restart;
    the n-th waits ``backoff * (n - 1)`` seconds (the first is immediate). An interrupted download
    keeps its ``.part`` file (unless empty), so rerunning resumes it. ``complete(part)`` says why a
    body that came without a stated length is not whole (None: it is); without it such a body is
    taken as whole.
    """
    dest = Path(dest)
    limits = limits or TransferLimits()
    ensure_folder(dest.parent, "download folder")
    part, state_path = _part_paths(dest)
    started = time.monotonic()
    deadline_at = None if limits.deadline is None else started + limits.deadline
    try:
        return _download(url, dest, part, state_path, progress, retries, backoff, limits, deadline_at, complete)
    except BaseException:
        # A partial download is kept for the next run, an empty one is not.
        if not part.exists() or part.stat().st_size == 0:
            _discard(part, state_path)
        raise


def _download(url: str, dest: Path, part: Path, state_path: Path, progress: bool, retries: int, backoff: float,
              limits: TransferLimits, deadline_at: float | None,
              complete: Callable[[Path], str | None] | None) -> Fetched:
    """The loop of ``download`` (which cleans up after it)."""
    state = _load_state(state_path, url)
    if not state:
        part.unlink(missing_ok=True)
    resumed_from = part.stat().st_size if part.exists() else 0
    total: int | None = state.get("total")
    attempts = 0
    final_url = url
    deadline = _Pace(limits, deadline_at)
    bar = progress_bar(total=total, initial=resumed_from, unit="B", unit_scale=True, unit_divisor=1024,
                       desc=dest.name, disable=not progress, leave=False)

    def retry(reason: str, restart: bool = False) -> None:
        nonlocal attempts
        if restart:
            part.unlink(missing_ok=True)
            bar.reset(total=total)
        have = part.stat().st_size if part.exists() else 0
        if attempts > retries:
            raise DataError(url, f"download failed after {retries} retries at byte {have}"
                                 f"{f' of {total}' if total else ''} ({reason}); rerun to resume")
        wait = backoff * max(0, attempts - 1)
        left = deadline.remaining()
        if left is not None and left <= wait:
            raise DataError(url, f"download did not finish within its {limits.deadline:g} s deadline "
                                 f"(--deadline), at byte {have}{f' of {total}' if total else ''} ({reason}); "
                                 "rerun to resume")
        time.sleep(wait)

    def write_error(exc: OSError) -> DataError:
        have = part.stat().st_size if part.exists() else 0
        return DataError(part, f"cannot write the download ({os_cause(exc)}) at byte {have}"
                               f"{'; rerun to resume' if have else ''}")

    try:
        while True:
            attempts += 1
            have = part.stat().st_size if part.exists() else 0
            headers = {"User-Agent": USER_AGENT, "Accept-Encoding": "identity"}
            if have:
                headers["Range"] = f"bytes={have}-"
                validator = state.get("etag") or state.get("last_modified")
                if validator:
                    headers["If-Range"] = validator
            pace = _Pace(limits, deadline_at)
            try:
                response = _OPENER.open(urllib.request.Request(url, headers=headers), timeout=pace.socket_timeout())
            except urllib.error.HTTPError as exc:
                if exc.code == 416 and have:
                    match = _UNSATISFIED_RANGE.match((exc.headers.get("Content-Range") or "").strip())
                    remote = int(match.group(1)) if match else None
                    if remote is not None and remote == have and total in (None, have):
                        break  # the partial file was already whole
                    if remote is not None and total is not None and remote != total:
                        _discard(part, state_path)
                        raise DataError(url, f"server announced {total} bytes, then {remote}: "
                                             "the remote file changed or the server is inconsistent") from None
                    retry("the server refused to resume", restart=True)
                    continue
                if exc.code >= 500:
                    retry(f"HTTP {exc.code} {exc.reason}")
                    continue
                raise DataError(url, f"HTTP {exc.code} {exc.reason}") from None
            except _TRANSIENT as exc:
                retry(f"cannot connect: {getattr(exc, 'reason', exc)}")
                continue

            with response:
                final_url = response.geturl()
                status = response.status
                if status == 206:
                    content_range = _content_range(response.headers.get("Content-Range"))
                    if content_range is None or content_range[0] != have:
                        # Not the range asked for: nothing it sends can be appended.
                        retry(f"the server answered another range ({response.headers.get('Content-Range')})",
                              restart=True)
                        continue
                    announced = content_range[2]
                    mode = "ab"
                elif status == 200:
                    if have:  # the server ignored the Range request, or the file changed (If-Range)
                        part.unlink(missing_ok=True)
                        have = 0
                        bar.reset(total=total)
                    announced = _length(response.headers.get("Content-Length"))
                    mode = "wb"
                else:
                    raise DataError(url, f"unexpected HTTP status {status}")
                if announced is not None and total is not None and announced != total:
                    if status == 206:
                        _discard(part, state_path)
                        raise DataError(url, f"server announced {total} bytes, then {announced}: the remote "
                                             "file changed or the server is inconsistent")
                    bar.reset(total=announced)
                total = announced if announced is not None else total
                cap = limits.max_bytes
                if cap is not None and total is not None and total > cap:
                    raise DataError(url, f"the server announces {total} bytes ({human_bytes(total)}), more than "
                                         f"the {human_bytes(cap)} ({cap} bytes) this download may take "
                                         "(--max-download raises it); nothing more was downloaded")
                state = {"url": url, "total": total, "etag": response.headers.get("ETag"),
                         "last_modified": response.headers.get("Last-Modified")}
                atomic_write_text(state_path, json.dumps(state))
                if bar.total != total:
                    bar.total = total
                    bar.refresh()
                dropped: str | None = None
                try:
                    fh = open(part, mode)  # noqa: SIM115 - opened apart, so a failure names the part file
                except OSError as exc:
                    raise write_error(exc) from None
                received = have  # what the part file holds
                with fh:  # a failing write (disk full) is no reason to retry
                    while True:
                        try:
                            chunk = response.read1(CHUNK_SIZE)
                        except _TRANSIENT as exc:
                            dropped = f"connection dropped: {exc.__class__.__name__}"
                            break
                        if not chunk:
                            break
                        if cap is not None and received + len(chunk) > cap:  # the passing chunk is not written
                            raise DataError(url, f"the download would pass the {human_bytes(cap)} ({cap} bytes) "
                                                 f"it may take (--max-download raises it) after byte {received}, "
                                                 "with no end announced; the bytes received are kept to resume")
                        received += len(chunk)
                        try:
                            fh.write(chunk)
                            fh.flush()  # what arrived survives a stall, a drop, a kill
                        except OSError as exc:
                            raise write_error(exc) from None
                        bar.update(len(chunk))
                        if deadline.expired():
                            dropped = "deadline"
                            break
                        try:
                            pace.add(len(chunk))
                        except _TooSlow as exc:
                            dropped = str(exc)
                            break
                if dropped == "deadline":
                    have = part.stat().st_size
                    raise DataError(url, f"download did not finish within its {limits.deadline:g} s deadline "
                                         f"(--deadline), at byte {have}{f' of {total}' if total else ''}; "
                                         "rerun to resume")
                if dropped is not None:
                    retry(dropped)
                    continue
            have = part.stat().st_size if part.exists() else 0
            if total is None:
                # no stated length: a close is the end only if the file holds it
                problem = complete(part) if complete is not None and have else None
                if problem is None:
                    break
                retry(f"connection closed at byte {have} before the archive's end ({problem})")
                continue
            if have == total:
                break
            if have > total:
                _discard(part, state_path)
                raise DataError(url, f"received {have} bytes, more than the {total} announced")
            retry(f"connection closed at byte {have} of {total}")
    finally:
        bar.close()
    size = part.stat().st_size if part.exists() else 0
    if not part.exists():  # a whole, empty remote file
        part.touch()
    os.replace(part, dest)
    state_path.unlink(missing_ok=True)
    return Fetched(path=dest, size=size, resumed_from=resumed_from, attempts=attempts, final_url=final_url)
