"""A local HTTP server for the download tests: serves bytes by path, honours Range requests, and has
switches to misbehave (drop the connection once half-way, announce a wrong size or none, answer
another range than asked, ignore Range, stall once after some bytes, drip bytes slowly, redirect). It records
every request so tests can see what the client asked. Nothing sleeps past the test: a stall or a
drip ends when the client goes away or the server closes."""

from __future__ import annotations

import hashlib
import re
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

_RANGE = re.compile(r"^bytes=(\d+)-$")


@dataclass
class Request:
    path: str
    range: str | None
    if_range: str | None


@dataclass
class ArchiveServer:
    """``with ArchiveServer() as server: server.files["/a/b.zip"] = data; server.url`` is the mirror."""

    files: dict[str, bytes] = field(default_factory=dict)
    requests: list[Request] = field(default_factory=list)
    #: Cut the body of the next response after this many bytes (then reset to None).
    drop_after: int | None = None
    #: Announce this many bytes more than are sent (every response).
    extra_length: int = 0
    #: Answer Range requests with a 206 for a range starting at 0 (a broken server).
    wrong_range: bool = False
    #: Answer Range requests with the whole file (status 200), as servers without range support do.
    ignore_range: bool = False
    #: Send this many bytes of the next ``stalls`` responses, then stop sending (without closing)
    #: until the client gives up (then reset to None).
    stall_after: int | None = None
    stalls: int = 1
    #: Send every response one byte at a time, this many seconds apart.
    drip: float | None = None
    #: Path -> URL: answer a GET of the path with a 302 to the URL.
    redirects: dict[str, str] = field(default_factory=dict)
    #: Send no Content-Length: the body ends when the server closes the connection (HTTP/1.0 style).
    no_length: bool = False

    def __enter__(self) -> ArchiveServer:
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args: object) -> None:
                pass

            def do_GET(self) -> None:
                server.requests.append(Request(self.path, self.headers.get("Range"), self.headers.get("If-Range")))
                if self.path in server.redirects:
                    self.send_response(302)
                    self.send_header("Location", server.redirects[self.path])
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                    return
                data = server.files.get(self.path)
                if data is None:
                    self.send_error(404)
                    return
                etag = '"' + hashlib.sha256(data).hexdigest()[:16] + '"'
                start = 0
                match = _RANGE.match(self.headers.get("Range") or "")
                if match and not server.ignore_range and self.headers.get("If-Range") in (None, etag):
                    start = 0 if server.wrong_range else int(match.group(1))
                    if start >= len(data):
                        self.send_response(416)
                        self.send_header("Content-Range", f"bytes */{len(data)}")
                        self.send_header("Content-Length", "0")
                        self.end_headers()
                        return
                    self.send_response(206)
                    announced = len(data) + server.extra_length
                    self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{announced}")
                else:
                    self.send_response(200)
                body = data[start:]
                if server.no_length:
                    self.close_connection = True
                else:
                    self.send_header("Content-Length", str(len(body) + server.extra_length))
                self.send_header("Accept-Ranges", "bytes")
                self.send_header("ETag", etag)
                self.end_headers()
                if server.stall_after is not None:
                    head, server.stalls = body[: server.stall_after], server.stalls - 1
                    if server.stalls <= 0:
                        server.stall_after = None
                    self.wfile.write(head)
                    self.wfile.flush()
                    server._closing.wait(10.0)  # the client times out long before
                    self.close_connection = True
                    return
                if server.drop_after is not None:
                    body, server.drop_after = body[: server.drop_after], None
                    self.close_connection = True
                elif server.extra_length:
                    self.close_connection = True
                if server.drip is not None:
                    for i in range(len(body)):
                        if server._closing.is_set():
                            break
                        try:
                            self.wfile.write(body[i:i + 1])
                            self.wfile.flush()
                        except OSError:  # the client gave up: what the test wanted
                            break
                        time.sleep(server.drip)
                    self.close_connection = True
                    return
                self.wfile.write(body)
                self.wfile.flush()

        self._closing = threading.Event()
        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._thread = threading.Thread(target=self._httpd.serve_forever, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._closing.set()
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join()

    @property
    def url(self) -> str:
        host, port = self._httpd.server_address[:2]
        return f"http://{host}:{port}/"

    def requests_for(self, path: str) -> list[Request]:
        return [r for r in self.requests if r.path == path]
