"""Motions as jobs that outlive their request: the asynchronous API (POST /v1/jobs, then poll) and the
progress stream (POST /v1/motions with Accept: text/event-stream) both hold their work here.

The routes talk to one interface, JobStore, of two kinds (the setting job_store): MemoryJobStore, the
default, holds the jobs in this process; RedisJobStore (service/job_store_redis.py) holds them in a Redis
that replicas share, so that any replica answers for a job another one runs, and finished jobs outlive
a restart. Either way a job runs in the process that took it, as a StoredJob.

A StoredJob wraps the batcher's Ticket. Its watcher task (on the event loop) waits for the ticket, cancels
it past request_timeout (the job fails with 504) and releases the API key's slot when it ends. Progress
is read off the ticket as it runs: its place in the lane's queue while it waits, then which persons are
being sampled and how many of their sampler steps are taken. The jobs API reads a job as a JobView: a
StoredJob, or a record of the shared store.

Memory stays bounded: at most max_jobs are held, queued, running or finished. A finished job is kept
for job_ttl seconds after it ends, then dropped; when the store is full a finished job makes room, by
the fair-share rule of `room_for` (both stores apply it), and with none that may go a new job is refused
(429). Each job belongs to the API key that made it: other keys do not see it.
"""

from __future__ import annotations

import asyncio
import json
import re
import secrets
import time
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from export.bundle import Manifest
from model.inference import Motion
from service.batcher import Busy, Full, Ticket
from service.busy import busy_status
from service.formats.encoding import chunk_json, encode
from service.formats.user_rig import UserRig

QUEUED, RUNNING, DONE, FAILED, CANCELLED = "queued", "running", "done", "failed", "cancelled"
UNFINISHED = (QUEUED, RUNNING)
JOB_ID = re.compile(r"[0-9a-f]{24}")  # secrets.token_hex(12): anything else names no job
Encoded = tuple[bytes, str, str]  # a result as served: (data, media type, file name)


def new_job_id() -> str:
    return secrets.token_hex(12)


class StoreFull(Full):
    def __init__(self, held: int, retry_after: int):
        super().__init__(
            f"the job store already holds {held} jobs (this server's max_jobs), and none of them that "
            f"finished may make room for this one (this key's own, or those of a key past its share); "
            f"retry in {retry_after} s",
            retry_after,
        )


class StoreUnreachable(Busy):
    """The shared job store does not answer: at start-up the server refuses to start, later the jobs API
    answers 503 with Retry-After."""

    def __init__(self, where: str, error: Exception):
        super().__init__(f"the job store at {where} does not answer ({error})", 1)


@dataclass(frozen=True)
class Failure:
    """Why a job ended without a motion: the HTTP status and message its request would have got."""

    status: int
    message: str


class JobView(Protocol):
    """A job as the jobs API reads it, wherever it runs."""

    id: str
    format: str
    status: str
    failure: Failure | None
    ended: float | None

    def progress(self) -> dict: ...

    def chunk_count(self) -> int: ...

    def one_window(self) -> bool:
        """Whether it is known to be made in one window, so that it never has chunks."""

    async def chunk(self, index: int) -> bytes | None:
        """The JSON body of chunk `index`, None where it is not ready or not there."""

    async def result(self) -> Encoded | None:
        """The motion in the job's format, once done; None where it is gone meanwhile."""


@dataclass(eq=False)
class StoredJob:
    """A job this process runs."""

    id: str
    ticket: Ticket
    format: str
    rig: str
    owner: str | None  # the API key's digest, None where the server wants no keys
    manifest: Manifest  # the bundle's, whose skeleton the results name
    user_rig: UserRig | None = None  # the uploaded rig the results are on, where the request named one
    ended: float | None = None
    motion: Motion | None = None
    failure: Failure | None = None
    cancelled: bool = False
    encoded: Encoded | None = None  # made once, on the first fetch (or at the end, for a shared store)
    finished: asyncio.Event = field(default_factory=asyncio.Event)
    watcher: asyncio.Task | None = None  # held here: the event loop keeps only weak references to tasks

    @property
    def status(self) -> str:
        if self.cancelled:
            return CANCELLED
        if self.motion is not None:
            return DONE
        if self.failure is not None:
            return FAILED
        return QUEUED if self.ticket.job is None else RUNNING

    def progress(self) -> dict:
        """Where the job is: its place in the queue (1 = next), or the persons being sampled and the
        sampler steps they have taken; read while the batcher thread runs it, so each figure is a
        snapshot."""
        job = self.ticket.job
        if job is None or self.status != RUNNING:
            position = self.ticket.position() if self.status == QUEUED else None
            return {"position": position} if position is not None else {}
        return {
            "persons": job.sampling,
            "persons_total": job.plan.persons,
            "step": job.step,
            "steps": job.steps,
            "window": job.window,
            "windows": job.window_count,
            "chunks": len(job.chunks),
            "fraction": round(job.progress, 4),
        }

    def chunks(self) -> list:
        """The chunks ready (model.inference.Chunk): a motion made in several windows has them, the frames
        of each window that no later one changes."""
        job = self.ticket.job
        return [] if job is None or job.window_count == 1 else list(job.chunks)

    def chunk_count(self) -> int:
        return len(self.chunks())

    def windows(self) -> int:
        """The windows it is made in; 0 until it starts."""
        return 0 if self.ticket.job is None else self.ticket.job.window_count

    def one_window(self) -> bool:
        return self.windows() == 1

    def chunk_body(self, chunk, index: int) -> bytes:
        return json.dumps(chunk_json(chunk, index, self.ticket.plan.frames), separators=(",", ":")).encode()

    async def chunk(self, index: int) -> bytes | None:
        chunks = self.chunks()
        return self.chunk_body(chunks[index], index) if 0 <= index < len(chunks) else None

    async def result(self) -> Encoded:
        if self.encoded is None:
            self.encoded = await asyncio.to_thread(
                encode, self.motion, self.format, self.manifest, self.rig, self.user_rig
            )
        return self.encoded


@dataclass(frozen=True)
class Held:
    """A job as the fair-share rule sees it."""

    id: str
    owner: str | None
    ended: float | None  # None while it runs


def room_for(owner: str | None, held: Sequence[Held], max_jobs: int, retry_after: int) -> str | None:
    """Whether a store holding `held` (its unexpired jobs) has room for one more job of `owner` (an API
    key's digest): None where it has; else the id of the finished job to drop for it: the oldest of
    `owner`'s own, or, while the owner holds less than an even share of the store, the oldest of a key
    that holds more. StoreFull where there is neither, so no key's results are dropped before their TTL
    to make room for a key that already holds its share."""
    if len(held) < max_jobs:
        return None
    finished = [job for job in held if job.ended is not None]
    own = [job for job in finished if job.owner == owner]
    if not own:
        counts = Counter(job.owner for job in held)
        share = max_jobs / len(counts.keys() | {owner})
        own = [job for job in finished if counts[job.owner] > share] if counts[owner] < share else []
    if not own:
        raise StoreFull(len(held), retry_after)
    return min(own, key=lambda job: job.ended).id


class JobStore(ABC):
    """The jobs of the jobs API and of the progress streams: at most max_jobs, each finished one kept for
    `ttl` seconds, each running one given `timeout` seconds."""

    def __init__(self, max_jobs: int, ttl: float, timeout: float, manifest: Manifest):
        self.max_jobs, self.ttl, self.timeout, self.manifest = max_jobs, ttl, timeout, manifest

    @property
    def retry_after(self) -> int:
        """The Retry-After of a full store: about when a running job may have finished."""
        return max(1, round(self.timeout / 10))

    @abstractmethod
    async def make_room(self, owner: str | None) -> None:
        """Room for a job of `owner`, made as room_for says; StoreFull where there is none."""

    @abstractmethod
    async def hold(self, job: StoredJob) -> None:
        """Keep a new job, making room for it (StoreFull where there is none)."""

    @abstractmethod
    async def ended(self, job: StoredJob) -> None:
        """Record that a job of this process has ended, before anyone waiting on it hears so."""

    @abstractmethod
    async def get(self, job_id: str, owner: str | None) -> JobView | None:
        """The job, where it is held and belongs to `owner`."""

    @abstractmethod
    async def cancel(self, job: JobView) -> None:
        """Stop the job's work (the batcher drops its ticket at the next tick) and forget it."""

    @abstractmethod
    async def close(self) -> None:
        """At shutdown: stop the jobs this process runs."""

    async def add(
        self,
        ticket: Ticket,
        fmt: str,
        rig: str,
        owner: str | None,
        release: Callable[[], None],
        user_rig: UserRig | None = None,
    ) -> StoredJob:
        """Hold a submitted ticket as a job; `release` runs once when it ends (the API key's slot);
        user_rig: the uploaded rig its result is on."""
        job = StoredJob(new_job_id(), ticket, fmt, rig, owner, self.manifest, user_rig=user_rig)
        await self.hold(job)
        job.watcher = asyncio.get_running_loop().create_task(self.watch(job, release))
        return job

    async def watch(self, job: StoredJob, release: Callable[[], None]) -> None:
        try:
            job.motion = await asyncio.wait_for(asyncio.shield(asyncio.wrap_future(job.ticket.future)), self.timeout)
        except TimeoutError:
            job.ticket.cancel()
            job.failure = Failure(
                504, f"the motion took longer than this server's request_timeout ({self.timeout:g} s)"
            )
        except asyncio.CancelledError:  # the ticket was cancelled: DELETE, or a stream's client went away
            job.cancelled = True
        except Busy as busy:  # waited past queue_timeout
            job.failure = Failure(busy_status(busy), str(busy))
        except Exception as error:  # a failure in the batcher; its traceback is in the log
            job.failure = Failure(500, f"internal error while making the motion ({type(error).__name__})")
        finally:
            job.ended = time.time()
            try:
                await self.ended(job)
            finally:
                job.finished.set()
                release()

    def expires_in(self, job: JobView) -> float | None:
        return None if job.ended is None else max(0.0, round(job.ended + self.ttl - time.time(), 1))


class MemoryJobStore(JobStore):
    """The default: the jobs in this process's memory. Only this process answers for them, and none
    outlives it."""

    def __init__(self, max_jobs: int, ttl: float, timeout: float, manifest: Manifest):
        super().__init__(max_jobs, ttl, timeout, manifest)
        self.jobs: dict[str, StoredJob] = {}

    def drop_expired(self) -> None:
        now = time.time()
        for job in [j for j in self.jobs.values() if j.ended is not None and now - j.ended > self.ttl]:
            del self.jobs[job.id]

    async def make_room(self, owner: str | None) -> None:
        self.drop_expired()
        dropped = room_for(owner, list(self.jobs.values()), self.max_jobs, self.retry_after)
        if dropped is not None:
            del self.jobs[dropped]

    async def hold(self, job: StoredJob) -> None:
        await self.make_room(job.owner)
        self.jobs[job.id] = job

    async def ended(self, job: StoredJob) -> None:
        """Nothing to write: the job is its own record."""

    async def get(self, job_id: str, owner: str | None) -> StoredJob | None:
        self.drop_expired()
        job = self.jobs.get(job_id)
        return job if job is not None and job.owner == owner else None

    async def cancel(self, job: StoredJob) -> None:
        job.ticket.cancel()
        self.jobs.pop(job.id, None)

    async def close(self) -> None:
        for job in list(self.jobs.values()):
            await self.cancel(job)
