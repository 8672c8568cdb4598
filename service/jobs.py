"""Motions as jobs that outlive their request: the asynchronous API (POST /v1/jobs, then poll) and the
progress stream (POST /v1/motions with Accept: text/event-stream) both hold their work here.

A StoredJob wraps the batcher's Ticket. Its watcher task (on the event loop) waits for the ticket, cancels
it past request_timeout (the job fails with 504) and releases the API key's slot when it ends. Progress
is read off the ticket as it runs: its place in the lane's queue while it waits, then which persons are
being sampled and how many of their sampler steps are taken.

Memory stays bounded: at most max_jobs are held, queued, running or finished. A finished job is kept
for job_ttl seconds after it ends, then dropped; when the store is full the oldest finished job makes
room, and with none finished a new job is refused (429). Each job belongs to the API key that made it:
other keys do not see it.
"""
from __future__ import annotations

import asyncio
import secrets
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from model.inference import Motion
from service.batcher import Busy, Ticket

QUEUED, RUNNING, DONE, FAILED, CANCELLED = "queued", "running", "done", "failed", "cancelled"


class StoreFull(Busy):
    status = 429

    def __init__(self, held: int, retry_after: int):
        super().__init__(f"this server already holds {held} jobs (its max_jobs), and none of them that finished may "
                         f"make room for this one (this key's own, or those of a key past its share); retry in "
                         f"{retry_after} s", retry_after)


@dataclass(frozen=True)
class Failure:
    """Why a job ended without a motion: the HTTP status and message its request would have got."""

    status: int
    message: str


@dataclass(eq=False)
class StoredJob:
    id: str
    ticket: Ticket
    format: str
    rig: str
    owner: str | None  # the API key's digest, None where the server wants no keys
    ended: float | None = None
    motion: Motion | None = None
    failure: Failure | None = None
    cancelled: bool = False
    encoded: tuple[bytes, str, str] | None = None  # (data, media type, file name), made on the first fetch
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
        return {"persons": job.sampling, "persons_total": job.plan.persons, "step": job.step, "steps": job.steps,
                "window": job.window, "windows": job.window_count, "chunks": len(job.chunks),
                "fraction": round(job.progress, 4)}

    def chunks(self) -> list:
        """The chunks ready (model.inference.Chunk): a motion made in several windows has them, the frames
        of each window that no later one changes."""
        job = self.ticket.job
        return [] if job is None or job.window_count == 1 else list(job.chunks)


class JobStore:
    def __init__(self, max_jobs: int, ttl: float, timeout: float):
        self.max_jobs, self.ttl, self.timeout = max_jobs, ttl, timeout
        self.jobs: dict[str, StoredJob] = {}

    def drop_expired(self) -> None:
        now = time.time()
        for job in [j for j in self.jobs.values() if j.ended is not None and now - j.ended > self.ttl]:
            del self.jobs[job.id]

    def make_room(self, owner: str | None) -> None:
        """Drop the expired jobs; when still full, the oldest finished job of `owner` (an API key's digest),
        or, while the owner holds less than an even share of the store, the oldest finished job of a key
        that holds more; refuse when there is none of either. So no key's results are dropped before their
        TTL to make room for a key that already holds its share."""
        self.drop_expired()
        if len(self.jobs) < self.max_jobs:
            return
        finished = [j for j in self.jobs.values() if j.ended is not None]
        own = [j for j in finished if j.owner == owner]
        if not own:
            held = Counter(j.owner for j in self.jobs.values())
            share = self.max_jobs / len(held.keys() | {owner})
            own = [j for j in finished if held[j.owner] > share] if held[owner] < share else []
        if not own:
            raise StoreFull(len(self.jobs), retry_after=max(1, round(self.timeout / 10)))
        del self.jobs[min(own, key=lambda j: j.ended).id]

    def add(self, ticket: Ticket, fmt: str, rig: str, owner: str | None, release: Callable[[], None]) -> StoredJob:
        """Hold a submitted ticket as a job; `release` runs once when it ends (the API key's slot)."""
        self.make_room(owner)
        job = StoredJob(secrets.token_hex(12), ticket, fmt, rig, owner)
        self.jobs[job.id] = job
        job.watcher = asyncio.get_running_loop().create_task(self.watch(job, release))
        return job

    async def watch(self, job: StoredJob, release: Callable[[], None]) -> None:
        try:
            job.motion = await asyncio.wait_for(asyncio.shield(asyncio.wrap_future(job.ticket.future)), self.timeout)
        except TimeoutError:
            job.ticket.cancel()
            job.failure = Failure(504, "the motion took longer than this server's request_timeout "
                                       f"({self.timeout:g} s)")
        except asyncio.CancelledError:  # the ticket was cancelled: DELETE, or a stream's client went away
            job.cancelled = True
        except Busy as busy:  # waited past queue_timeout
            job.failure = Failure(busy.status, str(busy))
        except Exception as error:  # a failure in the batcher; its traceback is in the log
            job.failure = Failure(500, f"internal error while making the motion ({type(error).__name__})")
        finally:
            job.ended = time.time()
            job.finished.set()
            release()

    def get(self, job_id: str, owner: str | None) -> StoredJob | None:
        self.drop_expired()
        job = self.jobs.get(job_id)
        return job if job is not None and job.owner == owner else None

    def cancel(self, job: StoredJob) -> None:
        """Stop the job's work (the batcher drops its ticket at the next tick) and forget it."""
        job.ticket.cancel()
        self.jobs.pop(job.id, None)

    def cancel_all(self) -> None:
        for job in list(self.jobs.values()):
            self.cancel(job)

    def expires_in(self, job: StoredJob) -> float | None:
        return None if job.ended is None else max(0.0, round(job.ended + self.ttl - time.time(), 1))
