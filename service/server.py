"""uvicorn as `freemotion serve` runs it: bounded connections, request heads of at most 16 KiB, and a
deadline for request headers.

uvicorn times out idle keep-alive connections but not a client that opens a connection and sends its
headers slowly (or never): every such connection would stay open. HeaderDeadlineProtocol, uvicorn's h11
protocol with a timer, closes a connection whose request headers are not complete within
header_timeout seconds of its opening or of the previous response.
"""

from __future__ import annotations

import asyncio
import uuid

import h11
import uvicorn
from uvicorn.protocols.http.h11_impl import H11Protocol
from uvicorn.supervisors import Multiprocess

from service.errors import error_body
from service.settings import Settings

# The bound on a request line and headers (h11's default for a head not yet complete, 16 KiB). h11 holds
# it only for a head that arrives in pieces; HeaderDeadlineProtocol counts one that comes in one write too.
MAX_HEADER_BYTES = 16 * 1024
HEAD_END = b"\r\n\r\n"


class HeaderDeadlineProtocol(H11Protocol):
    """The deadline is the server's config's `header_timeout` (uvicorn_config sets it)."""

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self.header_timer: asyncio.TimerHandle | None = None
        self.arm_header_timer()

    def arm_header_timer(self) -> None:
        if self.header_timer is None:
            self.header_timer = self.loop.call_later(self.config.header_timeout, self.headers_too_slow)

    def cancel_header_timer(self) -> None:
        if self.header_timer is not None:
            self.header_timer.cancel()
            self.header_timer = None

    def data_received(self, data: bytes) -> None:
        if self.conn.their_state is h11.IDLE and self.head_refused(data):
            return
        super().data_received(data)
        if self.conn.their_state is not h11.IDLE:  # the request line and headers are in
            self.cancel_header_timer()

    def head_refused(self, data: bytes) -> bool:
        """Whether the request head, `data` added to what came of it before, is refused, answered and the
        connection closed: 431 past MAX_HEADER_BYTES; 400 for both a Transfer-Encoding and a
        Content-Length, which RFC 9112 (6.1) says to reject (behind a proxy that reads the other one, it
        smuggles a request in). What is kept of the head is bounded by the limit."""
        head = getattr(self, "head", b"") + data
        end = head.find(HEAD_END)
        if (end if end >= 0 else len(head)) > MAX_HEADER_BYTES:
            return self.refuse(
                431,
                "Request Header Fields Too Large",
                f"the request line and headers are larger than {MAX_HEADER_BYTES} bytes",
            )
        self.head = b"" if end >= 0 else head  # the head is complete: the next request counts afresh
        names = {line.split(b":", 1)[0].strip().lower() for line in head[:end].split(b"\r\n")[1:]} if end >= 0 else ()
        if b"transfer-encoding" in names and b"content-length" in names:
            return self.refuse(
                400,
                "Bad Request",
                "a request may not have both a Transfer-Encoding and a Content-Length (RFC 9112, 6.1)",
            )
        return False

    def refuse(self, status: int, reason: str, message: str) -> bool:
        body = error_body(status, message, uuid.uuid4().hex[:16])
        self.transport.write(
            b"HTTP/1.1 %d %s\r\ncontent-type: application/json\r\nconnection: close\r\n"
            b"content-length: %d\r\n\r\n%s" % (status, reason.encode(), len(body), body)
        )
        self.transport.close()
        return True

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if self.conn.their_state is h11.IDLE and not self.transport.is_closing():  # waiting for the next request
            self.arm_header_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        self.cancel_header_timer()
        super().connection_lost(exc)

    def headers_too_slow(self) -> None:
        self.header_timer = None
        if self.conn.their_state is h11.IDLE and not self.transport.is_closing():
            self.transport.close()


def uvicorn_config(
    app, settings: Settings, host: str | None = None, port: int | None = None, **options
) -> uvicorn.Config:
    """The server's connection limits from the settings: header deadline, keep-alive, how many
    connections and requests at once (past it 503), and the drain time after SIGTERM. The config
    pickles (uvicorn sends it to each worker process), so the deadline is an attribute of it."""
    config = uvicorn.Config(
        app,
        host=host or settings.host,
        port=port or settings.port,
        http=HeaderDeadlineProtocol,
        timeout_keep_alive=settings.keep_alive,
        limit_concurrency=settings.max_connections,
        timeout_graceful_shutdown=settings.drain_timeout,
        h11_max_incomplete_event_size=MAX_HEADER_BYTES,
        **options,
    )
    config.header_timeout = settings.header_timeout
    return config


def serve_workers(settings: Settings, host: str | None = None, port: int | None = None) -> int:
    """`settings.workers` server processes on one socket, each with the whole app (its own engine,
    lanes and batchers, so no process waits on another's interpreter lock), under uvicorn's supervisor,
    which starts a worker again when one dies. Each worker reads the settings from the environment
    (FREEMOTION_*), as this process did; host and port are the command line's."""
    config = uvicorn_config("service.app:create_app", settings, host, port, factory=True, workers=settings.workers)
    socket = config.bind_socket()
    Multiprocess(config, sockets=[socket]).run()
    return 0
