"""Each API key's motions in flight, which the setting key_max_concurrent bounds: a request waiting for its
motion, a stream, or an unfinished job each hold one of the key's slots until they end.

In memory (job_store "memory") the count is this server's. With a Redis job store the slots live in that
Redis, so the bound holds across the replicas that share it: under freemotion:key:DIGEST:slots, a sorted
set of slot ids scored by when each lapses, in Redis's own clock. The replica holding a slot renews it
every lease / 4 seconds; the slots of a replica that was killed lapse within job_lease and stop counting.
Taking a slot drops the lapsed ones, counts the rest and adds the new one in one script, so two replicas
taking the key's last slot at once cannot both get it. While that Redis does not answer, each replica
bounds the key's motions on its own, so plain motions go on as they do without the jobs API.
"""

from __future__ import annotations

import asyncio
import logging
import secrets
from abc import ABC, abstractmethod
from collections.abc import Callable
from contextlib import suppress

from redis.asyncio import Redis
from redis.exceptions import RedisError

log = logging.getLogger("freemotion.service")
Release = Callable[[], None]  # gives the slot back: called once, on the event loop

# KEYS: the key's slot set. ARGV: the limit, the lease in ms, the slot id. Returns 1 where the slot was
# taken, 0 where the key holds its limit of slots that have not lapsed.
TAKE = """
local now = redis.call('TIME')
local ms = tonumber(now[1]) * 1000 + math.floor(tonumber(now[2]) / 1000)
redis.call('ZREMRANGEBYSCORE', KEYS[1], '-inf', ms)
if redis.call('ZCARD', KEYS[1]) >= tonumber(ARGV[1]) then return 0 end
redis.call('ZADD', KEYS[1], ms + tonumber(ARGV[2]), ARGV[3])
redis.call('PEXPIRE', KEYS[1], ARGV[2])
return 1
"""
# KEYS: slot sets. ARGV: the lease in ms, then for each key the slot ids as one space-separated string.
RENEW = """
local now = redis.call('TIME')
local lapses = tonumber(now[1]) * 1000 + math.floor(tonumber(now[2]) / 1000) + tonumber(ARGV[1])
for i, key in ipairs(KEYS) do
  for slot in string.gmatch(ARGV[i + 1], '%S+') do redis.call('ZADD', key, lapses, slot) end
  redis.call('PEXPIRE', key, ARGV[1])
end
"""


class KeyAtLimit(Exception):
    """The key already has its limit of motions in flight (answered 429 with Retry-After)."""

    def __init__(self, limit: int):
        super().__init__(
            f"this API key already has {limit} motions in flight (this server's key_max_concurrent); "
            "retry when one is done"
        )


class KeySlots(ABC):
    def __init__(self, limit: int):
        self.limit = limit  # 0: no bound

    @abstractmethod
    async def take(self, digest: str) -> Release:
        """One of the key's slots (KeyAtLimit where it has none left), and the function that gives it back."""

    @abstractmethod
    async def close(self) -> None:
        """Let go of the store; slots still held in a shared one lapse by themselves."""


class MemoryKeySlots(KeySlots):
    def __init__(self, limit: int):
        super().__init__(limit)
        self.in_flight: dict[str, int] = {}  # per key digest, its motions in flight on this server

    async def take(self, digest: str) -> Release:
        if self.in_flight.get(digest, 0) >= self.limit:
            raise KeyAtLimit(self.limit)
        self.in_flight[digest] = self.in_flight.get(digest, 0) + 1

        def release() -> None:
            self.in_flight[digest] -= 1
            if not self.in_flight[digest]:
                del self.in_flight[digest]

        return release

    async def close(self) -> None:
        self.in_flight.clear()


def slot_set(digest: str) -> str:
    return f"freemotion:key:{digest}:slots"


class RedisKeySlots(KeySlots):
    def __init__(self, redis: Redis, where: str, limit: int, lease: float):
        super().__init__(limit)
        self.redis, self.where, self.lease_ms = redis, where, max(1, round(1000 * lease))
        self.take_script, self.renew_script = redis.register_script(TAKE), redis.register_script(RENEW)
        self.held: dict[str, set[str]] = {}  # per key digest, the ids of this replica's slots
        self.alone = MemoryKeySlots(limit)  # the slots taken while the Redis did not answer
        self.pending: set[asyncio.Task] = set()  # releases on their way to Redis
        self.renewer = asyncio.get_running_loop().create_task(self.renew_forever(lease / 4))

    async def take(self, digest: str) -> Release:
        slot = secrets.token_hex(8)
        try:
            taken = await self.take_script(keys=[slot_set(digest)], args=[self.limit, self.lease_ms, slot])
        except RedisError as error:  # plain motions go on without the store: bounded on this replica alone
            log.warning(
                "counting key slots on this replica alone: the job store at %s does not answer (%s)", self.where, error
            )
            return await self.alone.take(digest)
        if not taken:
            raise KeyAtLimit(self.limit)
        self.held.setdefault(digest, set()).add(slot)

        def release() -> None:
            self.held[digest].discard(slot)
            if not self.held[digest]:
                del self.held[digest]
            task = asyncio.get_running_loop().create_task(self.give_back(digest, slot))
            self.pending.add(task)
            task.add_done_callback(self.pending.discard)

        return release

    async def give_back(self, digest: str, slot: str) -> None:
        try:
            await self.redis.zrem(slot_set(digest), slot)
        except RedisError as error:  # the slot lapses within the lease instead
            log.warning("could not give back a key slot in the job store at %s: %s", self.where, error)

    async def renew_forever(self, every: float) -> None:
        while True:
            await asyncio.sleep(every)
            if not self.held:
                continue
            digests = list(self.held)
            try:
                await self.renew_script(
                    keys=[slot_set(d) for d in digests],
                    args=[self.lease_ms, *(" ".join(self.held[d]) for d in digests)],
                )
            except RedisError as error:  # tried again at the next renewal; past the lease the slots lapse
                log.warning("could not renew key slots in the job store at %s: %s", self.where, error)

    async def close(self) -> None:
        self.renewer.cancel()
        with suppress(asyncio.CancelledError):
            await self.renewer
        if self.pending:
            await asyncio.gather(*self.pending, return_exceptions=True)
