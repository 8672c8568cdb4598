"""Step-level (continuous) batching: one thread owns a lane's denoiser sessions and runs every in-flight
request's next model call together. The service has two such lanes, light and heavy
(service/admission.py), each a Batcher. A batcher estimates nothing: each ticket carries the cost
admission gave it, and `backlog()` sums what is left of them for admission's next decision.

Each request is a Job (model/inference.py): a sampling task per person, person k starting when person
k-1 is done (or, mode "parallel", all persons in lockstep). Every tick the batcher takes the next call
of each active job, runs compatible ones as one onnxruntime batch (Denoisers.run: same module, number of
conditioning persons and frames) and advances each job with the numpy sampler.
Waiting requests join at the next tick, up to max_batch active jobs; a job whose person finishes starts
the next person in the same tick's follow-up.

Bounded: at most max_queue requests wait; past that `submit` raises QueueFull at once. A request that
waits longer than queue_timeout for a slot fails with QueueTimeout. (service/busy.py answers them 429
and 503, with Retry-After.) A ticket whose future is cancelled (deadline, client gone) is dropped at the
next tick, freeing its slot. Batching never changes the motion: a call batches only with calls of its
own frame count, so a seed gives the same joints, bit for bit, with batching on or off (max_batch 1).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import logging
import math
import threading
import time
from collections import deque
from concurrent.futures import Future, InvalidStateError
from dataclasses import dataclass, field

from prometheus_client import CollectorRegistry, Gauge, Histogram

from model.inference import Job, Motion, Plan, start_job, step_jobs
from service.engine import Denoisers, Engine

log = logging.getLogger("freemotion.batcher")
TICK_BUCKETS = (0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0)
WAIT_BUCKETS = (0.001, 0.01, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0)


@functools.cache
def malloc_trim():
    """glibc's malloc_trim, or None elsewhere; looked up once (find_library runs ldconfig)."""
    name = ctypes.util.find_library("c")
    return getattr(ctypes.CDLL(name), "malloc_trim", None) if name else None


def release_free_memory() -> None:
    """Hand the heap's free pages back to the system (glibc only): freed buffers of a large job
    otherwise stay in the process."""
    if (trim := malloc_trim()) is not None:
        trim(0)


class Busy(Exception):
    """The request cannot be taken now; it may be sent again in `retry_after` seconds."""

    def __init__(self, message: str, retry_after: int):
        super().__init__(message)
        self.retry_after = retry_after


class Full(Busy):
    """A bound that every client shares is reached (the waiting requests, the jobs held): the client is
    asking for more than the server holds, not meeting a passing shortage."""


class QueueFull(Full):
    def __init__(self, waiting: int, retry_after: int):
        super().__init__(
            f"the server is busy: {waiting} requests are already waiting; retry in {retry_after} s", retry_after
        )


class QueueTimeout(Busy):
    def __init__(self, waited: float, retry_after: int):
        super().__init__(
            f"the server is busy: the request waited {waited:.0f} s for a free slot (this server's "
            f"queue_timeout); retry in {retry_after} s",
            retry_after,
        )


class BatcherMetrics:
    """One set per registry, a `lane` label per batcher."""

    def __init__(self, registry: CollectorRegistry | None):
        lane = ["lane"]
        self.queue_depth = Gauge("freemotion_queue_depth", "requests waiting to be scheduled", lane, registry=registry)
        self.active = Gauge("freemotion_active_jobs", "requests being denoised", lane, registry=registry)
        self.batch_size = Histogram(
            "freemotion_batch_size",
            "model calls run together per tick",
            lane,
            buckets=(1, 2, 3, 4, 6, 8, 12, 16, 24, 32),
            registry=registry,
        )
        self.tick = Histogram(
            "freemotion_tick_seconds", "time of one batcher tick", lane, buckets=TICK_BUCKETS, registry=registry
        )
        self.queue_wait = Histogram(
            "freemotion_queue_wait_seconds",
            "time from submission to the first model call",
            lane,
            buckets=WAIT_BUCKETS,
            registry=registry,
        )


@dataclass(eq=False)
class Ticket:
    """A submitted request, planned: its future resolves to the Motion (or raises the job's error)."""

    plan: Plan
    cost: float = 0.0  # estimated seconds of compute alone (service/admission.py); 0 where nobody estimated
    future: Future = field(default_factory=Future)
    submitted: float = field(default_factory=time.perf_counter)
    job: Job | None = None
    lane: Batcher | None = None

    def position(self) -> int | None:
        """Its place among the requests waiting in its lane (1: next in), None once it runs."""
        return self.lane.position(self) if self.lane is not None else None

    @property
    def remaining_cost(self) -> float:
        return self.cost * (1.0 - (self.job.progress if self.job is not None else 0.0))

    def cancel(self) -> None:
        """Give up on the request (deadline, disconnect): the batcher drops it at its next tick."""
        self.future.cancel()


class Batcher:
    def __init__(
        self,
        engine: Engine,
        max_batch: int = 8,
        max_queue: int = 32,
        metrics: BatcherMetrics | None = None,
        denoisers: Denoisers | None = None,
        queue_timeout: float = float("inf"),
        lane: str = "light",
        trim_when_idle: bool = False,
    ):
        self.engine, self.max_batch, self.max_queue, self.queue_timeout = engine, max_batch, max_queue, queue_timeout
        self.trim_when_idle, self._ran_since_trim = trim_when_idle, False
        self.denoisers = denoisers or engine.denoisers
        metrics = metrics or BatcherMetrics(None)
        self.queue_depth, self.active_jobs, self.batch_size, self.tick_seconds, self.queue_wait = (
            metric.labels(lane)
            for metric in (metrics.queue_depth, metrics.active, metrics.batch_size, metrics.tick, metrics.queue_wait)
        )
        self._changed = threading.Condition()
        self._waiting: deque[Ticket] = deque()
        self._active: list[Ticket] = []
        self._job_seconds = 1.0  # running mean of a job's time in the batcher, for Retry-After
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name="freemotion-batcher", daemon=True)

    def start(self) -> Batcher:
        self._thread.start()
        return self

    def stop(self) -> None:
        with self._changed:
            self._stopping = True
            self._changed.notify()
        self._thread.join()
        for ticket in [*self._waiting, *self._active]:
            ticket.future.cancel()

    def submit(self, plan: Plan, cost: float = 0.0) -> Ticket:
        """Queue a plan (its texts already embedded, so no tick waits for a text encoder)."""
        with self._changed:
            if len(self._waiting) >= self.max_queue:
                raise QueueFull(len(self._waiting), self.retry_after())
            ticket = Ticket(plan, cost, lane=self)
            self._waiting.append(ticket)
            self.queue_depth.set(len(self._waiting))
            self._changed.notify()
        return ticket

    def retry_after(self) -> int:
        """Seconds until a slot is likely free: the rounds of max_batch jobs ahead times a job's mean time."""
        rounds = math.ceil((len(self._waiting) + len(self._active)) / self.max_batch)
        return max(1, math.ceil(rounds * self._job_seconds))

    def position(self, ticket: Ticket) -> int | None:
        with self._changed:
            return next((i + 1 for i, waiting in enumerate(self._waiting) if waiting is ticket), None)

    def backlog(self) -> float:
        """Estimated seconds of compute still ahead for the requests in this lane, run one after another."""
        with self._changed:
            return sum(t.remaining_cost for t in [*self._active, *self._waiting] if not t.future.done())

    def in_flight(self) -> int:
        """Requests waiting or being denoised (cancelled ones until the next tick drops them)."""
        with self._changed:
            return len(self._waiting) + len(self._active)

    # ------------------------------------------------------------ the batcher thread
    def _run(self) -> None:
        while True:
            with self._changed:
                self._changed.wait_for(lambda: self._stopping or self._waiting or self._active)
                if self._stopping:
                    return
                admitted = self._admit()
            start = time.perf_counter()
            for ticket in admitted:  # the first person's setup
                self._guarded(ticket, lambda t: setattr(t, "job", start_job(self.engine.pipeline, t.plan)))
            self._tick()
            self.tick_seconds.observe(time.perf_counter() - start)

    def _admit(self) -> list[Ticket]:
        """Drop cancelled tickets and move waiting ones into the free slots (under the lock)."""
        now = time.perf_counter()
        for ticket in self._waiting:
            if now - ticket.submitted > self.queue_timeout:
                self._fail(ticket, QueueTimeout(now - ticket.submitted, self.retry_after()))
        self._active = [t for t in self._active if not t.future.done()]
        self._waiting = deque(t for t in self._waiting if not t.future.done())
        admitted = []
        while self._waiting and len(self._active) < self.max_batch:
            ticket = self._waiting.popleft()
            self.queue_wait.observe(now - ticket.submitted)
            self._active.append(ticket)
            admitted.append(ticket)
        self.queue_depth.set(len(self._waiting))
        self.active_jobs.set(len(self._active))
        return admitted

    def _tick(self) -> None:
        ready = [t for t in self._active if t.job is not None and not t.future.done()]
        if ready:
            tickets = {id(t.job): t for t in ready}

            def failed(job: Job, error: Exception) -> None:  # a failure fails its request, never the batcher
                log.error("request failed in the batcher", exc_info=error)
                self._fail(tickets[id(job)], error)

            self.batch_size.observe(step_jobs(self.denoisers.run, [t.job for t in ready], failed))
            for ticket in ready:
                if ticket.job.done and not ticket.future.done():
                    self._guarded(ticket, self._finish)
        with self._changed:
            self._active = [t for t in self._active if not t.future.done()]
            self.active_jobs.set(len(self._active))
            idle = not self._active and not self._waiting
        self._ran_since_trim |= bool(ready)
        if idle and self.trim_when_idle and self._ran_since_trim:
            release_free_memory()
            self._ran_since_trim = False

    def _finish(self, ticket: Ticket) -> None:
        motion: Motion = ticket.job.motion()
        seconds = time.perf_counter() - ticket.submitted
        self._job_seconds = 0.8 * self._job_seconds + 0.2 * seconds
        try:
            ticket.future.set_result(motion)
        except InvalidStateError:  # cancelled by the route meanwhile
            pass

    def _guarded(self, ticket: Ticket, work) -> None:
        try:
            work(ticket)
        except Exception as error:
            log.exception("request failed in the batcher")
            self._fail(ticket, error)

    @staticmethod
    def _fail(ticket: Ticket, error: Exception) -> None:
        try:
            ticket.future.set_exception(error)
        except InvalidStateError:  # cancelled by the route meanwhile
            pass
