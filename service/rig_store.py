"""Uploaded rigs (service/formats/user_rig.py), held by their content hash for POST /v1/motions' rig_id.

Two kinds, picked like the job store (the setting job_store): MemoryRigStore, this process's, or, where
the jobs are held in a Redis, RedisRigStore in that same Redis, so a rig uploaded through one replica
serves a motion on any. Either way at most max_rigs are held, each for rig_ttl seconds after its last
upload; past max_rigs the one uploaded longest ago goes. Uploading the same file again (same format and
joint_map) gives the same id and renews it. A rig is the skeleton only (names, parents, rest pose,
mapping), not the file.
"""

from __future__ import annotations

import time
from collections import OrderedDict

from service.formats.user_rig import UserRig
from service.jobs import JobStore

RIG_PREFIX = "freemotion:rig:"
RIG_INDEX = "freemotion:rigs"  # sorted set: rig id -> time of its last upload


class MemoryRigStore:
    def __init__(self, max_rigs: int, ttl: float):
        self.max_rigs, self.ttl = max_rigs, ttl
        self.rigs: OrderedDict[str, tuple[UserRig, float]] = OrderedDict()

    def _drop_expired(self) -> None:
        now = time.time()
        for rig_id in [i for i, (_, at) in self.rigs.items() if now - at > self.ttl]:
            del self.rigs[rig_id]

    async def put(self, rig: UserRig) -> None:
        self._drop_expired()
        self.rigs.pop(rig.id, None)
        self.rigs[rig.id] = (rig, time.time())
        while len(self.rigs) > self.max_rigs:
            self.rigs.popitem(last=False)

    async def get(self, rig_id: str) -> UserRig | None:
        self._drop_expired()
        held = self.rigs.get(rig_id)
        return None if held is None else held[0]


class RedisRigStore:
    """Rigs in the job store's Redis: each a string key with the rig's JSON expiring after ttl, and an index
    of upload times that keeps their number at max_rigs. Redis's errors surface as the job store's
    StoreUnreachable (503 with Retry-After)."""

    def __init__(self, jobs, max_rigs: int, ttl: float):
        self.jobs, self.max_rigs, self.ttl = jobs, max_rigs, ttl

    async def put(self, rig: UserRig) -> None:
        redis, now = self.jobs.redis, time.time()
        with self.jobs.answering():
            async with redis.pipeline(transaction=True) as pipe:
                pipe.set(RIG_PREFIX + rig.id, rig.to_json(), px=int(self.ttl * 1000))
                pipe.zadd(RIG_INDEX, {rig.id: now})
                pipe.zremrangebyscore(RIG_INDEX, "-inf", now - self.ttl)
                await pipe.execute()
            surplus = await redis.zcard(RIG_INDEX) - self.max_rigs
            if surplus > 0:
                oldest = [i.decode() for i in await redis.zrange(RIG_INDEX, 0, surplus - 1)]
                await redis.zrem(RIG_INDEX, *oldest)
                await redis.delete(*(RIG_PREFIX + i for i in oldest))

    async def get(self, rig_id: str) -> UserRig | None:
        with self.jobs.answering():
            text = await self.jobs.redis.get(RIG_PREFIX + rig_id)
        return None if text is None else UserRig.from_json(text)


def rig_store(jobs: JobStore, max_rigs: int, ttl: float):
    """The rig store beside the job store: in its Redis where it has one, else in this process."""
    return RedisRigStore(jobs, max_rigs, ttl) if hasattr(jobs, "redis") else MemoryRigStore(max_rigs, ttl)
