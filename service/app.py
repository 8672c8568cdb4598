"""The REST service: `create_app(settings)` builds a FastAPI app whose lifespan loads the engine and
starts admission; the routes are service/routes.py, the request and response schemas service/schemas.py.

    POST /v1/motions       text, person count and joint targets in; JSON, GLB or BVH motion out (with
                           Accept: text/event-stream, progress events first)
    /v1/jobs               the same as a job to poll: POST, GET /v1/jobs/{id}, .../result, DELETE; held in
                           the job store (service/jobs.py: in memory, or in a Redis the replicas share)
    GET  /v1/capabilities  model, fps, limits, skeleton, defaults, formats
    GET  /healthz          liveness;  GET /readyz: 503 until the bundle is loaded
    GET  /metrics          Prometheus text: requests, latency, errors by status code, lanes
    GET  /docs             the OpenAPI contract in Swagger UI, its assets served from this process
    GET  /viewer/          the web viewer (service/static: a form, progress, three.js playback); / redirects

The layers, outside in: RequestGuard (request id, body limit, UTF-8, metrics), the Host guard, CORS, the
HTTP routes (API keys, validation against the schema and the server's limits), admission (cost estimate,
lane, refusal; service/admission.py) and the two lanes' batchers, which see only validated requests.

Errors: every bad input is a 4xx whose message names the field and the rule (422 for a request that
breaks the contract, 400 for a body that is not JSON in UTF-8, 413 for one over max_body_bytes, 415 for
one that is not sent as JSON), and the body is always {"error": {"code", "message", "request_id",
"fields"?}}; an internal failure is a 500 carrying the request id that the log line of its traceback also
carries. Each app has its own metrics registry and keeps its engine in app.state, set by the lifespan:
no module-level state.
"""

from __future__ import annotations

import logging
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import RedirectResponse
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from prometheus_client import CollectorRegistry
from starlette.middleware.cors import CORSMiddleware
from starlette.middleware.trustedhost import TrustedHostMiddleware

from export.bundle import BundleError, Manifest
from service.admission import Admission
from service.engine import Engine
from service.errors import REQUEST_ID_HEADER, install_error_handlers
from service.job_routes import router as job_router
from service.job_store_redis import RedisJobStore
from service.jobs import JobStore, MemoryJobStore, StoreUnreachable
from service.key_slots import KeySlots, MemoryKeySlots, RedisKeySlots
from service.middleware import Metrics, RequestGuard
from service.openapi import openapi_with_limits
from service.rig_routes import router as rig_router
from service.rig_store import rig_store
from service.routes import router
from service.schemas import Limits
from service.settings import MEMORY_STORE, Settings
from service.state import ServiceState

log = logging.getLogger("freemotion.service")
STATIC = Path(__file__).resolve().parent / "static"


def create_app(settings: Settings | None = None, send_request_id: bool = True) -> FastAPI:
    """The app; send_request_id False leaves the X-Request-ID answer header to a proxy in front that sends
    it (Ray Serve's, which passes its id on to the app)."""
    settings = settings or Settings()
    registry = CollectorRegistry()
    metrics = Metrics(registry)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        try:
            engine = Engine(
                settings.bundle,
                threads=settings.threads,
                separation=settings.separation,
                grounding=settings.text_grounding,
                foot_locking=settings.foot_locking,
            )
            state.jobs = await opened_job_store(settings, engine.manifest)
            state.rigs = rig_store(state.jobs, settings.max_rigs, settings.rig_ttl)
            state.key_slots = key_slots(settings, state.jobs)
        except (BundleError, StoreUnreachable) as error:
            log.error("refusing to start: %s", error)
            raise
        state.admission = Admission(engine, settings, registry).start()
        state.engine = engine
        state.limits = Limits.served(engine, settings.max_persons, settings.max_steps, settings.max_duration)
        log.info(
            "serving %s (%d fps, up to %d persons, batches of up to %d requests a lane)",
            settings.bundle,
            engine.fps,
            settings.max_persons,
            settings.max_batch,
        )
        yield
        state.engine = None
        await state.key_slots.close()  # its last releases go through the job store's Redis, still open
        await state.jobs.close()  # before the batchers stop: a shared store fails its jobs, not cancels them
        state.admission.stop()

    app = FastAPIOffline(
        title="FreeMotion",
        version="0.1.0",
        lifespan=lifespan,
        description="Number-free text-to-motion: text, a person count and joint targets in; "
        "motion of every person out as JSON joints, GLB or BVH.",
    )
    # key slots in memory until the lifespan opens the configured ones
    app.state.service = state = ServiceState(
        settings, registry, MemoryKeySlots(settings.key_max_concurrent), send_request_id
    )
    app.add_middleware(
        CORSMiddleware,
        allow_origins=settings.cors_origins,
        allow_methods=["GET", "POST", "DELETE"],
        allow_headers=["Authorization", "X-API-Key", "Content-Type", "Accept", REQUEST_ID_HEADER],
        expose_headers=[REQUEST_ID_HEADER, "Retry-After", "Content-Disposition"],
    )
    app.add_middleware(TrustedHostMiddleware, allowed_hosts=settings.allowed_hosts, www_redirect=False)
    app.add_middleware(
        RequestGuard,
        max_body_bytes=settings.max_body_bytes,
        metrics=metrics,
        body_timeout=settings.body_timeout,
        send_request_id=send_request_id,
        path_limits={"/v1/rigs": max(settings.max_body_bytes, rig_body_bytes(settings.max_rig_bytes))},
    )
    install_error_handlers(app)

    app.include_router(router)
    app.include_router(job_router)
    app.include_router(rig_router)
    app.mount("/viewer", StaticFiles(directory=STATIC, html=True), name="viewer")
    app.add_api_route("/", lambda: RedirectResponse("/viewer/"), include_in_schema=False)
    app.openapi = lambda: openapi_with_limits(app, settings)
    return app


def rig_body_bytes(max_rig_bytes: int) -> int:
    """The largest body of POST /v1/rigs: the file's base64 and room for the rest of the JSON."""
    return 4 * (max_rig_bytes + 2) // 3 + 64 * 1024


async def opened_job_store(settings: Settings, manifest: Manifest) -> JobStore:
    """The job store the settings name: this process's memory, or the Redis at the job_store URL, which
    must answer now (StoreUnreachable otherwise: the server does not start without its jobs)."""
    limits = settings.max_jobs, settings.job_ttl, settings.request_timeout
    if settings.job_store == MEMORY_STORE:
        return MemoryJobStore(*limits, manifest)
    return await RedisJobStore.connect(settings.job_store, *limits, settings.job_lease, manifest)


def key_slots(settings: Settings, jobs: JobStore) -> KeySlots:
    """Each API key's motion slots where the job store is: this process's memory, or the job store's own
    Redis (its client, already answering), so that key_max_concurrent holds across the replicas."""
    if isinstance(jobs, RedisJobStore):
        return RedisKeySlots(jobs.redis, jobs.where, settings.key_max_concurrent, settings.job_lease)
    return MemoryKeySlots(settings.key_max_concurrent)
