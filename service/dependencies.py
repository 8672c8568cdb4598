"""What the routes share, between HTTP and admission: the loaded engine, API keys and their slots, and
the submission of a validated request to admission with its refusals mapped to HTTP errors. What they
need is the app's ServiceState (service/state.py), set by service/app.py's create_app and its lifespan.

API keys: with settings.api_keys set, /v1/* (and /metrics where metrics_need_key) want a key as
`Authorization: Bearer KEY` or `X-API-Key: KEY`: none is 401, a wrong one 403. The key's sha256 is
compared with every configured digest in constant time. Each key may have key_max_concurrent motions in
flight (a request waiting for its motion, a stream, or an unfinished job), counted across the replicas
where they share a Redis job store; past that 429.
"""

from __future__ import annotations

import hashlib
import hmac

from fastapi import Request, Security
from fastapi.exceptions import RequestValidationError
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException

from service.admission import TooCostly
from service.batcher import Busy, Ticket
from service.busy import busy_error, busy_headers
from service.engine import Engine
from service.formats.encoding import MEDIA_TYPES
from service.key_slots import KeyAtLimit, Release
from service.schemas import MotionRequest, resolve
from service.state import state_of


def loaded_engine(request: Request) -> Engine:
    engine = state_of(request).engine
    if engine is None:
        raise HTTPException(503, "the model bundle is not loaded yet")
    return engine


bearer = HTTPBearer(auto_error=False, description="an API key, where the server has api_keys set")
api_key_header = APIKeyHeader(
    name="X-API-Key", auto_error=False, description="an API key, where the server has api_keys set"
)


def api_key(
    request: Request,
    credentials: HTTPAuthorizationCredentials | None = Security(bearer),
    header_key: str | None = Security(api_key_header),
) -> str | None:
    """The digest of the request's valid key; None where the server wants none."""
    digests = state_of(request).settings.api_keys
    if not digests:
        return None
    key = header_key or (credentials.credentials if credentials else None)
    if not key:
        raise HTTPException(
            401,
            "an API key is needed: send it as 'Authorization: Bearer KEY' or 'X-API-Key: KEY'",
            headers={"WWW-Authenticate": "Bearer"},
        )
    digest = hashlib.sha256(key.encode()).hexdigest()
    # Every digest is compared, each in constant time, so the time tells nothing of which or how much matched.
    matched = [hmac.compare_digest(digest, known) for known in digests]
    if not any(matched):
        raise HTTPException(403, "the API key is not valid for this server")
    return digest


def metrics_key(
    request: Request,
    credentials: HTTPAuthorizationCredentials | None = Security(bearer),
    header_key: str | None = Security(api_key_header),
) -> None:
    if state_of(request).settings.metrics_need_key:
        api_key(request, credentials, header_key)


async def take_key_slot(request: Request, digest: str | None) -> Release:
    """One of the key's key_max_concurrent motion slots (429 when it has none left; service/key_slots.py);
    returns the function that gives it back, to be called once, on the event loop."""
    slots = state_of(request).key_slots
    if digest is None or slots.limit == 0:
        return lambda: None
    try:
        return await slots.take(digest)
    except KeyAtLimit as full:
        raise HTTPException(429, str(full), headers=busy_headers(1)) from None


def checked(request: Request, body: MotionRequest) -> str:
    """The request within this server's limits (422 otherwise); returns the format to answer in: the
    body's, or GLB where the body names none and Accept asks for it."""
    errors = state_of(request).limits.check(body)
    if errors:
        raise RequestValidationError(errors)
    if "format" not in body.model_fields_set and MEDIA_TYPES["glb"] in request.headers.get("accept", ""):
        return "glb"
    return body.format


async def submitted(request: Request, body: MotionRequest) -> Ticket:
    """The body's ticket in the lane admission picks, or its refusal at once: 422 too large for this
    server, 503 busy, 429 queue full."""
    try:
        generation = resolve(body, state_of(request).engine)  # once, every default filled in
        return await run_in_threadpool(state_of(request).admission.submit, generation)  # embeds the texts
    except TooCostly as refused:
        raise RequestValidationError(
            [{"type": "too_costly", "loc": ("body",), "msg": str(refused), "input": None}]
        ) from None
    except Busy as busy:
        raise busy_error(busy) from None
