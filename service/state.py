"""What the routes share, typed: one ServiceState per app, at app.state.service. create_app sets what
needs no bundle (settings, metrics registry, key slots in memory); the lifespan adds the engine and what
is built on it (admission, limits, the job and rig stores, the configured key slots) and clears the
engine at shutdown, so that /readyz and the routes see a server that is not serving."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from fastapi import Request

if TYPE_CHECKING:
    from prometheus_client import CollectorRegistry

    from service.admission import Admission
    from service.engine import Engine
    from service.jobs import JobStore
    from service.key_slots import KeySlots
    from service.rig_store import MemoryRigStore, RedisRigStore
    from service.schemas import Limits
    from service.settings import Settings


@dataclass
class ServiceState:
    settings: Settings
    registry: CollectorRegistry
    key_slots: KeySlots
    send_request_id: bool = True  # False behind a proxy that sends X-Request-ID itself (Ray Serve's)
    engine: Engine | None = None  # None until the bundle is loaded, and again at shutdown
    admission: Admission | None = None
    limits: Limits | None = None
    jobs: JobStore | None = None
    rigs: MemoryRigStore | RedisRigStore | None = None


def state_of(request: Request) -> ServiceState:
    return request.app.state.service
