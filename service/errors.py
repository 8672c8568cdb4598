"""The error responses: every failure answers {"error": {"code", "message", "request_id", "fields"?}},
the message naming the field and the rule; `install_error_handlers` maps validation errors (422, 400 for
a body that is not JSON, 415 for one not sent as JSON), HTTP errors, a busy server that a route did not
answer itself (a job store that does not answer: 503 with Retry-After) and internal failures (500, with
the request id the log line of the traceback carries)."""

from __future__ import annotations

import json
import logging
from email.message import Message

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import Response
from starlette.exceptions import HTTPException

from service.batcher import Busy
from service.busy import busy_error
from service.state import state_of

log = logging.getLogger("freemotion.service")
REQUEST_ID_HEADER = "X-Request-ID"


# An error answer stays small whatever the request held: a body of many bad fields, or of long values that
# messages quote, would otherwise come back many times its size.
MAX_FIELDS = 50  # fields listed; the message says how many more there were
MAX_TEXT = 500  # characters of a field's name or rule; a longer one is cut, and says so
MAX_MESSAGE = 2000  # characters of the message


def shortened(text: str, limit: int = MAX_TEXT) -> str:
    return text if len(text) <= limit else text[:limit] + f"... ({len(text) - limit} more characters)"


def error_body(status: int, message: str, request_id: str, fields: list | None = None) -> bytes:
    """The JSON error, its message and fields cut to MAX_MESSAGE, MAX_FIELDS and MAX_TEXT: under 64 KiB."""
    if fields is not None and len(fields) > MAX_FIELDS:
        message = f"{len(fields)} fields break the contract; the first {MAX_FIELDS}: " + "; ".join(
            f"{f['field']}: {f['rule']}" for f in fields[:MAX_FIELDS]
        )
        fields = fields[:MAX_FIELDS]
    body = {"error": {"code": status, "message": shortened(message, MAX_MESSAGE), "request_id": request_id}}
    if fields is not None:
        body["error"]["fields"] = [{**f, "field": shortened(f["field"]), "rule": shortened(f["rule"])} for f in fields]
    return json.dumps(body).encode()


def json_media_type(content_type: str | None) -> bool:
    """What FastAPI parses as JSON: application/json or application/*+json (a body without a Content-Type
    it leaves unparsed)."""
    if not content_type:
        return False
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
    return [
        {"field": field_name(e["loc"]), "rule": e["msg"].removeprefix("Value error, "), "type": e["type"]}
        for e in errors
    ]


def fields_message(fields: list[dict]) -> str:
    """The message of an answer that names fields: each field and the rule it breaks."""
    return "; ".join(f"{f['field']}: {f['rule']}" for f in fields)


def install_error_handlers(app: FastAPI) -> None:
    def request_id(request: Request) -> str:
        return request.state.request_id

    @app.exception_handler(RequestValidationError)
    async def invalid_request(request: Request, error: RequestValidationError):
        fields, status = validation_fields(error.errors()), 422
        if any(f["type"] == "json_invalid" for f in fields):
            status, fields = (
                400,
                [
                    {"field": "body", "rule": "the body must be valid JSON (" + f["rule"] + ")", "type": "json_invalid"}
                    for f in fields
                    if f["type"] == "json_invalid"
                ],
            )
        elif not json_media_type(request.headers.get("content-type")):  # FastAPI then does not parse the body
            status, fields = (
                415,
                [
                    {
                        "field": "body",
                        "rule": "send the request as JSON (Content-Type: application/json)",
                        "type": "unsupported_media_type",
                    }
                ],
            )
        return Response(
            error_body(status, fields_message(fields), request_id(request), fields),
            status,
            media_type="application/json",
        )

    @app.exception_handler(HTTPException)
    async def http_error(request: Request, error: HTTPException):
        return Response(
            error_body(error.status_code, str(error.detail), request_id(request)),
            error.status_code,
            media_type="application/json",
            headers=error.headers,
        )

    @app.exception_handler(Busy)
    async def busy(request: Request, error: Busy):
        return await http_error(request, busy_error(error))

    @app.exception_handler(Exception)
    async def internal_error(request: Request, error: Exception):
        # Runs outside RequestGuard (Starlette's outermost middleware), so the id header is set here.
        rid = request.scope.get("state", {}).get("request_id", "none")
        log.error("request %s failed: %r", rid, error, exc_info=error)
        sends_id = state_of(request).send_request_id  # not where a proxy sends it
        return Response(
            error_body(500, f"internal error (request id {rid})", rid),
            500,
            media_type="application/json",
            headers={REQUEST_ID_HEADER: rid} if sends_id else {},
        )
