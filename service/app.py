"""The REST service: `create_app(settings)` builds a FastAPI app whose lifespan loads the engine and
starts admission; the routes are service/routes.py, the request and response schemas service/schemas.py.

    POST /v1/motions       text, person count and joint targets in; JSON, GLB or BVH motion out
    GET  /v1/capabilities  model, fps, limits, skeleton, defaults, formats
    GET  /healthz          liveness;  GET /readyz: 503 until the bundle is loaded
    GET  /metrics          Prometheus text: requests, latency, errors by status code, lanes
    GET  /docs             the OpenAPI contract in Swagger UI, its assets served from this process

The layers, outside in: RequestGuard (request id, body limit, UTF-8, metrics), the Host guard, CORS, the
HTTP routes (API keys, validation against the schema and the server's limits), admission (cost estimate,
lane, refusal; service/admission.py) and the two lanes' batchers, which see only validated requests.

Errors: every bad input is a 4xx whose message names the field and the rule (422 for a request that
breaks the contract, 400 for a body that is not JSON in UTF-8, 413 for one over max_body_bytes, 415 for
one that is not sent as JSON), and the body is always {"error": {"code", "message", "request_id",
"fields"?}}; an internal failure is a 500 carrying the request id that the log line of its traceback also
carries. Each app has its own metrics registry and keeps its engine in app.state, set by the lifespan:
no module-level state.
"""
from __future__ import annotations

import json
import logging
import time
import uuid
from contextlib import asynccontextmanager
from email.message import Message

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import Response
from fastapi_offline import FastAPIOffline
from prometheus_client import CollectorRegistry, Counter, Histogram
from starlette.exceptions import HTTPException
from starlette.middleware.cors import CORSMiddleware
from starlette.middleware.trustedhost import TrustedHostMiddleware

from export.bundle import BundleError
from service.admission import Admission
from service.engine import Engine
from service.openapi import openapi_with_limits
from service.routes import router
from service.settings import Settings

log = logging.getLogger("freemotion.service")
REQUEST_ID_HEADER = "X-Request-ID"
LATENCY_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0)
# Label values come from these sets only, so no request can add series: any other method is "OTHER" and a
# path no route matches is "unmatched".
METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "DELETE", "OPTIONS", "PATCH"})


class Metrics:
    def __init__(self, registry: CollectorRegistry):
        self.requests = Counter("freemotion_requests", "HTTP requests", ["method", "route", "code"],
                                registry=registry)
        self.latency = Histogram("freemotion_request_seconds", "HTTP request latency", ["route"],
                                 buckets=LATENCY_BUCKETS, registry=registry)
        self.errors = Counter("freemotion_errors", "HTTP error responses by status code", ["code"],
                              registry=registry)

    def record(self, method: str, route: str, code: int, seconds: float) -> None:
        method = method if method in METHODS else "OTHER"
        self.requests.labels(method, route, str(code)).inc()
        self.latency.labels(route).observe(seconds)
        if code >= 400:
            self.errors.labels(str(code)).inc()


def error_body(status: int, message: str, request_id: str, fields: list | None = None) -> bytes:
    body = {"error": {"code": status, "message": message, "request_id": request_id}}
    if fields is not None:
        body["error"]["fields"] = fields
    return json.dumps(body).encode()


class RequestGuard:
    """ASGI middleware around every request: gives it an id (X-Request-ID), refuses a body over the
    limit with 413 before anything parses it, and records the metrics (a 500 too: on an exception it
    records 500 and re-raises it to the error handler)."""

    def __init__(self, app, max_body_bytes: int, metrics: Metrics):
        self.app, self.max_body_bytes, self.metrics = app, max_body_bytes, metrics

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        start, status = time.perf_counter(), 500
        request_id = uuid.uuid4().hex[:16]
        scope.setdefault("state", {})["request_id"] = request_id

        async def send_with_id(message):
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
                message["headers"] = [*message.get("headers", []), (b"x-request-id", request_id.encode())]
            await send(message)

        try:
            body = await self.read_body(receive)
            if body is None:
                await self.refuse(send_with_id, 413, f"body: the request body is larger than {self.max_body_bytes} "
                                  "bytes (this server's max_body_bytes)", request_id, close=True)
            elif json_media_type(content_type(scope)) and not utf8(body):
                await self.refuse(send_with_id, 400, "body: the body must be valid JSON in UTF-8 (it is not UTF-8)",
                                  request_id, [{"field": "body", "rule": "the body must be valid JSON in UTF-8",
                                                "type": "json_invalid"}])
            else:
                await self.app(scope, self.replay(body, receive), send_with_id)
        finally:
            route = scope.get("route")
            self.metrics.record(scope["method"], route.path if route else "unmatched", status,
                                time.perf_counter() - start)

    async def read_body(self, receive) -> bytes | None:
        """The whole body, or None once it passes max_body_bytes (a Content-Length can lie, so count)."""
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                break
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_body_bytes:
                return None
            chunks.append(chunk)
            if not message.get("more_body"):
                break
        return b"".join(chunks)

    @staticmethod
    def replay(body: bytes, receive):
        sent = False

        async def receive_body():
            nonlocal sent
            if sent:
                return await receive()  # the app waits for the disconnect after its response
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}

        return receive_body

    @staticmethod
    async def refuse(send, status: int, message: str, request_id: str, fields: list | None = None,
                     close: bool = False) -> None:
        """Answer before the app sees the request; `close`: the unread rest of the body ends the connection."""
        body = error_body(status, message, request_id, fields)
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
        await send({"type": "http.response.start", "status": status,
                    "headers": headers + ([(b"connection", b"close")] if close else [])})
        await send({"type": "http.response.body", "body": body})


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


def json_media_type(content_type: str | None) -> bool:
    """What FastAPI parses as JSON: no Content-Type, application/json or application/*+json."""
    if not content_type:
        return True
    message = Message()
    message["content-type"] = content_type
    subtype = message.get_content_subtype()
    return message.get_content_maintype() == "application" and (subtype == "json" or subtype.endswith("+json"))


def field_name(loc) -> str:
    """("body", "targets", 0, "position") -> "targets[0].position"."""
    name = ""
    for part in loc[1:] if loc and loc[0] == "body" else loc:
        name += f"[{part}]" if isinstance(part, int) else (f".{part}" if name else str(part))
    return name or "body"


def validation_fields(errors) -> list[dict]:
    return [{"field": field_name(e["loc"]), "rule": e["msg"].removeprefix("Value error, "), "type": e["type"]}
            for e in errors]


def install_error_handlers(app: FastAPI) -> None:
    def request_id(request: Request) -> str:
        return request.state.request_id

    @app.exception_handler(RequestValidationError)
    async def invalid_request(request: Request, error: RequestValidationError):
        fields, status = validation_fields(error.errors()), 422
        if any(f["type"] == "json_invalid" for f in fields):
            status, fields = 400, [{"field": "body", "rule": "the body must be valid JSON (" + f["rule"] + ")",
                                    "type": "json_invalid"} for f in fields if f["type"] == "json_invalid"]
        elif not json_media_type(request.headers.get("content-type")):  # FastAPI then does not parse the body
            status, fields = 415, [{"field": "body", "rule": "send the request as JSON (Content-Type: "
                                    "application/json)", "type": "unsupported_media_type"}]
        message = "; ".join(f"{f['field']}: {f['rule']}" for f in fields)
        return Response(error_body(status, message, request_id(request), fields), status,
                        media_type="application/json")

    @app.exception_handler(HTTPException)
    async def http_error(request: Request, error: HTTPException):
        return Response(error_body(error.status_code, str(error.detail), request_id(request)), error.status_code,
                        media_type="application/json", headers=error.headers)

    @app.exception_handler(Exception)
    async def internal_error(request: Request, error: Exception):
        # Runs outside RequestGuard (Starlette's outermost middleware), so the id header is set here.
        rid = request.scope.get("state", {}).get("request_id", "none")
        log.error("request %s failed: %r", rid, error, exc_info=error)
        return Response(error_body(500, f"internal error (request id {rid})", rid), 500,
                        media_type="application/json", headers={REQUEST_ID_HEADER: rid})


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    registry = CollectorRegistry()
    metrics = Metrics(registry)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        try:
            engine = Engine(settings.bundle, threads=settings.threads, separation=settings.separation)
        except BundleError as error:
            log.error("refusing to start: %s", error)
            raise
        app.state.admission = Admission(engine, settings, registry).start()
        app.state.engine = engine
        app.state.limits = engine.limits(settings.max_persons, settings.max_steps)
        log.info("serving %s (%d fps, up to %d persons, batches of up to %d requests a lane)", settings.bundle,
                 engine.fps, settings.max_persons, settings.max_batch)
        yield
        app.state.engine = None
        app.state.admission.stop()

    app = FastAPIOffline(title="FreeMotion", version="0.1.0", lifespan=lifespan,
                         description="Number-free text-to-motion: text, a person count and joint targets in; "
                                     "motion of every person out as JSON joints, GLB or BVH.")
    app.state.engine, app.state.admission, app.state.settings, app.state.registry = None, None, settings, registry
    app.state.key_in_flight = {}  # per API key digest, its motions in flight
    app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["GET", "POST"],
                       allow_headers=["Authorization", "X-API-Key", "Content-Type", "Accept", REQUEST_ID_HEADER],
                       expose_headers=[REQUEST_ID_HEADER, "Retry-After", "Content-Disposition"])
    app.add_middleware(TrustedHostMiddleware, allowed_hosts=settings.allowed_hosts, www_redirect=False)
    app.add_middleware(RequestGuard, max_body_bytes=settings.max_body_bytes, metrics=metrics)
    install_error_handlers(app)

    app.include_router(router)
    app.openapi = lambda: openapi_with_limits(app, settings)
    return app
