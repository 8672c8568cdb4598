"""The HTTP routes (an APIRouter); what they need lives in app.state, set by service/app.py's create_app
and its lifespan: the engine (None until the bundle is loaded), admission, the request limits, the
settings and the app's own metrics registry.

API keys: with settings.api_keys set, /v1/* (and /metrics where metrics_need_key) want a key as
`Authorization: Bearer KEY` or `X-API-Key: KEY`: none is 401, a wrong one 403. The key's sha256 is
compared with every configured digest in constant time. Each key may have key_max_concurrent motions in
flight; past that 429.
"""
from __future__ import annotations

import asyncio
import hashlib
import hmac
import logging
from contextlib import contextmanager
from pathlib import PurePosixPath, PureWindowsPath

from fastapi import APIRouter, Depends, Request, Security
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException

from model.inference import Motion
from service.admission import TooCostly
from service.batcher import Busy
from service.engine import Engine
from service.formats.encoding import MEDIA_TYPES, encode
from service.openapi import ERROR_RESPONSES, METRICS_RESPONSE, MOTION_RESPONSES
from service.schemas import (
    DEFAULT_DURATION,
    FORMATS,
    MAX_GUIDANCE,
    MAX_TARGETS,
    MAX_TEXT_CHARS,
    MIN_DURATION,
    SCENE_HALF_WIDTH,
    SCENE_HEIGHT,
    MotionRequest,
    MotionResponse,
)

log = logging.getLogger("freemotion.service")
router = APIRouter()
DISCONNECT_POLL = 0.02  # seconds between checks for a client that went away while its motion is made


class ClientGone(Exception):
    pass


def loaded_engine(request: Request) -> Engine:
    engine = request.app.state.engine
    if engine is None:
        raise HTTPException(503, "the model bundle is not loaded yet")
    return engine


bearer = HTTPBearer(auto_error=False, description="an API key, where the server has api_keys set")
api_key_header = APIKeyHeader(name="X-API-Key", auto_error=False,
                              description="an API key, where the server has api_keys set")


def api_key(request: Request, credentials: HTTPAuthorizationCredentials | None = Security(bearer),
            header_key: str | None = Security(api_key_header)) -> str | None:
    """The digest of the request's valid key; None where the server wants none."""
    digests = request.app.state.settings.api_keys
    if not digests:
        return None
    key = header_key or (credentials.credentials if credentials else None)
    if not key:
        raise HTTPException(401, "an API key is needed: send it as 'Authorization: Bearer KEY' or 'X-API-Key: KEY'",
                            headers={"WWW-Authenticate": "Bearer"})
    digest = hashlib.sha256(key.encode()).hexdigest()
    # Every digest is compared, each in constant time, so the time tells nothing of which or how much matched.
    matched = [hmac.compare_digest(digest, known) for known in digests]
    if not any(matched):
        raise HTTPException(403, "the API key is not valid for this server")
    return digest


def metrics_key(request: Request, credentials: HTTPAuthorizationCredentials | None = Security(bearer),
                header_key: str | None = Security(api_key_header)) -> None:
    if request.app.state.settings.metrics_need_key:
        api_key(request, credentials, header_key)


@contextmanager
def key_slot(request: Request, digest: str | None):
    """Holds one of the key's key_max_concurrent motion slots while the motion is made."""
    limit, in_flight = request.app.state.settings.key_max_concurrent, request.app.state.key_in_flight
    if digest is None or limit == 0:
        yield
        return
    if in_flight.get(digest, 0) >= limit:
        raise HTTPException(429, f"this API key already has {limit} motions in flight (this server's "
                                 "key_max_concurrent); retry when one is done", headers={"Retry-After": "1"})
    in_flight[digest] = in_flight.get(digest, 0) + 1
    try:
        yield
    finally:
        in_flight[digest] -= 1
        if not in_flight[digest]:
            del in_flight[digest]


@router.post("/v1/motions", response_model=MotionResponse, responses=MOTION_RESPONSES)
async def create_motion(body: MotionRequest, request: Request, engine: Engine = Depends(loaded_engine),
                        digest: str | None = Depends(api_key)):
    errors = request.app.state.limits.check(body)
    if errors:
        raise RequestValidationError(errors)
    fmt = body.format
    if "format" not in body.model_fields_set and MEDIA_TYPES["glb"] in request.headers.get("accept", ""):
        fmt = "glb"
    try:
        with key_slot(request, digest):
            motion = await scheduled_motion(request, body)
    except ClientGone:
        log.info("client went away: request dropped")
        return Response(status_code=499)  # nobody reads it; the status is for the access log
    data, media_type, filename = await run_in_threadpool(encode, motion, fmt, engine.manifest)
    log.info("motion %s: %d persons, %d frames, %s, %.0f ms", motion.id, len(motion.joints), motion.frames,
             fmt, motion.timing["total_ms"])
    headers = {} if fmt == "json" else {"Content-Disposition": f'attachment; filename="{filename}"'}
    return Response(data, media_type=media_type, headers=headers)


async def scheduled_motion(request: Request, body: MotionRequest) -> Motion:
    """The motion for the body, from the lane admission picks: refused at once (422 too large for this
    server, 503 busy, 429 queue full), 503 after queue_timeout without a slot, 504 past the deadline; a
    client that disconnects has its ticket cancelled (the batcher drops it at its next tick)."""
    timeout = request.app.state.settings.request_timeout
    try:
        ticket = await run_in_threadpool(request.app.state.admission.submit, body)  # embeds the texts
    except TooCostly as refused:
        raise RequestValidationError([{"type": "too_costly", "loc": ("body",), "msg": str(refused),
                                       "input": None}]) from None
    except Busy as busy:
        raise busy_error(busy) from None
    waiter = asyncio.wrap_future(ticket.future)
    deadline = asyncio.get_running_loop().time() + timeout
    try:
        while not waiter.done():
            await asyncio.wait({waiter}, timeout=DISCONNECT_POLL)
            if waiter.done():
                break
            if await request.is_disconnected():
                raise ClientGone
            if asyncio.get_running_loop().time() > deadline:
                raise HTTPException(504, f"the motion took longer than this server's request_timeout ({timeout:g} s)")
    finally:
        if not waiter.done():
            ticket.cancel()
    try:
        return waiter.result()
    except Busy as busy:  # waited past queue_timeout
        raise busy_error(busy) from None


def busy_error(busy: Busy) -> HTTPException:
    return HTTPException(busy.status, str(busy), headers={"Retry-After": str(busy.retry_after)})


def without_paths(value):
    """The manifest's evaluation record without the absolute paths of the machine that trained it."""
    if isinstance(value, dict):
        return {key: without_paths(item) for key, item in value.items() if not absolute_path(item)}
    if isinstance(value, list):
        return [without_paths(item) for item in value if not absolute_path(item)]
    return value


def absolute_path(value) -> bool:
    return isinstance(value, str) and (PurePosixPath(value).is_absolute() or PureWindowsPath(value).is_absolute())


@router.get("/v1/capabilities", responses=ERROR_RESPONSES)
def capabilities(request: Request, engine: Engine = Depends(loaded_engine), _: str | None = Depends(api_key)):
    limits, manifest = request.app.state.limits, engine.manifest
    return {
        "model": {"name": "freemotion", "bundle_sha256": manifest["content_sha256"],
                  "interaction_spatial_control": engine.pipeline.hinted, "eval": without_paths(manifest.get("eval"))},
        "fps": engine.fps,
        "limits": {"max_persons": limits.max_persons, "min_duration": MIN_DURATION,
                   "max_duration": limits.max_duration, "max_targets": MAX_TARGETS,
                   "max_text_chars": MAX_TEXT_CHARS, "max_steps": limits.max_steps, "max_guidance": MAX_GUIDANCE,
                   "max_body_bytes": request.app.state.settings.max_body_bytes,
                   "scene": {"max_abs_x": SCENE_HALF_WIDTH, "max_abs_z": SCENE_HALF_WIDTH, "min_y": 0.0,
                             "max_y": SCENE_HEIGHT},
                   "request_timeout": request.app.state.settings.request_timeout},
        "joint_names": manifest["skeleton"]["joint_names"],
        "parents": manifest["skeleton"]["parents"],
        "defaults": {"persons": 1, "duration": DEFAULT_DURATION, "steps": engine.default_steps,
                     "guidance": engine.default_guidance, "solver": engine.solver, "mode": "recursive",
                     "format": "json", "separation": engine.pipeline.separation,
                     "text_grounding": engine.text_bank is not None},
        "formats": list(FORMATS),
        "coordinates": "metres, Y up, right-handed; person 0 starts at the origin facing +Z (their left is +X)",
    }


@router.get("/healthz")
def healthz():
    return {"status": "ok"}


@router.get("/readyz")
def readyz(request: Request):
    if request.app.state.engine is None:
        return JSONResponse({"status": "loading"}, 503)
    return {"status": "ready"}


@router.get("/metrics", response_class=Response, responses=METRICS_RESPONSE)
def prometheus_metrics(request: Request, _: None = Depends(metrics_key)):
    return Response(generate_latest(request.app.state.registry), media_type=CONTENT_TYPE_LATEST)
