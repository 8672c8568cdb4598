"""The HTTP routes (an APIRouter); what they need lives in app.state, set by service/app.py's create_app
and its lifespan: the engine (None until the bundle is loaded), the request limits, the settings and
the app's own metrics registry."""
from __future__ import annotations

import asyncio
import logging

from fastapi import APIRouter, Depends, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException

from service.engine import MEDIA_TYPES, Engine, Motion, encode
from service.scheduler import QueueFull
from service.schemas import (
    DEFAULT_DURATION, FORMATS, MAX_GUIDANCE, MAX_TARGETS, MAX_TEXT_CHARS, MIN_DURATION, MotionRequest, MotionResponse,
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


@router.post("/v1/motions", response_model=MotionResponse, responses={
    200: {"content": {MEDIA_TYPES["glb"]: {}, MEDIA_TYPES["bvh"]: {}, MEDIA_TYPES["zip"]: {}},
          "description": "JSON (the schema below), a GLB file, a BVH file or a zip of one BVH per person"},
    413: {"description": "body over max_body_bytes"}, 422: {"description": "names the field and rule"}})
async def create_motion(body: MotionRequest, request: Request, engine: Engine = Depends(loaded_engine)):
    errors = request.app.state.limits.check(body)
    if errors:
        raise RequestValidationError(errors)
    fmt = body.format
    if "format" not in body.model_fields_set and MEDIA_TYPES["glb"] in request.headers.get("accept", ""):
        fmt = "glb"
    try:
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
    """The scheduler's motion for the body: 429 at once when its queue is full, 504 past the deadline;
    a client that disconnects has its ticket cancelled (the scheduler drops it at its next tick)."""
    scheduler, timeout = request.app.state.scheduler, request.app.state.settings.request_timeout
    try:
        ticket = scheduler.submit(body)
    except QueueFull as full:
        raise HTTPException(429, str(full), headers={"Retry-After": str(full.retry_after)}) from None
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
    return waiter.result()


@router.get("/v1/capabilities")
def capabilities(request: Request, engine: Engine = Depends(loaded_engine)):
    limits, manifest = request.app.state.limits, engine.manifest
    return {
        "model": {"name": "freemotion", "bundle_sha256": manifest["content_sha256"],
                  "interaction_spatial_control": engine.hinted, "eval": manifest.get("eval")},
        "fps": engine.fps,
        "limits": {"max_persons": limits.max_persons, "min_duration": MIN_DURATION,
                   "max_duration": limits.max_duration, "max_targets": MAX_TARGETS,
                   "max_text_chars": MAX_TEXT_CHARS, "max_steps": limits.max_steps, "max_guidance": MAX_GUIDANCE,
                   "max_body_bytes": request.app.state.settings.max_body_bytes},
        "joint_names": manifest["skeleton"]["joint_names"],
        "parents": manifest["skeleton"]["parents"],
        "defaults": {"persons": 1, "duration": DEFAULT_DURATION, "steps": engine.default_steps,
                     "guidance": engine.default_guidance, "solver": engine.solver, "mode": "recursive",
                     "format": "json", "separation": engine.separation},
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


@router.get("/metrics")
def prometheus_metrics(request: Request):
    return Response(generate_latest(request.app.state.registry), media_type=CONTENT_TYPE_LATEST)
