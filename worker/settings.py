"""Runtime settings of the service and its workers: the one place the environment is read.

Every field can be set with an environment variable ``C2R3D_<FIELD>`` (e.g. ``C2R3D_DATABASE_URL``).
``get_settings()`` is cached so every layer sees the same object; tests build their own
``Settings(...)`` and pass it down (or override the FastAPI dependency).
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Service, worker and broker configuration (env prefix ``C2R3D_``)."""

    model_config = SettingsConfigDict(env_prefix="C2R3D_", extra="forbid")

    data_dir: Path = Path("c2r3d-data")
    """root of everything the service keeps on disk: SQLite DB, artifacts, uploads, embedded broker"""
    database_url: str | None = None
    """SQLAlchemy URL of the job store; default ``sqlite:///<data_dir>/jobs.sqlite3``"""
    database_auto_migrate: bool = True
    """at start-up the API and workers upgrade the job store's schema to the newest migration;
    false: they refuse to start on an older schema (run ``c2r3d db upgrade`` first)"""
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    """the API's, the workers' and ``c2r3d serve``'s log level"""
    log_format: Literal["text", "json"] = "text"
    """``text`` lines, or one JSON object per line (time, level, logger, message, exception) for a
    log collector"""
    broker_url: str = "redis://127.0.0.1:6379/0"
    """Celery broker (Redis or RabbitMQ); ``c2r3d serve`` replaces it with its embedded broker"""
    artifact_root: Path | None = None
    """local artifact store root; default ``<data_dir>/artifacts`` (with S3: its download cache and upload staging)"""
    artifact_url: str | None = None
    """``s3://bucket/prefix`` selects the S3-compatible store (``worker/artifacts_s3.py``); unset: local"""
    s3_endpoint_url: str | None = None
    """endpoint of a non-AWS S3 server (MinIO, Ceph RGW, ...); credentials from boto3's standard chain"""
    s3_region: str | None = None
    """S3 region (boto3's default when unset)"""

    staging_max_age_seconds: float = 3600.0
    """at API start, request-body staging files (``<data_dir>/incoming``) idle this long are deleted
    (left by an API process killed mid-upload; a live upload keeps its file's mtime fresh)"""
    max_upload_bytes: int = 2 * 1024**3
    """largest request body accepted by ``POST /reconstruct`` and ``/batches`` (413 beyond it)"""
    max_part_bytes: int = 256 * 1024**2
    """largest part of a resumable upload"""
    max_resumable_bytes: int = 64 * 1024**3
    """largest file assembled by a resumable upload"""
    upload_expiry_seconds: float = 7 * 24 * 3600.0
    """an open (never committed) resumable upload older than this is deleted with its parts, at API
    start and whenever a tenant creates an upload"""
    max_open_uploads: int = 100
    """open resumable uploads a tenant may hold at once (429 ``too_many_open_uploads`` beyond)"""
    max_decoded_bytes: int = 512 * 1024**2
    """compressed inputs (NPZ, PCD binary_compressed, LAZ, E57, a GLB's accessors) whose declared decoded size exceeds this
    are refused before anything is allocated, in the API's pre-flight and in the worker"""
    parse_check_max_bytes: int = 256 * 1024**2
    """inputs up to this size are fully parsed before the 202; larger ones only have their header checked"""
    parse_check_concurrency: int = 2
    """full parses one API process runs at once (each holds the decoded cloud: the API's memory
    is about this many times the largest parse); further requests wait for a slot"""
    parse_check_wait_seconds: float = 20.0
    """how long a request waits for a parse slot before it is answered 503 ``server_busy`` with
    ``Retry-After`` (nothing stored; send it again)"""
    body_idle_timeout_seconds: float = 30.0
    """a request body that sends nothing for this long is answered 408 and its connection closed"""
    body_min_bytes_per_second: float = 1024.0
    """a body slower than this on average, once it has streamed ``body_idle_timeout_seconds``, is answered
    408 (a slowloris client trickling a byte every few seconds never trips the idle timeout)"""
    min_free_disk_bytes: int = 256 * 1024**2
    """uploads are refused with 507 when the disk under ``data_dir`` would keep less free (checked as bytes
    arrive), leaving room for the job store and the workers' artifacts"""

    lease_seconds: float = 60.0
    """how long a worker's claim on a job lives without renewal"""
    max_attempts: int = 3
    """deliveries of one job before the reaper fails it (poison-task guard)"""
    reaper_interval_seconds: float = 15.0
    """how often each worker process looks for expired leases"""
    requeue_queued_after_seconds: float = 600.0
    """a job still queued this long after its task was sent gets its task sent again (the window
    doubles with each re-send, up to 8x; ``worker.jobs.resend_window``)"""
    reaper_max_resends_per_pass: int = 100
    """queued jobs one reaper pass re-sends at most (oldest first), so a large backlog does not
    flood the broker with duplicates"""
    task_time_limit: int = 3600
    """hard Celery time limit of one reconstruction (seconds)"""
    visibility_timeout: int = 4000
    """Redis visibility timeout; must exceed ``task_time_limit`` or running tasks are delivered twice"""
    gpu_queue: str = "gpu"
    """queue of reconstruction tasks"""
    cpu_queue: str = "cpu"
    """queue of webhook deliveries, served by the webhook pool only (``python -m worker webhooks``,
    or the child pool of a worker of role ``all``), never by a reconstruction slot"""

    device: str = "cpu"
    """torch device of learned methods on this worker (``cuda`` on GPU workers)"""
    worker_concurrency: int = 1
    """reconstructions run at once per worker (one per GPU)"""
    worker_memory_bytes: int = 8 * 1024**3
    """memory a worker may use for one job; the pre-flight estimate refuses jobs above it"""
    stage_cache_min_seconds: float = 5.0
    """a load (parse) or reconstruct stage that took longer keeps its output, so a retried attempt
    skips it (``worker/stages.py``); quicker stages are redone"""
    max_points: int = 5_000_000
    """points read from a scan (the reader subsamples beyond it); with a crop/roi, the points kept
    inside the region (after ``region_read_max_points``)"""
    region_read_max_points: int = 50_000_000
    """points read from a scan whose job sets a crop/roi, before the region is applied (the reader
    subsamples beyond it, buffering at most about 4x this many rows while it does): a crop sees the
    scan's own density up to this size, as the CLI's does, and the load's memory stays bounded"""

    api_keys_required: bool | None = None
    """None: keys needed unless the client is on loopback and no key exists; True/False forces it"""
    local_tenant: str = "local"
    """tenant of unauthenticated loopback requests"""
    loopback_hosts: list[str] = ["localhost", "127.0.0.1", "::1"]
    """Host header names (without port) that key-less loopback access answers: a web page that
    rebinds its own domain to 127.0.0.1 still sends its domain, and is refused 403"""
    cors_origins: list[str] = []
    """origins allowed to call the API from a browser (CORS); empty: none, the web page of
    ``/`` is same-origin and needs none"""
    rate_limit_per_minute: int = 120
    """submissions (POSTs) per tenant per minute, per API process"""
    poll_rate_per_second: float = 20.0
    """job and batch reads (GET) per tenant per second, per API process, sustained; 429 beyond it"""
    poll_burst: int = 200
    """job and batch reads a tenant may make at once before ``poll_rate_per_second`` applies"""
    bad_keys_per_minute: int = 30
    """unknown API keys one client address may present per minute, per API process; 429 beyond it"""
    max_active_jobs_per_tenant: int = 100
    """queued + running jobs a tenant may hold; 429 beyond it"""

    metrics_token: str | None = None
    """bearer token ``GET /metrics`` requires from every client (the operator's scraper: the
    figures cover every tenant's jobs, and a tenant's API key does not open them); unset: only a
    client that key-less access admits (loopback, no key created yet, or ``api_keys_required``
    false) may read them"""

    webhook_secret: str | None = None
    """HMAC-SHA256 key of webhook signatures; unset: the deployment sends no webhooks and a job that
    asks for one is refused (422 ``webhooks_not_configured``), so that no receiver ever trusts a
    signature made with a key everyone knows"""
    webhook_allow_private: bool = False
    """allow callbacks to loopback, private and link-local addresses"""
    webhook_allowed_networks: list[str] = []
    """CIDRs callbacks may reach even though they are not public (e.g. ``["127.0.0.2/32"]`` in tests, an
    internal receiver's subnet); narrower than ``webhook_allow_private``"""
    webhook_max_attempts: int = 6
    """deliveries of one webhook before giving up"""
    webhook_backoff_seconds: float = 2.0
    """first retry delay; doubles each retry"""
    webhook_timeout_seconds: float = 10.0
    """deadline of one webhook delivery in all: connect, send, the status line, headers and body"""
    webhook_concurrency: int = 4
    """webhook deliveries at once (processes of the webhook pool)"""

    require_weights: bool = False
    """``/readyz`` fails when a learned method's weights are unavailable"""

    @model_validator(mode="after")
    def _check(self) -> Settings:
        if self.visibility_timeout <= self.task_time_limit:
            raise ValueError("visibility_timeout must exceed task_time_limit (celery/celery#5935)")
        return self

    @property
    def resolved_database_url(self) -> str:
        """``database_url``, or the SQLite file ``jobs.sqlite3`` in ``data_dir`` when it is unset."""
        return self.database_url or f"sqlite:///{(self.data_dir / 'jobs.sqlite3').resolve()}"

    @property
    def resolved_artifact_root(self) -> Path:
        """``artifact_root``, or ``artifacts`` in ``data_dir`` when it is unset; an absolute path."""
        return (self.artifact_root or self.data_dir / "artifacts").resolve()


@lru_cache
def get_settings() -> Settings:
    """The process's settings, read once from the environment."""
    return Settings()


def settings_env(settings: Settings) -> dict[str, str]:
    """The settings as ``C2R3D_*`` variables, so a child process rebuilds the same object."""
    env = {}
    for name, value in settings.model_dump(mode="json").items():
        if value is None:
            continue
        text = (
            json.dumps(value)
            if isinstance(value, (dict, list))
            else str(value).lower()
            if isinstance(value, bool)
            else str(value)
        )
        env[f"C2R3D_{name.upper()}"] = text
    return env
