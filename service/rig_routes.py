"""POST /v1/rigs: a user's humanoid rig uploaded (service/formats/user_rig.py), held in the rig store
(service/rig_store.py) for motions that name its id (rig_id); GET /v1/rigs/{id}: what is held of it."""

from __future__ import annotations

import base64
import binascii
import re

from fastapi import APIRouter, Depends, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException

from service.dependencies import api_key
from service.formats.user_rig import RigError, UserRig, build_rig
from service.openapi import error_responses
from service.schemas import RIG_ID_PATTERN, MotionRequest, RigOut, RigUpload
from service.state import state_of

router = APIRouter()


def rig_store(request: Request):
    store = state_of(request).rigs
    if store is None:
        raise HTTPException(503, "the server is starting: its rig store is not open yet")
    return store


def invalid(field: str, message: str, kind: str = "rig") -> RequestValidationError:
    return RequestValidationError([{"type": kind, "loc": ("body", *field.split(".")), "msg": message, "input": None}])


@router.post(
    "/v1/rigs",
    status_code=201,
    response_model=RigOut,
    responses={
        201: {
            "description": "the rig, held: its id, joints and how they map to ours (also at the Location header's URL)"
        },
        **error_responses(400, 401, 403, 408, 413, 415, 422, 500, 503),
    },
)
async def upload_rig(body: RigUpload, request: Request, _: str | None = Depends(api_key)):
    """Upload a humanoid rig: a GLB with a skin, or a BVH hierarchy. Its joints map to ours by their names
    (Mixamo, Unreal UE4/UE5, VRM, SMPL) or by joint_map; one that lacks a leg or arm chain, the pelvis or
    the head is a 422 naming what is missing."""
    limit = state_of(request).settings.max_rig_bytes
    if len(body.data) > 4 * (limit + 2) // 3:  # base64 of more than max_rig_bytes
        raise HTTPException(413, f"data: the rig file is larger than {limit} bytes (this server's max_rig_bytes)")
    try:
        data = base64.b64decode(body.data, validate=True)
    except (binascii.Error, ValueError):
        raise invalid("data", "data must be base64 (RFC 4648, padded)", "base64") from None
    if len(data) > limit:
        raise HTTPException(413, f"data: the rig file is larger than {limit} bytes (this server's max_rig_bytes)")
    try:
        rig = await run_in_threadpool(build_rig, body.format, data, body.joint_map)
    except RigError as error:
        raise invalid(error.field, str(error)) from None
    await rig_store(request).put(rig)
    return JSONResponse(rig.description(), 201, headers={"Location": f"/v1/rigs/{rig.id}"})


@router.get("/v1/rigs/{rig_id}", response_model=RigOut, responses=error_responses(401, 403, 404, 500, 503))
async def get_rig(rig_id: str, request: Request, _: str | None = Depends(api_key)):
    rig = await held_rig(request, rig_id)
    if rig is None:
        raise HTTPException(
            404,
            f"no rig {rig_id!r}: it was never uploaded, or it expired (rig_ttl) or was "
            "dropped (max_rigs); upload it again",
        )
    return rig.description()


async def held_rig(request: Request, rig_id: str) -> UserRig | None:
    return await rig_store(request).get(rig_id) if re.fullmatch(RIG_ID_PATTERN, rig_id) else None


async def requested_rig(request: Request, body: MotionRequest) -> UserRig | None:
    """The uploaded rig a motion request names (422 where none is held under its rig_id), None where it
    names none."""
    if body.rig_id is None:
        return None
    rig = await held_rig(request, body.rig_id)
    if rig is None:
        raise invalid(
            "rig_id",
            f"rig_id {body.rig_id!r} names no rig held by this server: it was never "
            "uploaded, or it expired (rig_ttl) or was dropped (max_rigs); upload it again "
            "(POST /v1/rigs: the same file gets the same id)",
            "unknown_rig",
        )
    return rig
