"""RequestGuard, the outermost layer of the app: a request id on every request and response, the body
limit and deadline, the UTF-8 and JSON checks the schema cannot make, and the Prometheus request metrics."""

from __future__ import annotations

import asyncio
import re
import time
import uuid

from prometheus_client import CollectorRegistry, Counter, Histogram

from service.errors import error_body, json_media_type

LATENCY_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0)
# Label values come from these sets only, so no request can add series: any other method is "OTHER" and a
# path no route matches is "unmatched".
METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "DELETE", "OPTIONS", "PATCH"})
REQUEST_ID = re.compile(rb"[A-Za-z0-9._-]{1,64}")


class Metrics:
    def __init__(self, registry: CollectorRegistry):
        self.requests = Counter("freemotion_requests", "HTTP requests", ["method", "route", "code"], registry=registry)
        self.latency = Histogram(
            "freemotion_request_seconds", "HTTP request latency", ["route"], buckets=LATENCY_BUCKETS, registry=registry
        )
        self.errors = Counter("freemotion_errors", "HTTP error responses by status code", ["code"], registry=registry)

    def record(self, method: str, route: str, code: int, seconds: float) -> None:
        method = method if method in METHODS else "OTHER"
        self.requests.labels(method, route, str(code)).inc()
        self.latency.labels(route).observe(seconds)
        if code >= 400:
            self.errors.labels(str(code)).inc()


class RequestGuard:
    """ASGI middleware around every request: gives it an id (X-Request-ID: the one it came with where that
    is a plain token, else a new one), refuses a body over the
    limit with 413 before anything parses it and one that takes longer than body_timeout to arrive with
    408 (both closing the connection), and records the metrics (a 500 too: on an exception it
    records 500 and re-raises it to the error handler)."""

    def __init__(
        self,
        app,
        max_body_bytes: int,
        metrics: Metrics,
        body_timeout: float = 10.0,
        send_request_id: bool = True,
        path_limits: dict[str, int] | None = None,
    ):
        self.app, self.max_body_bytes, self.metrics, self.body_timeout = app, max_body_bytes, metrics, body_timeout
        self.path_limits = path_limits or {}  # paths whose bodies have a limit of their own (a rig's upload)
        self.send_request_id = send_request_id  # False behind a proxy that sends the id itself (Ray Serve's)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        start, status = time.perf_counter(), 500
        request_id = given_request_id(scope) or uuid.uuid4().hex[:16]
        scope.setdefault("state", {})["request_id"] = request_id

        async def send_with_id(message):
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
                if self.send_request_id:
                    message["headers"] = [*message.get("headers", []), (b"x-request-id", request_id.encode())]
            await send(message)

        limit = self.path_limits.get(scope.get("path"), self.max_body_bytes)
        try:
            try:
                async with asyncio.timeout(self.body_timeout):
                    body = await read_body(receive, limit)
            except TimeoutError:  # a body trickled in holds a connection slot: it is cut
                await self.refuse(
                    send_with_id,
                    408,
                    f"body: the request body took longer than {self.body_timeout:g} s "
                    "to arrive (this server's body_timeout)",
                    request_id,
                    close=True,
                )
                return
            if body is None:
                setting = "max_body_bytes" if limit == self.max_body_bytes else "max_rig_bytes, in base64"
                await self.refuse(
                    send_with_id,
                    413,
                    f"body: the request body is larger than {limit} bytes (this server's {setting})",
                    request_id,
                    close=True,
                )
            elif json_media_type(content_type(scope)) and not utf8(body):
                await self.refuse(
                    send_with_id,
                    400,
                    "body: the body must be valid JSON in UTF-8 (it is not UTF-8)",
                    request_id,
                    [{"field": "body", "rule": "the body must be valid JSON in UTF-8", "type": "json_invalid"}],
                )
            else:
                await self.app(scope, replayed(body, receive), send_with_id)
        finally:
            route = scope.get("route")
            self.metrics.record(
                scope["method"], route.path if route else "unmatched", status, time.perf_counter() - start
            )

    @staticmethod
    async def refuse(
        send, status: int, message: str, request_id: str, fields: list | None = None, close: bool = False
    ) -> None:
        """Answer before the app sees the request; `close`: the unread rest of the body ends the connection."""
        body = error_body(status, message, request_id, fields)
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
        await send(
            {
                "type": "http.response.start",
                "status": status,
                "headers": headers + ([(b"connection", b"close")] if close else []),
            }
        )
        await send({"type": "http.response.body", "body": body})


async def read_body(receive, limit: float = float("inf")) -> bytes | None:
    """The whole body of an ASGI request, or None once it passes `limit` bytes (a Content-Length can lie,
    so count)."""
    chunks, size = [], 0
    while True:
        message = await receive()
        if message["type"] == "http.disconnect":
            break
        chunk = message.get("body", b"")
        size += len(chunk)
        if size > limit:
            return None
        chunks.append(chunk)
        if not message.get("more_body"):
            break
    return b"".join(chunks)


def replayed(body: bytes, receive):
    """An ASGI receive that gives the app the body read already, then passes the client's messages on."""
    sent = False

    async def receive_body():
        nonlocal sent
        if sent:
            return await receive()  # the app waits for the disconnect after its response
        sent = True
        return {"type": "http.request", "body": body, "more_body": False}

    return receive_body


def given_request_id(scope) -> str | None:
    """The X-Request-ID the request came with (a client's, or the proxy's in front), where it is a plain
    token that a log line can carry: 1-64 letters, digits, '.', '_' or '-'."""
    for name, value in scope.get("headers", []):
        if name == b"x-request-id" and REQUEST_ID.fullmatch(value):
            return value.decode("ascii")
    return None


def content_type(scope) -> str | None:
    for name, value in scope.get("headers", []):
        if name == b"content-type":
            return value.decode("latin-1")
    return None


def utf8(body: bytes) -> bool:
    try:
        body.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True
