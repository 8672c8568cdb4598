"""Admission by cost: what a request will take is estimated before it is queued, and it goes to one of
two lanes, so that heavy requests never hold light ones up.

- CostModel: the seconds of one model call as a function of its module and size, measured on this
  machine at start-up (`calibrate`), and from it the compute of a whole request run alone.
- Admission: a light lane and a heavy lane, each a Batcher (service/batcher.py) with its own
  denoiser sessions and thread. Requests estimated at up to light_seconds go to the light lane, which
  keeps the full thread count and onnxruntime's memory arena; the others to the heavy lane, whose
  sessions use heavy_threads and no arena, and which hands freed memory back to the system whenever it
  falls idle, so resident memory returns after a large job. Both lanes run at once, so a light request
  waits for no heavy model call.
- Refusals, at once and before any work: a request that alone needs longer than request_timeout is a
  422 (the request is too large for this deployment: fewer persons, steps or seconds); one that would
  wait longer than queue_timeout behind its lane's backlog, or finish after request_timeout, a 503 with
  Retry-After; a full queue is 429. The estimates are measured, not exact: the deadline (504) and the
  queue deadline (503) still hold where one is wrong.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from prometheus_client import CollectorRegistry

from model.inference import GENERATION_MODULE, INTERACTION_MODULE
from model.request import GenerationRequest
from service.batcher import Batcher, BatcherMetrics, Busy, Ticket
from service.engine import Denoisers, Engine
from service.settings import Settings

# Sampler, guidance and the skeleton fit run in numpy beside the model calls: a margin on their time,
# and a fixed part per person (the fit and the text).
NUMPY_MARGIN, PER_PERSON_SECONDS = 1.15, 0.02


def tokens(module: str, others: int, frames: int) -> int:
    """The sequence a call attends over: the person's frames, and in the interaction module every
    conditioning person's frames as well."""
    return frames * (1 + others) if module == INTERACTION_MODULE else frames


@dataclass(frozen=True)
class CostModel:
    """Per module, measured (tokens, seconds) of one 2-row call, ascending by tokens; between points the
    time is interpolated log-log (a power law), past the last it grows with the last segment's power (at
    least linearly), below the first (or with a single point) proportionally. `one_row`: per module, a
    1-row call's time as a fraction of the 2-row call's (a step without classifier-free guidance);
    missing, a 1-row call is costed as a 2-row one."""

    points: dict[str, tuple[tuple[int, float], ...]]
    one_row: dict[str, float] = field(default_factory=dict)

    @classmethod
    def calibrate(cls, engine: Engine, denoisers: Denoisers, repeats: int = 3, most_others: int = 3) -> CostModel:
        """Time a few calls of each module on these sessions: the shortest and the longest clip, and
        for the interaction module one and three conditioning persons at the longest; and a 1-row call
        at each module's smallest size. Each the fastest of `repeats` after a warm-up: slower runs are
        the machine's noise, not the call's cost. With `most_others` above three, the interaction module
        is timed at that many at the longest too, once after its warm-up (it is the slowest call): its
        time grows far faster than any power law of the smaller calls past a size where the attention
        no longer fits the caches, so a large request is costed from a measurement, not extrapolated."""
        longest, shortest = engine.max_frames, min(engine.max_frames, 2 * engine.fps)
        sizes = {
            GENERATION_MODULE: [(0, shortest), (0, longest)],
            INTERACTION_MODULE: [(1, shortest), (1, longest), (3, longest)]
            + ([(most_others, longest)] if most_others > 3 else []),
        }
        text = np.zeros(engine.manifest.model_config.text_dim, np.float32)

        def fastest(call, times: int = repeats) -> float:  # the module alone: request_seconds adds partner guidance
            denoisers.run_batched([call])  # warm-up: first runs allocate
            seconds = []
            for _ in range(times):
                start = time.perf_counter()
                denoisers.run_batched([call])
                seconds.append(time.perf_counter() - start)
            return min(seconds)

        points, one_row = {}, {}
        for module, shapes in sizes.items():
            measured = []
            for others, frames in shapes:
                cond = [np.zeros((frames, engine.feature_dim), np.float32)] * others
                feeds = engine.pipeline.person_feeds(text, frames, cond, None)
                step = (np.zeros((1, frames, engine.feature_dim), np.float32), np.array([500], np.int64))
                measured.append(
                    (
                        tokens(module, others, frames),
                        fastest(feeds.with_step(*step), times=1 if others > 3 else repeats),
                    )
                )
                if module not in one_row:  # at the module's smallest size, where fixed costs weigh most
                    one_row[module] = fastest(feeds.with_step(*step, guided=False)) / measured[-1][1]
            # Rows are independent: a 2-row call costs at most two 1-row calls and at least one, so a
            # fraction outside [0.5, 1] is the machine's noise in one of the two timings.
            one_row[module] = min(1.0, max(0.5, one_row[module]))
            by_size = {}  # a model whose shortest clip is its longest measures one size twice
            for n, seconds_taken in measured:
                by_size[n] = max(seconds_taken, by_size.get(n, 0.0))
            points[module] = tuple(sorted(by_size.items()))
        return cls(points, one_row)

    def call_seconds(self, module: str, others: int, frames: int) -> float:
        n, points = tokens(module, others, frames), self.points[module]
        (n0, t0) = points[0]
        if n <= n0 or len(points) == 1:
            return t0 * n / n0
        for (na, ta), (nb, tb) in zip(points, points[1:]):
            if n <= nb:
                return ta * (n / na) ** (math.log(tb / ta) / math.log(nb / na))
        (na, ta), (nb, tb) = points[-2], points[-1]
        power = max(1.0, math.log(tb / ta) / math.log(nb / na))
        return tb * (n / nb) ** power

    def request_seconds(
        self,
        request: GenerationRequest,
        windows: list[int],
        guided_steps: int | None = None,
        partnered_steps: tuple[int, int] = (0, 0),
    ) -> float:
        """Compute of the whole request alone: in each of its windows (their frames: Engine.windows), every
        person's model calls at every step, and the margin. guided_steps: how many steps run both rows of
        classifier-free guidance (None: all of them); partnered_steps: how many add partner guidance's
        generation call to each interaction call, on two rows and on one (Engine.partnered_steps)."""
        steps, persons = request.steps, request.persons
        guided = steps if guided_steps is None else guided_steps
        if request.mode == "parallel" and persons > 1:
            calls = [(INTERACTION_MODULE, persons - 1)] * persons
        else:
            calls = [(GENERATION_MODULE, 0)] + [(INTERACTION_MODULE, k) for k in range(1, persons)]
        partnered_two, partnered_one = partnered_steps
        seconds = 0.0
        for frames in windows:
            for module, others in calls:
                seconds += self.call_seconds(module, others, frames) * (
                    guided + (steps - guided) * self.one_row.get(module, 1.0)
                )
                if module == INTERACTION_MODULE:
                    seconds += self.call_seconds(GENERATION_MODULE, 0, frames) * (
                        partnered_two + partnered_one * self.one_row.get(GENERATION_MODULE, 1.0)
                    )
        return NUMPY_MARGIN * seconds + PER_PERSON_SECONDS * persons * len(windows)


class TooCostly(Exception):
    """A request that alone needs longer than request_timeout on this server (422)."""


class Lane:
    """One batcher and its cost model. `most_others`: the most conditioning persons its requests have that
    the cost model measures (CostModel.calibrate)."""

    def __init__(
        self,
        name: str,
        engine: Engine,
        denoisers: Denoisers,
        settings: Settings,
        metrics: BatcherMetrics,
        max_batch: int,
        trim_when_idle: bool = False,
        most_others: int = 3,
    ):
        self.name = name
        self.batcher = Batcher(
            engine,
            max_batch,
            settings.max_queue,
            metrics,
            denoisers,
            settings.queue_timeout,
            lane=name,
            trim_when_idle=trim_when_idle,
        )
        self.cost = CostModel.calibrate(engine, denoisers, most_others=most_others)


class Admission:
    """The two lanes behind POST /v1/motions: `submit` estimates, picks the lane or refuses."""

    def __init__(self, engine: Engine, settings: Settings, registry: CollectorRegistry | None = None):
        self.engine, self.settings = engine, settings
        self._admitting = threading.Lock()
        metrics = BatcherMetrics(registry)
        self.light = Lane("light", engine, engine.denoisers, settings, metrics, settings.max_batch)
        heavy = engine.new_denoisers(settings.heavy_threads, memory_arena=False)
        # Only the heavy lane takes the largest requests: a light request is small by definition.
        self.heavy = Lane(
            "heavy",
            engine,
            heavy,
            settings,
            metrics,
            settings.heavy_max_batch,
            trim_when_idle=True,
            most_others=settings.max_persons - 1,
        )

    def start(self) -> Admission:
        self.light.batcher.start(), self.heavy.batcher.start()
        return self

    def stop(self) -> None:
        self.light.batcher.stop(), self.heavy.batcher.stop()

    def in_flight(self) -> int:
        return self.light.batcher.in_flight() + self.heavy.batcher.in_flight()

    def estimate(self, request: GenerationRequest) -> tuple[Lane, float]:
        """The lane the request runs in and its estimated seconds of compute there."""
        step_counts = self.engine.guided_steps(request), self.engine.partnered_steps(request)
        windows = [window.frames for window in self.engine.windows(request)]
        light = self.light.cost.request_seconds(request, windows, *step_counts)
        if light <= self.settings.light_seconds:
            return self.light, light
        return self.heavy, self.heavy.cost.request_seconds(request, windows, *step_counts)

    def submit(self, request: GenerationRequest) -> Ticket:
        """Refuse the request (TooCostly, Busy) or plan it, which embeds its texts in the calling thread,
        and queue it in its lane."""
        lane, seconds = self.estimate(request)
        timeout = self.settings.request_timeout
        if seconds > timeout:
            raise TooCostly(
                f"this request needs about {seconds:.0f} s of computation on this server, more than "
                f"its request_timeout ({timeout:g} s): ask for fewer persons, steps or seconds"
            )
        plan = self.engine.plan(request)  # before the lock: embedding the texts takes a while
        # The backlog, run one after another, bounds the wait: batching only shortens it. Looked at and
        # added to under one lock, so that requests arriving together each see the ones before.
        with self._admitting:
            backlog, queue_timeout = lane.batcher.backlog(), self.settings.queue_timeout
            if backlog + seconds > timeout or backlog > queue_timeout:
                late = max(backlog + seconds - timeout, backlog - queue_timeout)
                raise Busy(
                    f"the server is busy: the {lane.name} requests ahead of this one need about "
                    f"{backlog:.0f} s more and this one about {seconds:.0f} s, past this server's "
                    f"queue_timeout ({queue_timeout:g} s) or request_timeout ({timeout:g} s)",
                    retry_after=max(1, math.ceil(late)),
                )
            return lane.batcher.submit(plan, cost=seconds)
