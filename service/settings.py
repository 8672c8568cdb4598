"""Service settings, read from FREEMOTION_* environment variables (pydantic-settings).

    FREEMOTION_BUNDLE          model bundle directory (default: bundle/ at the repository root, the committed one)
    FREEMOTION_MAX_PERSONS     most persons a request may ask for (default 8)
    FREEMOTION_MAX_STEPS       most sampler steps a request may ask for (default 200)
    FREEMOTION_MAX_BODY_BYTES  larger request bodies get 413 (default 256 KiB)
    FREEMOTION_THREADS         onnxruntime intra-op threads per session (default 2, the machine's cores)
    FREEMOTION_SEPARATION      keep the roots of different persons apart (default true)
    FREEMOTION_MAX_BATCH       requests denoised together, their model calls batched each step (default 8; 1: off)
    FREEMOTION_MAX_QUEUE       requests that may wait for a slot; past it 429 with Retry-After (default 32)
    FREEMOTION_REQUEST_TIMEOUT seconds a request may take before 504, its slot freed (default 120)
    FREEMOTION_HOST, FREEMOTION_PORT   where `freemotion serve` listens (its --host/--port win)
"""
from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_BUNDLE = Path(__file__).resolve().parents[1] / "bundle"


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="FREEMOTION_", extra="ignore", frozen=True)

    bundle: Path = DEFAULT_BUNDLE
    max_persons: int = Field(8, ge=1)
    max_steps: int = Field(200, ge=1, le=1000)  # the sampler's schedule has 1000 training steps
    max_body_bytes: int = Field(256 * 1024, ge=1024)
    threads: int = Field(2, ge=1)
    separation: bool = True
    max_batch: int = Field(8, ge=1, le=64)
    max_queue: int = Field(32, ge=0)
    request_timeout: float = Field(120.0, gt=0)
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
