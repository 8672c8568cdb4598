"""Service settings, read from FREEMOTION_* environment variables (pydantic-settings). Lists are JSON,
e.g. FREEMOTION_CORS_ORIGINS='["https://app.example"]'. Each field's description is the documentation:
`settings_table()` renders them, and docs/settings.md is that table (a test keeps the two equal).
"""

from __future__ import annotations

import re
from pathlib import Path

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict
from redis.connection import parse_url

from service.schemas import DEFAULT_MAX_DURATION, MIN_SEGMENT

DEFAULT_BUNDLE = Path(__file__).resolve().parents[1] / "bundle"
LOOPBACK_HOSTS = ["localhost", "127.0.0.1", "[::1]"]
MEMORY_STORE = "memory"


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="FREEMOTION_", extra="ignore", frozen=True)

    bundle: Path = Field(DEFAULT_BUNDLE, description="model bundle directory")
    max_persons: int = Field(8, ge=1, description="most persons a request may ask for")
    max_steps: int = Field(
        200,
        ge=1,
        le=1000,  # the sampler's schedule has 1000 training steps
        description="most sampler steps a request may ask for",
    )
    max_duration: float = Field(
        DEFAULT_MAX_DURATION,
        ge=MIN_SEGMENT,
        description=(
            "most seconds a request may last (a long text or a timeline of segments; past the model's window it is "
            "made in overlapping windows, its cost growing with their number)"
        ),
    )
    max_body_bytes: int = Field(256 * 1024, ge=1024, description="larger request bodies get 413")
    separation: bool = Field(True, description="keep the pelvises of different persons apart")
    foot_locking: bool = Field(
        True,
        description=(
            "plant each person's feet where the model's own foot-contact channels say they stand, so a standing foot "
            "does not slide (model/foot_locking.py; bone lengths kept, targets still reached); false leaves the feet "
            "as the model made them"
        ),
    )
    text_grounding: bool = Field(
        True,
        description=(
            "condition on the bundle's training texts nearest each request text, where the bundle has a text bank "
            "(a wording the model never saw then still gets its motion); false conditions on the texts' own "
            "embeddings"
        ),
    )

    workers: int = Field(
        1,
        ge=1,
        description=(
            "server processes of `freemotion serve` on one socket, each with its own engine, lanes and batchers; "
            "more than 1 needs job_store a Redis URL, so that every worker answers for every job and rig"
        ),
    )
    threads: int = Field(
        2,
        ge=1,
        description=(
            "onnxruntime intra-op threads of the light lane's interaction-module calls and generation batches "
            "of 8 rows or more (thinner calls and the text encoder run on one)"
        ),
    )
    heavy_threads: int = Field(1, ge=1, description="the same, of the heavy lane")
    light_seconds: float = Field(
        2.0,
        gt=0,
        description=(
            "requests whose estimated compute is at most this many seconds run in the light lane, the others in "
            "the heavy lane, so heavy work never holds light work up"
        ),
    )
    max_batch: int = Field(
        16,
        ge=1,
        le=64,
        description=("requests denoised together in the light lane, their model calls batched (1: off)"),
    )
    heavy_max_batch: int = Field(
        1,
        ge=1,
        le=64,
        description=(
            "the same in the heavy lane (1: one heavy request at a time, first come first served, so each "
            "finishes when the estimates of those before it say)"
        ),
    )
    max_queue: int = Field(32, ge=0, description="requests that may wait in a lane; past it 429 with Retry-After")
    request_timeout: float = Field(
        120.0,
        gt=0,
        description=(
            "seconds a request may take before 504, its slot freed; a request estimated to need longer is refused "
            "at once with 422, one that would finish later than it behind the lane's backlog with 503 and "
            "Retry-After"
        ),
    )
    queue_timeout: float = Field(60.0, gt=0, description="seconds a request may wait for a slot before 503")

    job_store: str = Field(
        MEMORY_STORE,
        description=(
            "where jobs are held: `memory`, in this process (a poll must reach the replica that made the job, and a "
            "restart loses them), or a Redis URL, `redis://host:6379/0` (`rediss://` with TLS), that replicas share: "
            "any replica answers for any job, and finished jobs outlive a restart. The Redis must answer at start-up, "
            "or the server does not start"
        ),
    )
    max_jobs: int = Field(
        256,
        ge=1,
        description=(
            "jobs held at once (POST /v1/jobs and progress streams), queued, running or finished, by this server or, "
            "with a Redis job store, by all that share it; when full a finished one is dropped (the key's own oldest, "
            "or one of a key past its even share), and with none that may go a new job gets 429"
        ),
    )
    job_ttl: float = Field(600.0, gt=0, description="seconds a finished job's result is kept for GET /v1/jobs/{id}")
    job_lease: float = Field(
        10.0,
        ge=1.0,
        description=(
            "with a Redis job store: seconds a running job's lease lasts. The server running it renews it with each "
            "write of its progress (every job_lease / 4 s, at most 0.5 s); a job whose lease lapsed (its server "
            "was killed) reads as failed with 503, to be sent again"
        ),
    )

    max_rig_bytes: int = Field(
        16 * 1024 * 1024,
        ge=1024,
        description=(
            "largest rig file POST /v1/rigs takes (the GLB or BVH, before base64; its request body may be 4/3 of "
            "this and a little more, whatever max_body_bytes says); larger ones get 413"
        ),
    )
    max_rigs: int = Field(
        64,
        ge=1,
        description=(
            "uploaded rigs held at once, in this process or, with a Redis job store, in that Redis; past it the "
            "rig uploaded longest ago is dropped"
        ),
    )
    rig_ttl: float = Field(
        86400.0,
        gt=0,
        description=(
            "seconds an uploaded rig is kept after its last upload; a motion naming a rig_id past it gets 422 "
            "(upload it again: the same file has the same id)"
        ),
    )

    api_keys: list[str] = Field(
        [],
        description=(
            "sha256 hex digests of the accepted API keys (`freemotion hash-key`); empty: no keys needed. Keys come "
            "as `Authorization: Bearer KEY` or `X-API-Key: KEY`"
        ),
    )
    key_max_concurrent: int = Field(
        4,
        ge=0,
        description=(
            "motions one key may have in flight, on this server or, with a Redis job store, on all that share it (a "
            "killed server's slots lapse within job_lease); past it 429 (0: none)"
        ),
    )
    metrics_need_key: bool = Field(False, description="/metrics asks for a key too (/healthz, /readyz never do)")
    cors_origins: list[str] = Field([], description="origins browsers may call the API from")
    allowed_hosts: list[str] = Field(
        LOOPBACK_HOSTS,
        description=(
            'Host header values answered, a guard against DNS rebinding; "*" any, "*.example.com" a domain\'s hosts'
        ),
    )

    host: str = Field("127.0.0.1", description="where `freemotion serve` listens (its --host wins)")
    port: int = Field(8000, ge=1, le=65535, description="the port it listens on (its --port wins)")
    header_timeout: float = Field(10.0, gt=0, description="seconds a connection may take to send its request headers")
    body_timeout: float = Field(
        10.0,
        gt=0,
        description=(
            "seconds a request body may take to arrive once its headers have; past it 408, and the connection closes"
        ),
    )
    keep_alive: int = Field(5, ge=1, description="seconds an idle keep-alive connection stays open")
    max_connections: int = Field(256, ge=1, description="connections and requests at once; past it 503")
    drain_timeout: int = Field(30, ge=0, description="seconds in-flight requests may take to finish after SIGTERM")

    ray_address: str | None = Field(
        None,
        description=(
            'the Ray cluster `freemotion serve --ray` joins ("auto": the one this node belongs to, or a ray:// '
            "address); none: a local Ray instance on this machine"
        ),
    )
    ray_min_replicas: int = Field(
        1, ge=1, description=("replicas of the service under Ray Serve, each with its own model sessions and batcher")
    )
    ray_max_replicas: int = Field(
        1, ge=1, description=("more than ray_min_replicas: Ray Serve autoscales between the two on ongoing requests")
    )
    ray_target_ongoing_requests: float = Field(
        4.0,
        gt=0,
        description=(
            "the ongoing requests a replica should have; the autoscaler adds replicas above it and removes them below"
        ),
    )
    ray_max_ongoing_requests: int = Field(
        16, ge=1, description=("requests Ray Serve sends one replica at once; the rest wait in Ray's queue")
    )
    ray_max_queued_requests: int = Field(
        64, ge=1, description=("requests that may wait in Ray's queue for a replica; past it 429 with Retry-After")
    )
    ray_retry_after: float = Field(1.0, gt=0, description="the Retry-After seconds of Ray's 429")

    @field_validator("api_keys")
    @classmethod
    def key_digests(cls, keys: list[str]) -> list[str]:
        digests = [key.lower().removeprefix("sha256:") for key in keys]
        for digest in digests:
            if not re.fullmatch(r"[0-9a-f]{64}", digest):
                raise ValueError(
                    "api_keys holds sha256 hex digests of the keys, not the keys: `freemotion hash-key KEY` prints one"
                )
        return digests

    @field_validator("job_store")
    @classmethod
    def job_store_url(cls, value: str) -> str:
        if value != MEMORY_STORE:
            try:
                parse_url(value)
            except ValueError as error:
                raise ValueError(
                    f'job_store is "{MEMORY_STORE}" or a Redis URL such as redis://host:6379/0 ({error})'
                ) from None
        return value

    @model_validator(mode="after")
    def replica_range(self) -> Settings:
        if self.ray_max_replicas < self.ray_min_replicas:
            raise ValueError(
                f"ray_max_replicas ({self.ray_max_replicas}) is below ray_min_replicas ({self.ray_min_replicas})"
            )
        return self


SETTING_GROUPS = {
    "The model and the requests it takes": [
        "bundle",
        "max_persons",
        "max_steps",
        "max_duration",
        "max_body_bytes",
        "separation",
        "foot_locking",
        "text_grounding",
    ],
    "Admission and batching (service/admission.py)": [
        "workers",
        "threads",
        "heavy_threads",
        "light_seconds",
        "max_batch",
        "heavy_max_batch",
        "max_queue",
        "request_timeout",
        "queue_timeout",
    ],
    "Jobs (service/jobs.py, service/job_store_redis.py)": ["job_store", "max_jobs", "job_ttl", "job_lease"],
    "Rigs (service/rig_store.py)": ["max_rig_bytes", "max_rigs", "rig_ttl"],
    "Access": ["api_keys", "key_max_concurrent", "metrics_need_key", "cors_origins", "allowed_hosts"],
    "Connections (`freemotion serve`)": [
        "host",
        "port",
        "header_timeout",
        "body_timeout",
        "keep_alive",
        "max_connections",
        "drain_timeout",
    ],
    "Ray Serve (`freemotion serve --ray`, service/ray_app.py; threads is each replica's CPUs)": [
        "ray_address",
        "ray_min_replicas",
        "ray_max_replicas",
        "ray_target_ongoing_requests",
        "ray_max_ongoing_requests",
        "ray_max_queued_requests",
        "ray_retry_after",
    ],
}


def settings_table() -> str:
    """Markdown tables of every setting, its environment variable, default and description, by group."""
    fields = Settings.model_fields
    missing = set(fields) - {name for names in SETTING_GROUPS.values() for name in names}
    if missing:
        raise ValueError(f"settings in no group: {', '.join(sorted(missing))}")
    parts = []
    for group, names in SETTING_GROUPS.items():
        rows = [
            f"| `FREEMOTION_{name.upper()}` | {shown_default(fields[name].default)} | {fields[name].description} |"
            for name in names
        ]
        parts.append(f"## {group}\n\n| variable | default | meaning |\n|---|---|---|\n" + "\n".join(rows))
    return "\n\n".join(parts) + "\n"


def shown_default(value) -> str:
    if isinstance(value, Path):  # the committed bundle, wherever the checkout is
        return f"`{value.name}/` beside the source"
    if isinstance(value, list):
        return ", ".join(f"`{item}`" for item in value) if value else "none"
    return f"`{str(value).lower() if isinstance(value, bool) else value}`"
