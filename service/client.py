"""A typed Python client of the service, on httpx: `Client` (sync) and `AsyncClient` (asyncio), one
method a call, the request and response models those of the server (service/schemas.py).

    from service.client import Client

    with Client("http://127.0.0.1:8000") as client:
        scene = client.generate("two people shake hands", persons=2, seed=7)   # a MotionResponse
        client.save("two people shake hands", "scene.glb", persons=2, seed=7)  # format from the suffix
        for event in client.stream("a person jumps"):                          # progress, then the result
            print(event.kind, event.data)
        timeline = [{"text": "a person walks forward", "duration": 4},
                    {"text": "a person waves", "duration": 3}]
        clip = client.generate(segments=timeline, seed=7)                     # several actions in order
        rig = client.upload_rig("hero.glb")                                   # the user's own character
        client.save("a person waves", "wave.glb", rig_id=rig.id)              # the motion on it

A busy server's 429 (queue or key slots full) and 503 with Retry-After are retried after the seconds it
asks for, up to `retries` times; any other error raises ServiceError with the server's status, message,
request id and the fields it names. A request the server's schema refuses raises the same 422
ServiceError before it is sent (with no request id).
"""

from __future__ import annotations

import asyncio
import base64
import json
import time
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
from httpx_sse import aconnect_sse, connect_sse
from pydantic import ValidationError

from service.errors import fields_message, validation_fields
from service.schemas import ChunkOut, JobStatus, MotionRequest, MotionResponse, RigOut, RigUpload

SUFFIX_FORMATS = {".json": "json", ".glb": "glb", ".bvh": "bvh", ".zip": "bvh"}
RIG_SUFFIXES = {".glb": "glb", ".vrm": "glb", ".bvh": "bvh"}
RETRIED = (429, 503)
MAX_RETRY_WAIT = 30.0  # seconds: a longer Retry-After is waited this long, then tried again


class ServiceError(Exception):
    """An error answer of the server (after the retries, for a busy one)."""

    def __init__(self, status: int, message: str, request_id: str | None = None, fields: list | None = None):
        super().__init__(f"{status}: {message}")
        self.status, self.message, self.request_id, self.fields = status, message, request_id, fields or []


@dataclass(frozen=True)
class Event:
    """One server-sent event of a progress stream: accepted, queued, person, step, chunk, result or error.
    `data` is the event's JSON; for `result` in format json it is the MotionResponse, for `chunk` the
    ChunkOut (frames of a motion made in windows, ready before the rest)."""

    kind: str
    data: dict | MotionResponse


def motion_request(text: str | None = None, **options) -> dict:
    """The request body, checked against the server's schema before it is sent: a text, or no text and
    `segments` (a timeline). A body the server would refuse raises the ServiceError (422) it would
    answer, its fields named as the server names them."""
    given = {"text": text} if text is not None else {}
    try:
        request = MotionRequest(**given, **options)
    except ValidationError as invalid:
        raise invalid_request(invalid) from None
    body = request.model_dump(mode="json", exclude_unset=True)
    if request.rig_id is not None:  # not part of a motion's id, so not in its dump
        body["rig_id"] = request.rig_id
    return body


def invalid_request(invalid: ValidationError) -> ServiceError:
    fields = validation_fields(invalid.errors())
    return ServiceError(422, fields_message(fields), fields=fields)


def rig_upload(rig: str | Path | bytes, format: str | None = None, joint_map: dict | None = None) -> dict:
    """The body of POST /v1/rigs: a file's path (its format from the suffix: .glb, .vrm, .bvh) or its
    bytes (then `format` is needed), checked against the server's schema before it is sent."""
    if not isinstance(rig, bytes):
        path = Path(rig)
        format = format or RIG_SUFFIXES.get(path.suffix.lower())
        if format is None:
            raise ValueError(f"{path.name}: the suffix names no rig format ({', '.join(RIG_SUFFIXES)})")
        rig = path.read_bytes()
    try:
        return RigUpload(format=format, data=base64.b64encode(rig).decode(), joint_map=joint_map).model_dump(
            exclude_none=True
        )
    except ValidationError as invalid:
        raise invalid_request(invalid) from None


def raise_for_error(response: httpx.Response) -> None:
    if response.is_success:
        return
    try:
        error = response.json()["error"]
        raise ServiceError(error["code"], error["message"], error.get("request_id"), error.get("fields"))
    except (ValueError, KeyError, TypeError):
        raise ServiceError(response.status_code, response.text[:500]) from None


def retry_after(response: httpx.Response) -> float | None:
    """Seconds to wait before retrying a busy answer, None for an answer not to retry."""
    if response.status_code not in RETRIED or "retry-after" not in response.headers:
        return None
    try:
        return min(MAX_RETRY_WAIT, max(0.0, float(response.headers["retry-after"])))
    except ValueError:
        return 1.0


def event_of(kind: str, data: str) -> Event:
    payload = json.loads(data)
    if kind == "result" and "persons" in payload:  # format json: the motion itself, not a link to it
        return Event(kind, MotionResponse.model_validate(payload))
    if kind == "chunk":
        return Event(kind, ChunkOut.model_validate(payload))
    return Event(kind, payload)


def file_format(path: Path) -> str:
    try:
        return SUFFIX_FORMATS[path.suffix.lower()]
    except KeyError:
        raise ValueError(f"{path.name}: the suffix names no format ({', '.join(SUFFIX_FORMATS)})") from None


class Client:
    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8000",
        api_key: str | None = None,
        timeout: float = 120.0,
        retries: int = 3,
        transport: httpx.BaseTransport | None = None,
    ):
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self.http = httpx.Client(base_url=base_url, headers=headers, timeout=timeout, transport=transport)
        self.retries = retries

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.http.close()

    def request(self, method: str, url: str, **kwargs) -> httpx.Response:
        for attempt in range(self.retries + 1):
            response = self.http.request(method, url, **kwargs)
            wait = retry_after(response)
            if wait is None or attempt == self.retries:
                break
            time.sleep(wait)
        raise_for_error(response)
        return response

    def capabilities(self) -> dict:
        return self.request("GET", "/v1/capabilities").json()

    def generate(self, text: str | None = None, **options) -> MotionResponse:
        """The motion as JSON (options: persons, person_texts, duration, segments, seed, steps, guidance,
        targets, mode, contacts)."""
        body = motion_request(text, **options, format="json")
        return MotionResponse.model_validate(self.request("POST", "/v1/motions", json=body).json())

    def generate_file(self, text: str | None = None, format: str = "glb", **options) -> bytes:
        """The motion as a file's bytes: GLB, BVH (a zip of one BVH a person for 2+), or JSON."""
        return self.request("POST", "/v1/motions", json=motion_request(text, **options, format=format)).content

    def save(self, text: str | None, path: str | Path, **options) -> Path:
        """Generate and write to `path`, in the format its suffix names (.glb, .bvh, .zip, .json)."""
        path = Path(path)
        path.write_bytes(self.generate_file(text, file_format(path), **options))
        return path

    def stream(self, text: str | None = None, **options) -> Iterator[Event]:
        """Progress events and then the result (or an error event); closing the iterator early cancels
        the motion on the server."""
        body = motion_request(text, **options)
        for attempt in range(self.retries + 1):
            with connect_sse(self.http, "POST", "/v1/motions", json=body) as source:
                wait = retry_after(source.response)
                if wait is None or attempt == self.retries:
                    if not source.response.is_success:
                        source.response.read()
                        raise_for_error(source.response)
                    for message in source.iter_sse():
                        yield event_of(message.event, message.data)
                    return
            time.sleep(wait)

    def submit(self, text: str | None = None, **options) -> JobStatus:
        """Start a job (POST /v1/jobs); poll it with `job`, fetch a file with `job_result`."""
        return JobStatus.model_validate(self.request("POST", "/v1/jobs", json=motion_request(text, **options)).json())

    def job(self, job_id: str) -> JobStatus:
        return JobStatus.model_validate(self.request("GET", f"/v1/jobs/{job_id}").json())

    def job_result(self, job_id: str) -> bytes:
        return self.request("GET", f"/v1/jobs/{job_id}/result").content

    def job_chunk(self, job_id: str, index: int) -> ChunkOut:
        """Chunk `index` of a job made in windows (JobStatus.chunks says how many are ready)."""
        return ChunkOut.model_validate(self.request("GET", f"/v1/jobs/{job_id}/chunks/{index}").json())

    def cancel(self, job_id: str) -> None:
        self.request("DELETE", f"/v1/jobs/{job_id}")

    def upload_rig(self, rig: str | Path | bytes, format: str | None = None, joint_map: dict | None = None) -> RigOut:
        """Upload a humanoid rig (POST /v1/rigs): a GLB with a skin or a BVH, as a path or bytes; its `id`
        is the rig_id that puts a motion on it (generate(..., rig_id=rig.id))."""
        return RigOut.model_validate(self.request("POST", "/v1/rigs", json=rig_upload(rig, format, joint_map)).json())


class AsyncClient:
    """Client's methods as coroutines (and `stream` as an async iterator), for asyncio callers such as
    a game backend making many motions at once."""

    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8000",
        api_key: str | None = None,
        timeout: float = 120.0,
        retries: int = 3,
        transport: httpx.AsyncBaseTransport | None = None,
    ):
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self.http = httpx.AsyncClient(base_url=base_url, headers=headers, timeout=timeout, transport=transport)
        self.retries = retries

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    async def close(self) -> None:
        await self.http.aclose()

    async def request(self, method: str, url: str, **kwargs) -> httpx.Response:
        for attempt in range(self.retries + 1):
            response = await self.http.request(method, url, **kwargs)
            wait = retry_after(response)
            if wait is None or attempt == self.retries:
                break
            await asyncio.sleep(wait)
        raise_for_error(response)
        return response

    async def capabilities(self) -> dict:
        return (await self.request("GET", "/v1/capabilities")).json()

    async def generate(self, text: str | None = None, **options) -> MotionResponse:
        body = motion_request(text, **options, format="json")
        return MotionResponse.model_validate((await self.request("POST", "/v1/motions", json=body)).json())

    async def generate_file(self, text: str | None = None, format: str = "glb", **options) -> bytes:
        body = motion_request(text, **options, format=format)
        return (await self.request("POST", "/v1/motions", json=body)).content

    async def save(self, text: str | None, path: str | Path, **options) -> Path:
        path = Path(path)
        path.write_bytes(await self.generate_file(text, file_format(path), **options))
        return path

    async def stream(self, text: str | None = None, **options) -> AsyncIterator[Event]:
        body = motion_request(text, **options)
        for attempt in range(self.retries + 1):
            async with aconnect_sse(self.http, "POST", "/v1/motions", json=body) as source:
                wait = retry_after(source.response)
                if wait is None or attempt == self.retries:
                    if not source.response.is_success:
                        await source.response.aread()
                        raise_for_error(source.response)
                    async for message in source.aiter_sse():
                        yield event_of(message.event, message.data)
                    return
            await asyncio.sleep(wait)

    async def submit(self, text: str | None = None, **options) -> JobStatus:
        body = motion_request(text, **options)
        return JobStatus.model_validate((await self.request("POST", "/v1/jobs", json=body)).json())

    async def job(self, job_id: str) -> JobStatus:
        return JobStatus.model_validate((await self.request("GET", f"/v1/jobs/{job_id}")).json())

    async def job_result(self, job_id: str) -> bytes:
        return (await self.request("GET", f"/v1/jobs/{job_id}/result")).content

    async def job_chunk(self, job_id: str, index: int) -> ChunkOut:
        return ChunkOut.model_validate((await self.request("GET", f"/v1/jobs/{job_id}/chunks/{index}")).json())

    async def cancel(self, job_id: str) -> None:
        await self.request("DELETE", f"/v1/jobs/{job_id}")

    async def upload_rig(
        self, rig: str | Path | bytes, format: str | None = None, joint_map: dict | None = None
    ) -> RigOut:
        body = rig_upload(rig, format, joint_map)
        return RigOut.model_validate((await self.request("POST", "/v1/rigs", json=body)).json())
