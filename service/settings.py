"""Service settings, read from FREEMOTION_* environment variables (pydantic-settings). Lists are JSON,
e.g. FREEMOTION_CORS_ORIGINS='["https://app.example"]'.

The model and the requests it takes:
    FREEMOTION_BUNDLE          model bundle directory (default: bundle/ at the repository root, the committed one)
    FREEMOTION_MAX_PERSONS     most persons a request may ask for (default 8)
    FREEMOTION_MAX_STEPS       most sampler steps a request may ask for (default 200)
    FREEMOTION_MAX_BODY_BYTES  larger request bodies get 413 (default 256 KiB)
    FREEMOTION_SEPARATION      keep the roots of different persons apart (default true)

Admission and batching (service/admission.py):
    FREEMOTION_THREADS         onnxruntime intra-op threads of the light lane's sessions (default 2, the cores)
    FREEMOTION_HEAVY_THREADS   onnxruntime intra-op threads of the heavy lane's sessions (default 1)
    FREEMOTION_LIGHT_SECONDS   requests whose estimated compute is at most this run in the light lane, the
                               others in the heavy lane, so heavy work never holds light work up (default 2)
    FREEMOTION_MAX_BATCH       requests denoised together in the light lane, their model calls batched (default 8;
                               1: off)
    FREEMOTION_HEAVY_MAX_BATCH the same in the heavy lane (default 1: one heavy request at a time, first come
                               first served, so each finishes when the estimates of those before it say)
    FREEMOTION_MAX_QUEUE       requests that may wait in a lane; past it 429 with Retry-After (default 32)
    FREEMOTION_REQUEST_TIMEOUT seconds a request may take before 504, its slot freed; a request estimated to
                               need longer is refused at once with 422, one that would finish later than it
                               behind the lane's backlog with 503 and Retry-After (default 120)
    FREEMOTION_QUEUE_TIMEOUT   seconds a request may wait for a slot before 503 (default 60)

Access:
    FREEMOTION_API_KEYS        sha256 hex digests of the accepted API keys (`freemotion hash-key`); empty: no
                               keys needed. Keys come as `Authorization: Bearer KEY` or `X-API-Key: KEY`
    FREEMOTION_KEY_MAX_CONCURRENT  motions one key may have in flight; past it 429 (default 4; 0: no limit)
    FREEMOTION_METRICS_NEED_KEY    /metrics asks for a key too (default false; /healthz, /readyz never do)
    FREEMOTION_CORS_ORIGINS    origins browsers may call the API from (default none)
    FREEMOTION_ALLOWED_HOSTS   Host header values answered, a guard against DNS rebinding; "*" any, "*.example.com"
                               a domain's hosts (default the loopback names: localhost, 127.0.0.1, [::1])

Connections (`freemotion serve`):
    FREEMOTION_HOST, FREEMOTION_PORT   where it listens (its --host/--port win)
    FREEMOTION_HEADER_TIMEOUT  seconds a connection may take to send its request headers (default 10)
    FREEMOTION_KEEP_ALIVE      seconds an idle keep-alive connection stays open (default 5)
    FREEMOTION_MAX_CONNECTIONS connections and requests at once; past it 503 (default 256)
    FREEMOTION_DRAIN_TIMEOUT   seconds in-flight requests may take to finish after SIGTERM (default 30)
"""
from __future__ import annotations

import re
from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_BUNDLE = Path(__file__).resolve().parents[1] / "bundle"
LOOPBACK_HOSTS = ["localhost", "127.0.0.1", "[::1]"]


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="FREEMOTION_", extra="ignore", frozen=True)

    bundle: Path = DEFAULT_BUNDLE
    max_persons: int = Field(8, ge=1)
    max_steps: int = Field(200, ge=1, le=1000)  # the sampler's schedule has 1000 training steps
    max_body_bytes: int = Field(256 * 1024, ge=1024)
    separation: bool = True

    threads: int = Field(2, ge=1)
    heavy_threads: int = Field(1, ge=1)
    light_seconds: float = Field(2.0, gt=0)
    max_batch: int = Field(8, ge=1, le=64)
    heavy_max_batch: int = Field(1, ge=1, le=64)
    max_queue: int = Field(32, ge=0)
    request_timeout: float = Field(120.0, gt=0)
    queue_timeout: float = Field(60.0, gt=0)

    api_keys: list[str] = []
    key_max_concurrent: int = Field(4, ge=0)
    metrics_need_key: bool = False
    cors_origins: list[str] = []
    allowed_hosts: list[str] = LOOPBACK_HOSTS

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    header_timeout: float = Field(10.0, gt=0)
    keep_alive: int = Field(5, ge=1)
    max_connections: int = Field(256, ge=1)
    drain_timeout: int = Field(30, ge=0)

    @field_validator("api_keys")
    @classmethod
    def key_digests(cls, keys: list[str]) -> list[str]:
        digests = [key.lower().removeprefix("sha256:") for key in keys]
        for digest in digests:
            if not re.fullmatch(r"[0-9a-f]{64}", digest):
                raise ValueError("api_keys holds sha256 hex digests of the keys, not the keys: "
                                 "`freemotion hash-key KEY` prints one")
        return digests
