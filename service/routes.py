"""The HTTP routes of motions, capabilities, health and metrics (an APIRouter); the jobs API and the
progress stream are service/job_routes.py, what both share service/dependencies.py. What they need lives
in app.state, set by service/app.py's create_app and its lifespan: the engine (None until the bundle is
loaded), admission, the request limits, the job store, the settings and the app's own metrics registry.
"""

from __future__ import annotations

import asyncio
import logging
from pathlib import PurePosixPath, PureWindowsPath

from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException

from model.inference import Motion
from model.timeline import OVERLAP_SECONDS
from service.batcher import Busy, Ticket
from service.busy import busy_error
from service.dependencies import api_key, checked, loaded_engine, metrics_key, submitted, take_key_slot
from service.engine import Engine
from service.formats.encoding import download_headers, encode
from service.formats.rigs import RIGS
from service.formats.user_rig import CONVENTIONS
from service.job_routes import EVENT_STREAM, motion_stream
from service.openapi import ERROR_RESPONSES, METRICS_RESPONSE, MOTION_RESPONSES
from service.rig_routes import requested_rig
from service.schemas import (
    DEFAULT_DURATION,
    FORMATS,
    MAX_GUIDANCE,
    MAX_SEGMENT,
    MAX_SEGMENTS,
    MAX_TARGETS,
    MAX_TEXT_CHARS,
    MIN_DURATION,
    MIN_SEGMENT,
    SCENE_HALF_WIDTH,
    SCENE_HEIGHT,
    MotionRequest,
    MotionResponse,
)
from service.state import state_of

log = logging.getLogger("freemotion.service")
router = APIRouter()
DISCONNECT_POLL = 0.02  # seconds between checks for a client that went away while its motion is made


class ClientGone(Exception):
    pass


@router.post("/v1/motions", response_model=MotionResponse, responses=MOTION_RESPONSES)
async def create_motion(
    body: MotionRequest,
    request: Request,
    engine: Engine = Depends(loaded_engine),
    digest: str | None = Depends(api_key),
):
    """The motion, as the body's format; with `Accept: text/event-stream`, server-sent events of its
    progress and then the motion (service/job_routes.py)."""
    fmt = checked(request, body)
    if EVENT_STREAM in request.headers.get("accept", ""):
        return await motion_stream(request, body, fmt, digest)
    rig = await requested_rig(request, body)
    release = await take_key_slot(request, digest)
    try:
        motion = await awaited_motion(request, await submitted(request, body))
    except ClientGone:
        log.info("client went away: request dropped")
        return Response(status_code=499)  # nobody reads it; the status is for the access log
    finally:
        release()
    data, media_type, filename = await run_in_threadpool(encode, motion, fmt, engine.manifest, body.rig, rig)
    log.info(
        "motion %s: %d persons, %d frames, %s, %.0f ms",
        motion.id,
        len(motion.joints),
        motion.frames,
        fmt,
        motion.timing["total_ms"],
    )
    return Response(data, media_type=media_type, headers=download_headers(fmt, filename))


async def awaited_motion(request: Request, ticket: Ticket) -> Motion:
    """The ticket's motion: 503 after queue_timeout without a slot, 504 past the deadline; a client that
    disconnects has its ticket cancelled (the batcher drops it at its next tick)."""
    timeout = state_of(request).settings.request_timeout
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
    limits, manifest = state_of(request).limits, engine.manifest
    return {
        "model": {
            "name": "freemotion",
            "bundle_sha256": manifest.content_sha256,
            "interaction_spatial_control": engine.pipeline.hinted,
            "eval": without_paths(manifest.eval),
        },
        "fps": engine.fps,
        "limits": {
            "max_persons": limits.max_persons,
            "min_duration": MIN_DURATION,
            "max_duration": limits.max_duration,
            "max_targets": MAX_TARGETS,
            # a timeline's segments; a motion longer than one window is made in windows that overlap
            "min_segment_duration": MIN_SEGMENT,
            "max_segment_duration": MAX_SEGMENT,
            "max_segments": MAX_SEGMENTS,
            "window_seconds": engine.max_frames / engine.fps,
            "window_overlap_seconds": OVERLAP_SECONDS,
            "max_text_chars": MAX_TEXT_CHARS,
            "max_steps": limits.max_steps,
            "max_guidance": MAX_GUIDANCE,
            "max_body_bytes": state_of(request).settings.max_body_bytes,
            "max_rig_bytes": state_of(request).settings.max_rig_bytes,
            "scene": {
                "max_abs_x": SCENE_HALF_WIDTH,
                "max_abs_z": SCENE_HALF_WIDTH,
                "min_y": 0.0,
                "max_y": SCENE_HEIGHT,
            },
            "request_timeout": state_of(request).settings.request_timeout,
        },
        "joint_names": list(manifest.skeleton.joint_names),
        "parents": list(manifest.skeleton.parents),
        "defaults": {
            "persons": 1,
            "duration": DEFAULT_DURATION,
            "steps": engine.default_steps,
            "guidance": engine.default_guidance,
            "solver": engine.pipeline.solver.name,
            "mode": "recursive",
            # timesteps (of num_train_steps) that run classifier-free guidance; null: every step
            "guidance_interval": engine.pipeline.guidance_interval,
            # the interaction module extrapolated from the person alone (1: off), at these timesteps (null: all)
            "partner_guidance": engine.partner_guidance,
            "partner_intervals": engine.partner_intervals,
            "format": "json",
            "separation": engine.pipeline.separation,
            "text_grounding": engine.text_bank is not None,
            # "auto" plans contacts where the bundle's text bank carries them (model/contacts.py)
            "contacts": "auto" if engine.text_bank is not None and engine.text_bank.contacts else "none",
            # and turns where it carries them (model/turns.py)
            "turns": "auto" if engine.text_bank is not None and engine.text_bank.turns else "none",
            # and pelvis heights where it carries them (model/heights.py)
            "heights": "auto" if engine.text_bank is not None and engine.text_bank.heights else "none",
        },
        "formats": list(FORMATS),
        "rigs": {name: list(names) for name, names in RIGS.items()},
        # an uploaded rig's joints map by themselves where it names them as one of these (POST /v1/rigs)
        "rig_conventions": list(CONVENTIONS),
        "coordinates": "metres, Y up, right-handed; person 0 starts at the origin facing +Z (their left is +X)",
    }


@router.get("/healthz")
def healthz():
    return {"status": "ok"}


@router.get("/readyz")
def readyz(request: Request):
    if state_of(request).engine is None:
        return JSONResponse({"status": "loading"}, 503)
    return {"status": "ready"}


@router.get("/metrics", response_class=Response, responses=METRICS_RESPONSE)
def prometheus_metrics(request: Request, _: None = Depends(metrics_key)):
    return Response(generate_latest(state_of(request).registry), media_type=CONTENT_TYPE_LATEST)
