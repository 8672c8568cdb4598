"""The service on Ray Serve: the FastAPI app of service/app.py as the ingress deployment, one whole app per
replica, each with its own onnxruntime sessions, admission and step-level batchers, behind Ray's HTTP proxy.

    freemotion serve --ray              a local Ray instance, or the cluster FREEMOTION_RAY_ADDRESS names
    serve run deploy/ray/serve.yaml     the same through Ray's own CLI (`build` is its import path)

From the settings: the replica count, or with ray_max_replicas above ray_min_replicas an autoscaling range
on ray_target_ongoing_requests; `threads`, each replica's CPUs and its light lane's onnxruntime threads;
ray_max_ongoing_requests, the requests Ray hands one replica at once, whose admission then queues,
batches and refuses them as on one box; ray_max_queued_requests, Ray's queue in front of the replicas,
past which Ray answers 429 with Retry-After (its backpressure_config), so that a client meets the same
refusal whichever layer makes it.

Every answer carries X-Replica, the id of the replica that made it. A replica that dies is restarted by
Ray Serve's controller; the requests it held before they sent a byte are sent again to the replicas that
are up, and whatever Ray's proxy answers itself comes in the service's JSON errors (ProxyGuard,
service/ray_proxy.py, in the proxy). Jobs (/v1/jobs) need the shared job store with more than one replica:
job_store, a Redis URL (from FREEMOTION_JOB_STORE where the settings are read: `freemotion serve --ray`'s
environment, or the args of a Serve config file), reaches every replica with the other settings, and any
replica then answers for any job. With the default, each replica's memory, a poll that reaches another
replica gets 404 (a warning at start says so).
"""

from __future__ import annotations

import logging
import os
import signal
import sys

from ray import serve
from ray.serve.config import AutoscalingConfig, BackpressureConfig
from starlette.datastructures import MutableHeaders

from service.app import create_app
from service.settings import MEMORY_STORE, Settings

log = logging.getLogger("freemotion.service")
DEPLOYMENT, APPLICATION = "freemotion", "freemotion"
PROXY_CALLBACK, PROXY_MIDDLEWARES = "RAY_SERVE_HTTP_PROXY_CALLBACK_IMPORT_PATH", "service.ray_proxy:proxy_middlewares"
REPLICA_HEADER = "X-Replica"


class ReplicaHeader:
    """ASGI middleware: every HTTP answer names the replica that made it."""

    def __init__(self, app, replica: str):
        self.app, self.replica = app, replica

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def tagged(message):
            if message["type"] == "http.response.start":
                MutableHeaders(scope=message).append(REPLICA_HEADER, self.replica)
            await send(message)

        await self.app(scope, receive, tagged)


@serve.ingress()
class FreeMotionReplica:
    """One replica: the whole app, built in the replica's process when Ray starts it (its lifespan loads
    the bundle and starts admission there)."""

    def __init__(self, settings: Settings):
        self.settings = settings

    def __serve_build_asgi_app__(self):
        app = create_app(self.settings, send_request_id=False)  # Ray's proxy sends the id it passed on
        app.add_middleware(ReplicaHeader, replica=serve.get_replica_context().replica_id.unique_id)
        return app


def deployment_options(settings: Settings) -> dict:
    if settings.ray_max_replicas == settings.ray_min_replicas:
        scaling = {"num_replicas": settings.ray_min_replicas}
    else:
        scaling = {
            "autoscaling_config": AutoscalingConfig(
                min_replicas=settings.ray_min_replicas,
                max_replicas=settings.ray_max_replicas,
                target_ongoing_requests=settings.ray_target_ongoing_requests,
            )
        }
    return {
        "name": DEPLOYMENT,
        **scaling,
        "ray_actor_options": {"num_cpus": settings.threads},
        "max_ongoing_requests": settings.ray_max_ongoing_requests,
        "max_queued_requests": settings.ray_max_queued_requests,
        "backpressure_config": BackpressureConfig(status_code=429, retry_after_s=settings.ray_retry_after),
        "graceful_shutdown_timeout_s": settings.drain_timeout,
    }


def application(settings: Settings):
    """The Ray Serve application of these settings, to `serve.run`."""
    if settings.ray_max_replicas > 1 and settings.job_store == MEMORY_STORE:
        log.warning(
            "jobs are held in each replica's memory: a poll of /v1/jobs/{id} that reaches another replica "
            "gets 404; set FREEMOTION_JOB_STORE to a Redis URL that every replica reaches"
        )
    return serve.deployment(FreeMotionReplica, **deployment_options(settings)).bind(settings)


def build(args: dict) -> serve.Application:
    """The application builder of `serve run` and Serve config files: the settings from the FREEMOTION_*
    variables, each overridden by an argument of the same name (`serve run service.ray_app:build
    ray_min_replicas=2`)."""
    return application(Settings(**args))


def run(settings: Settings, host: str | None = None, port: int | None = None) -> None:
    """`freemotion serve --ray`: join the cluster (or start a local Ray), start Serve's proxy on host:port
    and run the application until interrupted; then take it down."""
    import ray

    # Read by Serve's proxy when it starts: ProxyGuard (service/ray_proxy.py) runs in front of the replicas.
    os.environ.setdefault(PROXY_CALLBACK, PROXY_MIDDLEWARES)
    ray.init(address=settings.ray_address)
    serve.start(http_options={"host": host or settings.host, "port": port or settings.port})
    # SIGTERM as an exit, so that the finally below drains the replicas and takes the Ray it started down:
    # Ray's own handler (installed by ray.init, hence this after it) aborted, and its agents outlived it.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    try:
        serve.run(application(settings), name=APPLICATION, route_prefix="/", blocking=True)
    finally:
        serve.shutdown()
        ray.shutdown()
