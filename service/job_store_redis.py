"""The job store that replicas share (the setting job_store, a redis:// URL): the jobs in one Redis, so that
a job made on one replica is polled, fetched and deleted on any other, and finished jobs outlive a restart
of the server. A job still runs in the process that took it (a StoredJob of service/jobs.py), which
writes what the others read.

Keys, each under freemotion:
    jobs             hash: job id -> [owner, ended] as JSON: the jobs held, which max_jobs and each API
                     key's fair share count (ended null while it runs)
    job:ID           hash: owner, format, rig, state, progress (JSON), windows, ended, failure ([status,
                     message] as JSON), media_type, filename
    job:ID:lease     the id of the replica running it, expiring job_lease seconds after its last renewal
    job:ID:chunks    hash: chunk index -> the chunk's JSON body
    job:ID:result    the result as served: the motion's JSON body (format json), or the GLB, BVH or zip file
    key:DIGEST:slots an API key's motions in flight, which key_max_concurrent bounds (service/key_slots.py)

Leases: the replica running a job writes its state, progress and new chunks every job_lease / 4 seconds
(at most PUBLISH_SECONDS), renewing the lease in the same script, and at its end the state, the failure
or the encoded result; a finished job's keys expire job_ttl seconds after it ends. A job whose lease
lapsed (its replica was killed, or lost Redis for longer than the lease) is failed with 503, asking for
the request again, by whoever reads it next: a poll, or a submission that finds the store full. A
replica that shuts down fails its running jobs the same way at once. The owner's writes are Lua scripts
that change nothing once a job has ended or is gone, so a job failed by a reader stays failed, and
DELETE (which removes the keys) reaches the owner: its next write finds the job gone and cancels the
ticket.

Making room: a submission reads the index under WATCH, applies the rule of service/jobs.py's room_for and
writes the new job, with any job it drops, in one MULTI, tried again where another replica changed the
index meanwhile; so max_jobs and the fair share hold across replicas. One Redis, not Redis Cluster: the
scripts touch a job's keys and the index together.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import secrets
import socket
import time
from contextlib import contextmanager
from dataclasses import dataclass
from urllib.parse import urlsplit, urlunsplit

from redis.asyncio import Redis
from redis.exceptions import RedisError, WatchError

from export.bundle import Manifest
from service.batcher import Busy
from service.jobs import (
    CANCELLED,
    DONE,
    FAILED,
    JOB_ID,
    QUEUED,
    UNFINISHED,
    Encoded,
    Failure,
    Held,
    JobStore,
    JobView,
    StoredJob,
    StoreUnreachable,
    room_for,
)

log = logging.getLogger("freemotion.service")
INDEX = "freemotion:jobs"
PUBLISH_SECONDS = 0.5  # the longest between two writes of a running job's progress
REDIS_TIMEOUT = 5.0  # seconds to connect, and for an answer
RESERVE_TRIES = 20  # transactions that may find the index changed under them before a submission gives up
LAPSED = (
    "the server that was making this motion stopped answering before it was done (its job lease "
    "lapsed): send the request again"
)
STOPPED = "the server that was making this motion shut down before it was done: send the request again"

# The owner's write while a job runs. KEYS: job, lease, chunks. ARGV: lease in ms, replica id, state,
# progress, windows, then chunk index and body pairs. Returns the state it found: nil or a final one
# when the job was deleted or failed by a reader, and then writes nothing.
PUBLISH = """
local state = redis.call('HGET', KEYS[1], 'state')
if state ~= 'queued' and state ~= 'running' then return state end
redis.call('SET', KEYS[2], ARGV[2], 'PX', ARGV[1])
redis.call('HSET', KEYS[1], 'state', ARGV[3], 'progress', ARGV[4], 'windows', ARGV[5])
if #ARGV > 5 then redis.call('HSET', KEYS[3], unpack(ARGV, 6)) end
return ARGV[3]
"""
# A job's end, by its owner or (lapsed_only '1': where its lease has lapsed) by a reader. KEYS: job,
# lease, chunks, result, index. ARGV: lapsed_only, job id, ttl in ms, its index entry, the result ('':
# none), the count n of chunk arguments, n of them (index and body pairs), then the job's fields and
# values. Writes nothing where the job has ended or is gone.
END = """
local state = redis.call('HGET', KEYS[1], 'state')
if state ~= 'queued' and state ~= 'running' then return end
if ARGV[1] == '1' and redis.call('EXISTS', KEYS[2]) == 1 then return end
local chunk_args = tonumber(ARGV[6])
if chunk_args > 0 then redis.call('HSET', KEYS[3], unpack(ARGV, 7, 6 + chunk_args)) end
redis.call('HSET', KEYS[1], unpack(ARGV, 7 + chunk_args))
if ARGV[5] ~= '' then redis.call('SET', KEYS[4], ARGV[5]) end
redis.call('DEL', KEYS[2])
for _, key in ipairs({KEYS[1], KEYS[3], KEYS[4]}) do redis.call('PEXPIRE', key, ARGV[3]) end
redis.call('HSET', KEYS[5], ARGV[2], ARGV[4])
"""


@dataclass(frozen=True)
class JobKeys:
    job: str
    lease: str
    chunks: str
    result: str

    @classmethod
    def of(cls, job_id: str) -> JobKeys:
        job = f"freemotion:job:{job_id}"
        return cls(job, f"{job}:lease", f"{job}:chunks", f"{job}:result")

    def all(self) -> tuple[str, ...]:
        return self.job, self.lease, self.chunks, self.result


@dataclass(eq=False)
class Running:
    """A job this replica runs, with the chunks of it already written."""

    job: StoredJob
    chunks_written: int = 0

    def chunk_args(self) -> list:
        """Index and body of each chunk not yet written."""
        chunks = self.job.chunks()
        return [
            part
            for index in range(self.chunks_written, len(chunks))
            for part in (index, self.job.chunk_body(chunks[index], index))
        ]


@dataclass(frozen=True)
class SharedJob:
    """A job as its record in the store has it, whichever replica runs it."""

    store: RedisJobStore
    id: str
    owner: str | None
    format: str
    status: str
    failure: Failure | None
    ended: float | None
    reported: dict  # the progress its replica last wrote
    chunks_ready: int
    windows: int
    media_type: str
    filename: str

    def progress(self) -> dict:
        return self.reported

    def chunk_count(self) -> int:
        return self.chunks_ready

    def one_window(self) -> bool:
        return self.windows == 1

    async def chunk(self, index: int) -> bytes | None:
        with self.store.answering():
            return await self.store.redis.hget(JobKeys.of(self.id).chunks, str(index))

    async def result(self) -> Encoded | None:
        with self.store.answering():
            data = await self.store.redis.get(JobKeys.of(self.id).result)
        return None if data is None else (data, self.media_type, self.filename)


def shown(url: str) -> str:
    """The URL without its password, for messages and logs."""
    parts = urlsplit(url)
    if parts.password is None:
        return url
    return urlunsplit(parts._replace(netloc=parts.netloc.replace(f":{parts.password}@", ":***@")))


def index_entry(owner: str | None, ended: float | None) -> str:
    return json.dumps([owner, ended])


class RedisJobStore(JobStore):
    def __init__(
        self, redis: Redis, where: str, max_jobs: int, ttl: float, timeout: float, lease: float, manifest: Manifest
    ):
        super().__init__(max_jobs, ttl, timeout, manifest)
        self.redis, self.where, self.lease = redis, where, lease
        self.replica = f"{socket.gethostname()}:{os.getpid()}:{secrets.token_hex(4)}"
        self.publish_every = min(PUBLISH_SECONDS, lease / 4)
        self.running: dict[str, Running] = {}
        self.publish_script, self.end_script = redis.register_script(PUBLISH), redis.register_script(END)
        self.publisher: asyncio.Task | None = None
        self.stopping = False

    @classmethod
    async def connect(
        cls, url: str, max_jobs: int, ttl: float, timeout: float, lease: float, manifest: Manifest
    ) -> RedisJobStore:
        """The store on the Redis at `url`, once it answers (StoreUnreachable where it does not), with its
        writer of this replica's jobs started."""
        redis = Redis.from_url(url, socket_connect_timeout=REDIS_TIMEOUT, socket_timeout=REDIS_TIMEOUT)
        store = cls(redis, shown(url), max_jobs, ttl, timeout, lease, manifest)
        try:
            with store.answering():
                await redis.ping()
        except StoreUnreachable:
            await redis.aclose()
            raise
        store.publisher = asyncio.get_running_loop().create_task(store.publish_forever())
        return store

    @contextmanager
    def answering(self):
        """Redis's errors as StoreUnreachable: the jobs API answers them 503, never 500."""
        try:
            yield
        except RedisError as error:
            raise StoreUnreachable(self.where, error) from error

    # ---------------------------------------------------------------- room, and new jobs
    async def make_room(self, owner: str | None) -> None:
        await self.reserve(owner, None)

    async def hold(self, job: StoredJob) -> None:
        await self.reserve(job.owner, job)
        self.running[job.id] = Running(job)

    async def reserve(self, owner: str | None, job: StoredJob | None) -> None:
        """Make room for a job of `owner` in one transaction over the index, and with `job` write it in
        the same one, its lease taken."""
        with self.answering():
            for _ in range(RESERVE_TRIES):
                async with self.redis.pipeline() as pipe:
                    try:
                        await pipe.watch(INDEX)
                        held, expired = self.held(await pipe.hgetall(INDEX))
                        if len(held) >= self.max_jobs and await self.reaped(held):
                            continue  # the index changed: read it again
                        dropped = room_for(owner, held, self.max_jobs, self.retry_after)
                        pipe.multi()
                        if expired:
                            pipe.hdel(INDEX, *expired)
                        if dropped is not None:
                            pipe.hdel(INDEX, dropped)
                            pipe.delete(*JobKeys.of(dropped).all())
                        if job is not None:
                            self.write_new(pipe, job)
                        await pipe.execute()
                        return
                    except WatchError:
                        continue
        raise Busy(f"the job store changed under {RESERVE_TRIES} tries to make room for this job: retry", 1)

    def held(self, index: dict) -> tuple[list[Held], list[bytes]]:
        """The index's unexpired jobs, and the ids of the expired ones (their keys expired with them)."""
        now, held, expired = time.time(), [], []
        for job_id, entry in index.items():
            owner, ended = json.loads(entry)
            if ended is not None and now - ended > self.ttl:
                expired.append(job_id)
            else:
                held.append(Held(job_id.decode(), owner, ended))
        return held, expired

    async def reaped(self, held: list[Held]) -> bool:
        """Fail the running jobs whose lease lapsed; whether there were any."""
        running = [job for job in held if job.ended is None]
        async with self.redis.pipeline(transaction=False) as pipe:
            for job in running:
                pipe.exists(JobKeys.of(job.id).lease)
            leased = await pipe.execute()
        lapsed = [job for job, alive in zip(running, leased) if not alive]
        for job in lapsed:
            await self.fail_lapsed(job.id, job.owner)
        return bool(lapsed)

    async def fail_lapsed(self, job_id: str, owner: str | None) -> None:
        await self.end(job_id, owner, FAILED, Failure(503, LAPSED), time.time(), lapsed_only=True)

    def write_new(self, pipe, job: StoredJob) -> None:
        keys = JobKeys.of(job.id)
        pipe.hset(
            keys.job,
            mapping={
                "owner": job.owner or "",
                "format": job.format,
                "rig": job.rig,
                "state": QUEUED,
                "progress": json.dumps(job.progress()),
                "windows": 0,
            },
        )
        pipe.set(keys.lease, self.replica, px=self.lease_ms)
        pipe.hset(INDEX, job.id, index_entry(job.owner, None))

    @property
    def lease_ms(self) -> int:
        return math.ceil(self.lease * 1000)

    # ---------------------------------------------------------------- the owner's writes
    async def publish_forever(self) -> None:
        while True:
            await asyncio.sleep(self.publish_every)
            try:
                await self.publish()
            except RedisError as error:  # the leases lapse where this goes on for longer than job_lease
                log.warning(
                    "could not write the progress of %d jobs to the job store at %s: %s",
                    len(self.running),
                    self.where,
                    error,
                )

    async def publish(self) -> None:
        """Write each running job's progress and new chunks, renewing its lease; cancel those deleted on
        another replica (or failed by a reader that found their lease lapsed)."""
        running = [entry for entry in self.running.values() if entry.job.ended is None]
        if not running:
            return
        async with self.redis.pipeline(transaction=False) as pipe:
            sent = []
            for entry in running:
                keys, chunk_args = JobKeys.of(entry.job.id), entry.chunk_args()
                await self.publish_script(
                    keys=[keys.job, keys.lease, keys.chunks],
                    client=pipe,
                    args=[
                        self.lease_ms,
                        self.replica,
                        entry.job.status,
                        json.dumps(entry.job.progress()),
                        entry.job.windows(),
                        *chunk_args,
                    ],
                )
                sent.append(len(chunk_args) // 2)
            states = await pipe.execute()
        for entry, state, chunks in zip(running, states, sent):
            if state is None or state.decode() not in UNFINISHED:
                entry.job.ticket.cancel()
            else:
                entry.chunks_written += chunks

    async def ended(self, job: StoredJob) -> None:
        """Write the job's end: its state, failure or encoded result, and the chunks not yet written."""
        entry = self.running.pop(job.id, None)
        if entry is None:  # cancelled here: its keys are gone
            return
        state, failure, encoded = job.status, job.failure, None
        if job.status == CANCELLED and self.stopping:
            state, failure = FAILED, Failure(503, STOPPED)
        if state == DONE:
            try:
                encoded = await job.result()
            except Exception as error:  # a bug in a writer: its traceback goes to the log
                log.exception("could not encode the result of job %s", job.id)
                state, failure = (
                    FAILED,
                    Failure(500, f"internal error while encoding the motion ({type(error).__name__})"),
                )
        try:
            await self.end(
                job.id,
                job.owner,
                state,
                failure,
                job.ended,
                encoded=encoded,
                chunk_args=entry.chunk_args(),
                windows=job.windows(),
            )
        except RedisError as error:  # its lease lapses: readers then fail it
            log.warning("could not write the end of job %s to the job store at %s: %s", job.id, self.where, error)

    async def end(
        self,
        job_id: str,
        owner: str | None,
        state: str,
        failure: Failure | None,
        ended: float,
        encoded: Encoded | None = None,
        chunk_args: list = (),
        windows: int | None = None,
        lapsed_only: bool = False,
    ) -> None:
        """Write the job's end where it has not ended yet (with lapsed_only, where its lease has lapsed too);
        `windows` where the writer knows them (a job too short for any write while it ran has them only here)."""
        keys = JobKeys.of(job_id)
        fields = {"state": state, "progress": "{}", "ended": repr(ended)}
        if windows is not None:
            fields["windows"] = windows
        if failure is not None:
            fields["failure"] = json.dumps([failure.status, failure.message])
        if encoded is not None:
            fields["media_type"], fields["filename"] = encoded[1], encoded[2]
        await self.end_script(
            keys=[keys.job, keys.lease, keys.chunks, keys.result, INDEX],
            args=[
                "1" if lapsed_only else "0",
                job_id,
                math.ceil(self.ttl * 1000),
                index_entry(owner, ended),
                encoded[0] if encoded is not None else "",
                len(chunk_args),
                *chunk_args,
                *(part for pair in fields.items() for part in pair),
            ],
        )

    # ---------------------------------------------------------------- reading, deleting, stopping
    async def get(self, job_id: str, owner: str | None) -> SharedJob | None:
        if not JOB_ID.fullmatch(job_id):
            return None
        with self.answering():
            job, leased = await self.read(job_id)
            if job is None or job.owner != owner:
                return None
            if job.status in UNFINISHED and not leased:
                await self.fail_lapsed(job_id, owner)
                job, _ = await self.read(job_id)
        return job

    async def read(self, job_id: str) -> tuple[SharedJob | None, bool]:
        """The job's record, and whether its lease holds."""
        keys = JobKeys.of(job_id)
        async with self.redis.pipeline(transaction=True) as pipe:
            fields, leased, chunks = await pipe.hgetall(keys.job).exists(keys.lease).hlen(keys.chunks).execute()
        if not fields:
            return None, False
        text = {name.decode(): value.decode() for name, value in fields.items() if name != b"progress"}
        failure = json.loads(text["failure"]) if "failure" in text else None
        return SharedJob(
            self,
            job_id,
            text["owner"] or None,
            text["format"],
            text["state"],
            Failure(*failure) if failure else None,
            float(text["ended"]) if "ended" in text else None,
            json.loads(fields[b"progress"]),
            chunks,
            int(text["windows"]),
            text.get("media_type", ""),
            text.get("filename", ""),
        ), bool(leased)

    async def cancel(self, job: JobView) -> None:
        entry = self.running.pop(job.id, None)
        if entry is not None:
            entry.job.ticket.cancel()
        with self.answering():
            async with self.redis.pipeline(transaction=True) as pipe:
                await pipe.delete(*JobKeys.of(job.id).all()).hdel(INDEX, job.id).execute()

    async def close(self) -> None:
        """Fail the running jobs (503: send the request again), so that no reader waits out their leases."""
        self.stopping = True
        self.publisher.cancel()
        watchers = [entry.job.watcher for entry in self.running.values()]
        for entry in list(self.running.values()):
            entry.job.ticket.cancel()
        await asyncio.gather(self.publisher, *watchers, return_exceptions=True)
        await self.redis.aclose()
