"""Long requests: the progress stream and the jobs API, over the job store (service/jobs.py's JobStore: in
this process's memory, or shared by replicas in Redis).

    POST   /v1/motions (Accept: text/event-stream)  server-sent events, then the motion
    POST   /v1/jobs                 202 with the job's id and URL: the motion is made in the background
    GET    /v1/jobs/{id}            its status and progress; when done, the motion (JSON) or its URL
    GET    /v1/jobs/{id}/result     the motion in the job's format (JSON, GLB, BVH or a zip of BVH)
    GET    /v1/jobs/{id}/chunks/{i} frames of a motion made in windows, each as soon as it is final
    DELETE /v1/jobs/{id}            cancel it and forget it

The stream's events (sse-starlette; `event:` names the kind, `data:` is JSON): `accepted` {id, status_url}
first; `queued` {position} while the request waits for a slot (1: next); `person` {persons, persons_total}
when a person's sampling starts (all persons at once in parallel mode); `step` {persons, step, steps,
fraction} as the sampler goes; for a motion made in several windows (a long clip, a timeline of
segments), `chunk` {index, last, first_frame, frames, persons: [{joints}]} as soon as frames are final
(after each window, all but its last second or so), so a client can play them while the rest is made;
then `result`, the motion's JSON body for format json, or {id, url, media_type, filename} to fetch a
GLB or BVH from; or `error` {error: {code, message, request_id}}. A client that disconnects cancels the
work, as with a plain request. Refusals (422, 429, 503) come before the stream opens, as ordinary HTTP
errors.

A stream reads its own job, which runs in this process; the jobs API reads a job through the store, so with
the shared store any replica answers for it.
"""

from __future__ import annotations

import asyncio
import json

import anyio
from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response
from sse_starlette import EventSourceResponse, ServerSentEvent
from starlette.exceptions import HTTPException

from service.batcher import Busy
from service.busy import busy_error
from service.dependencies import api_key, checked, loaded_engine, submitted, take_key_slot
from service.engine import Engine
from service.formats.encoding import chunk_json, download_headers
from service.jobs import CANCELLED, DONE, FAILED, JobView, StoredJob
from service.openapi import JOB_CHUNK_RESPONSES, JOB_RESPONSES, JOB_RESULT_RESPONSES, MOTION_RESPONSES, error_responses
from service.rig_routes import requested_rig
from service.schemas import ChunkOut, JobStatus, MotionRequest
from service.state import state_of

router = APIRouter()
EVENT_STREAM = "text/event-stream"
PROGRESS_POLL = 0.05  # seconds between looks at a running job's progress
PING_SECONDS = 15  # a comment line this often keeps proxies from closing a quiet stream
SHUTDOWN_MARGIN = 1.0  # seconds of the drain kept for the farewell event and the close


async def submitted_job(request: Request, body: MotionRequest, fmt: str, digest: str | None) -> StoredJob:
    """The body as a stored job, refused before any work where the store or the key's slots are full."""
    store = state_of(request).jobs
    rig = await requested_rig(request, body)
    try:
        await store.make_room(digest)
        release = await take_key_slot(request, digest)
    except Busy as busy:
        raise busy_error(busy) from None
    try:
        ticket = await submitted(request, body)
    except BaseException:
        release()
        raise
    try:
        return await store.add(ticket, fmt, body.rig, digest, release, rig)
    except Busy as busy:  # filled by other requests while this one was planned (or the store went away)
        ticket.cancel()
        release()
        raise busy_error(busy) from None


async def motion_stream(request: Request, body: MotionRequest, fmt: str, digest: str | None) -> EventSourceResponse:
    job = await submitted_job(request, body, fmt, digest)
    # At shutdown (SIGTERM) sse-starlette sets the event and gives the stream the drain to end by itself.
    shutdown, drain = anyio.Event(), state_of(request).settings.drain_timeout
    return EventSourceResponse(
        progress_events(request, job, shutdown, max(0.0, drain - SHUTDOWN_MARGIN)),
        ping=PING_SECONDS,
        shutdown_event=shutdown,
        shutdown_grace_period=drain,
    )


async def progress_events(request: Request, job: StoredJob, shutdown: anyio.Event | None = None, drain: float = 0.0):
    """The stream's events. Once the server shuts down, the job has `drain` seconds to end with its
    result; past them the stream ends with a 503 `error` event that asks for a retry."""
    store, loop = state_of(request).jobs, asyncio.get_running_loop()
    stop_at = None
    try:
        yield event("accepted", {"id": job.id, "status_url": f"/v1/jobs/{job.id}"})
        last_queued = last_step = None
        announced = sent = 0  # persons whose start has been sent, chunks sent
        while not job.finished.is_set():
            if shutdown is not None and shutdown.is_set():
                stop_at = stop_at or loop.time() + drain
                if loop.time() >= stop_at:
                    yield event(
                        "error",
                        {
                            "error": {
                                "code": 503,
                                "request_id": request.state.request_id,
                                "retry_after": 1,
                                "message": "the server is shutting down before "
                                "this motion is done: send the request again",
                            }
                        },
                    )
                    return
            progress = job.progress()
            for chunk in chunk_events(job, sent):
                yield chunk
                sent += 1
            if "position" in progress and progress["position"] != last_queued:
                last_queued = progress["position"]
                yield event("queued", progress)
            if progress.get("persons"):  # [] once the last step is taken
                for started in person_events(job, max(progress["persons"]) + 1, announced):
                    yield started
                announced = max(announced, max(progress["persons"]) + 1)
                if progress["step"] != last_step:
                    last_step = progress["step"]
                    yield event("step", {key: progress[key] for key in ("persons", "step", "steps", "fraction")})
            try:
                await asyncio.wait_for(job.finished.wait(), PROGRESS_POLL)
            except TimeoutError:
                pass
        if job.status == DONE:
            for started in person_events(job, job.ticket.plan.persons, announced):  # a person too quick to see
                yield started
            for chunk in chunk_events(job, sent):  # the last window's, and any made between two looks
                yield chunk
            yield await result_event(job)
        else:
            failure = job.failure
            yield event(
                "error",
                {
                    "error": {
                        "code": failure.status if failure else 499,
                        "request_id": request.state.request_id,
                        "message": failure.message if failure else "the job was cancelled",
                    }
                },
            )
    finally:
        if not job.finished.is_set():  # the client went away (sse-starlette cancels this generator)
            with anyio.CancelScope(shield=True):  # the cancelled stream's scope would stop the store's writes
                await store.cancel(job)


def chunk_events(job: StoredJob, sent: int) -> list[ServerSentEvent]:
    """The `chunk` events of the chunks ready past the first `sent`."""
    return [
        event("chunk", chunk_json(chunk, index, job.ticket.plan.frames))
        for index, chunk in enumerate(job.chunks()[sent:], start=sent)
    ]


def person_events(job: StoredJob, started: int, announced: int) -> list[ServerSentEvent]:
    """The `person` events of persons up to `started` not yet sent: progress is looked at every
    PROGRESS_POLL, and a short person may start and end between two looks. Every person starts at once
    in parallel mode: one event for all."""
    total = job.ticket.plan.persons
    if started <= announced:
        return []
    if job.ticket.plan.mode == "parallel" and total > 1:
        return [event("person", {"persons": list(range(total)), "persons_total": total})]
    return [event("person", {"persons": [k], "persons_total": total}) for k in range(announced, started)]


def event(kind: str, data: dict) -> ServerSentEvent:
    return ServerSentEvent(json.dumps(data, separators=(",", ":")), event=kind)


async def result_event(job: StoredJob) -> ServerSentEvent:
    """The motion's JSON body for format json, else the link to fetch the file from."""
    data, media_type, filename = await job.result()
    if job.format == "json":
        return ServerSentEvent(data.decode(), event="result")
    return event(
        "result", {"id": job.id, "url": f"/v1/jobs/{job.id}/result", "media_type": media_type, "filename": filename}
    )


async def found(request: Request, job_id: str, digest: str | None) -> JobView:
    job = await state_of(request).jobs.get(job_id, digest)
    if job is None:
        raise gone(job_id)
    return job


def gone(job_id: str) -> HTTPException:
    return HTTPException(404, f"no job {job_id!r}: it never existed, was deleted, or its result expired")


async def status_response(
    request: Request, job: JobView, status_code: int = 200, headers: dict | None = None
) -> Response:
    """The job's status as JSON; done, in format json, with the motion's body as it is stored."""
    body = {
        "id": job.id,
        "status": job.status,
        "format": job.format,
        "progress": job.progress(),
        "url": f"/v1/jobs/{job.id}",
        "expires_in": state_of(request).jobs.expires_in(job),
        "chunks": job.chunk_count(),
    }
    if job.status == DONE:
        body["result_url"] = f"/v1/jobs/{job.id}/result"
    if job.status == FAILED:
        body["error"] = {"code": job.failure.status, "message": job.failure.message}
    content = json.dumps(body, separators=(",", ":")).encode()
    if job.status == DONE and job.format == "json" and (result := await job.result()) is not None:
        content = content[:-1] + b',"result":' + result[0] + b"}"
    return Response(content, status_code, headers, media_type="application/json")


@router.post(
    "/v1/jobs",
    status_code=202,
    response_model=JobStatus,
    responses={
        202: {"description": "accepted: poll the job's URL (also in the Location header)"},
        **{code: response for code, response in MOTION_RESPONSES.items() if code not in (200, 504)},
    },
)
async def create_job(
    body: MotionRequest, request: Request, _: Engine = Depends(loaded_engine), digest: str | None = Depends(api_key)
):
    job = await submitted_job(request, body, checked(request, body), digest)
    return await status_response(request, job, 202, headers={"Location": f"/v1/jobs/{job.id}"})


@router.get("/v1/jobs/{job_id}", response_model=JobStatus, responses=JOB_RESPONSES)
async def job_status(
    job_id: str, request: Request, _: Engine = Depends(loaded_engine), digest: str | None = Depends(api_key)
):
    return await status_response(request, await found(request, job_id, digest))


@router.get("/v1/jobs/{job_id}/result", response_class=Response, responses=JOB_RESULT_RESPONSES)
async def job_result(
    job_id: str, request: Request, _: Engine = Depends(loaded_engine), digest: str | None = Depends(api_key)
):
    job = await found(request, job_id, digest)
    if job.status == FAILED:
        raise HTTPException(job.failure.status, job.failure.message)
    if job.status != DONE:
        raise HTTPException(409, f"job {job.id} is {job.status}: its result is not ready", headers={"Retry-After": "1"})
    result = await job.result()
    if result is None:  # expired since the status was read
        raise gone(job_id)
    data, media_type, filename = result
    return Response(data, media_type=media_type, headers=download_headers(job.format, filename))


@router.get("/v1/jobs/{job_id}/chunks/{index}", response_model=ChunkOut, responses=JOB_CHUNK_RESPONSES)
async def job_chunk(
    job_id: str, index: int, request: Request, _: Engine = Depends(loaded_engine), digest: str | None = Depends(api_key)
):
    """Chunk `index` of a job made in several windows: its frames, as soon as they are final."""
    job = await found(request, job_id, digest)
    chunk = await job.chunk(index)
    if chunk is not None:
        return Response(chunk, media_type="application/json")
    if job.status == FAILED:
        raise HTTPException(job.failure.status, job.failure.message)
    if job.one_window():
        raise HTTPException(404, f"job {job.id} is made in one window: it has no chunks, its result is all of it")
    if index < 0 or job.status in (DONE, CANCELLED):
        raise HTTPException(
            404,
            f"job {job.id} has no chunk {index}"
            + (f": its chunks are 0..{job.chunk_count() - 1}" if job.status == DONE else ""),
        )
    raise HTTPException(409, f"chunk {index} of job {job.id} is not ready", headers={"Retry-After": "1"})


@router.delete(
    "/v1/jobs/{job_id}",
    status_code=204,
    response_class=Response,
    responses={
        204: {"description": "cancelled (or, if it had ended, forgotten)"},
        **error_responses(401, 403, 404, 500, 503),
    },
)
async def delete_job(
    job_id: str, request: Request, _: Engine = Depends(loaded_engine), digest: str | None = Depends(api_key)
):
    await state_of(request).jobs.cancel(await found(request, job_id, digest))
    return Response(status_code=204)
