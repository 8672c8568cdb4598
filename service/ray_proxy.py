"""What runs in Ray Serve's HTTP proxy in front of the replicas (service/ray_app.py): ProxyGuard.

- Ray's own answers become ours. The proxy answers some requests itself in plain text: a 429 past its
  queue, a 500 when the replica that held a request died. ProxyGuard rewrites every such answer into the
  service's JSON error body (service/errors.py), keeping its status and its Retry-After.
- No request is lost with a replica. A request whose replica died before it sent a byte of its answer
  (where Ray's proxy sends none, or raises) is sent again, to the replicas that are up, at most RETRIES
  times. Generation is deterministic for a given seed, so a request that names no seed gets one drawn
  here, before the first dispatch: a retry returns the same motion as the first try would have.

Ray loads it through RAY_SERVE_HTTP_PROXY_CALLBACK_IMPORT_PATH=service.ray_proxy:proxy_middlewares,
which `freemotion serve --ray` sets before it starts Ray, and deploy/ray/serve.yaml and the Kubernetes
manifests set for their clusters.
"""

from __future__ import annotations

import json
import secrets

from starlette.middleware import Middleware

from service.errors import error_body, shortened
from service.middleware import read_body, replayed

RETRIES = 2  # sends again of a request whose replica died
# A larger body with a Content-Length is passed through once, unread (the app refuses it anyway); a chunked
# one, whose size shows only as it is read, is refused here past it (413).
MAX_REPLAYED_BYTES = 1024 * 1024
SEEDED_PATHS = ("/v1/motions", "/v1/jobs")
MAX_SEED = 2**32 - 1


def proxy_middlewares() -> list[Middleware]:
    """Ray Serve's HTTP proxy callback: the middlewares it runs before any replica."""
    return [Middleware(ProxyGuard)]


def header(scope, name: bytes) -> str | None:
    for key, value in scope.get("headers", []):
        if key == name:
            return value.decode("latin-1")
    return None


def seeded(scope, body: bytes) -> bytes:
    """A motion request's JSON body with a seed drawn where it names none (anything else as it is)."""
    if scope["method"] != "POST" or scope["path"] not in SEEDED_PATHS:
        return body
    try:
        request = json.loads(body)
    except ValueError:
        return body
    if not isinstance(request, dict) or request.get("seed") is not None:
        return body
    return json.dumps({**request, "seed": secrets.randbelow(MAX_SEED + 1)}).encode()


class ProxyGuard:
    """ASGI middleware in Ray's proxy: the module docstring says what it does."""

    def __init__(self, app, retries: int = RETRIES):
        self.app, self.retries = app, retries

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        length = header(scope, b"content-length")
        if length is not None and length.isdigit() and int(length) > MAX_REPLAYED_BYTES:
            return await self.app(scope, receive, send)  # not replayable: passed through as it is
        body = await read_body(receive, MAX_REPLAYED_BYTES)
        if body is None:  # a chunked body past the bound: one with a Content-Length past it went through above
            return await send_json_error(
                scope,
                send,
                {"status": 413, "headers": []},
                (
                    f"body: the request body is larger than {MAX_REPLAYED_BYTES} bytes, more than this deployment "
                    "takes in chunks"
                ).encode(),
            )
        body = seeded(scope, body)
        scope = {
            **scope,
            "headers": [(k, v) for k, v in scope["headers"] if k != b"content-length"]
            + [(b"content-length", str(len(body)).encode())],
        }
        for attempt in range(self.retries + 1):
            held = HeldAnswer(send)
            try:
                await self.app(scope, replayed(body, receive), held)
            except Exception as error:  # the replica died under the request: Ray raises in its proxy
                if held.passing:  # part of the answer is out: nothing to retry, the connection ends
                    raise
                held.fail(type(error).__name__)
            if held.start is None and not held.passing:  # Ray's proxy sends no answer for a replica that died
                held.fail("the replica died")
            if not held.replica_died or attempt == self.retries:
                break
        if held.start is not None:  # Ray's own answer, held back: ours instead
            await send_json_error(scope, send, held.start, held.body)


class HeldAnswer:
    """The `send` of one try: the app's own answers (JSON, files, streams) go out as they come; one of
    Ray's plain-text errors is held back, to be sent again or rewritten."""

    def __init__(self, send):
        self.send, self.start, self.body = send, None, b""
        self.passing = False

    def fail(self, reason: str) -> None:
        """The try ended before any answer (an exception, or none sent): a 500, as for a dead replica."""
        self.start = {"type": "http.response.start", "status": 500, "headers": []}
        self.body = reason.encode()

    @property
    def replica_died(self) -> bool:
        return self.start is not None and self.start["status"] >= 500

    async def __call__(self, message):
        if message["type"] == "http.response.start":
            content_type = dict(message.get("headers", [])).get(b"content-type", b"")
            if message["status"] >= 400 and not content_type.startswith(b"application/json"):
                self.start = message
                return
            self.passing = True
        if self.passing:
            await self.send(message)
        elif message["type"] == "http.response.body":
            self.body += message.get("body", b"")


async def send_json_error(scope, send, start: dict, text: bytes) -> None:
    status = start["status"]
    request_id = header(scope, b"x-request-id") or "none"
    message = shortened(text.decode("utf-8", "replace").strip() or "error", 300)
    if status >= 500:
        message = f"a replica failed while it held this request, {RETRIES} times ({message}); retry it"
    body = error_body(status, message, request_id)
    kept = [(k, v) for k, v in start.get("headers", []) if k.lower() in (b"retry-after", b"x-request-id")]
    if any(k.lower() == b"retry-after" for k, _ in kept):  # busy: as service/busy.py busy_headers
        kept.append((b"connection", b"close"))
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": kept + [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())],
        }
    )
    await send({"type": "http.response.body", "body": body})
