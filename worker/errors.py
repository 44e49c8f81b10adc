"""Domain errors of the job store, the submission path and the API's gatekeeping.

All derive from ``models.errors.C2R3DError`` (stable ``code``, ``message``, ``details``) so that
``service/errors.py`` maps every one of them to an HTTP status in one table.
"""

from __future__ import annotations

import errno

from models.errors import C2R3DError

#: errnos of a full disk, an exhausted quota or a read-only file system: the deployment's storage
#: refused a write (the API answers 507, a worker hands its job back for a retry)
STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS})


class JobNotFound(C2R3DError):
    """No such job for this tenant (another tenant's job is reported the same way)."""

    code = "job_not_found"

    def __init__(self, job_id: str):
        super().__init__(f"no job {job_id!r}", details={"job_id": job_id})


class BatchNotFound(C2R3DError):
    """No such batch for this tenant (another tenant's batch is reported the same way)."""

    code = "batch_not_found"

    def __init__(self, batch_id: str):
        super().__init__(f"no batch {batch_id!r}", details={"batch_id": batch_id})


class UploadNotFound(C2R3DError):
    """No such upload for this tenant (another tenant's upload is reported the same way)."""

    code = "upload_not_found"

    def __init__(self, upload_id: str):
        super().__init__(f"no upload {upload_id!r}", details={"upload_id": upload_id})


class ArtifactNotFound(C2R3DError):
    """The job has no artifact of that name (or the name is unsafe); ``details`` lists the names it has."""

    code = "artifact_not_found"

    def __init__(self, job_id: str, name: str, available: list[str]):
        super().__init__(
            f"job {job_id!r} has no artifact {name!r}",
            details={"job_id": job_id, "name": name, "available": sorted(available)},
        )


class RangeNotSatisfiable(C2R3DError):
    """A ``Range`` request starts at or beyond the end of the artifact (HTTP 416)."""

    code = "range_not_satisfiable"

    def __init__(self, name: str, size: int):
        super().__init__(
            f"the Range lies outside {name!r} ({size} bytes)", details={"name": name, "size": size}
        )
        self.size = size


class JobNotReady(C2R3DError):
    """The job has not succeeded, so it has no artifacts yet."""

    code = "job_not_ready"

    def __init__(self, job_id: str, status: str):
        super().__init__(f"job {job_id!r} is {status}", details={"job_id": job_id, "status": status})


class JobStateConflict(C2R3DError):
    """The requested transition is not allowed from the job's current state."""

    code = "job_state_conflict"

    def __init__(self, job_id: str, status: str, action: str):
        super().__init__(
            f"cannot {action} job {job_id!r}: it is {status}",
            details={"job_id": job_id, "status": status, "action": action},
        )


class UploadStateConflict(C2R3DError):
    """The upload is in the wrong state for the call: no longer open, not yet committed
    (``upload_not_committed``), missing parts or bytes (``upload_incomplete``), still the input of
    a job (``upload_in_use``), or changed by a racing commit or delete (``upload_changed``).
    """

    code = "upload_state_conflict"


class IdempotencyConflict(C2R3DError):
    """The Idempotency-Key was used before with a different request body."""

    code = "idempotency_conflict"

    def __init__(self, key: str):
        super().__init__(
            f"Idempotency-Key {key!r} was already used with a different request", details={"key": key}
        )


class ExceedsCapacity(C2R3DError):
    """The pre-flight estimate says the job cannot fit a worker."""

    code = "exceeds_worker_capacity"


class RateLimited(C2R3DError):
    """Too many requests or too many active jobs for the tenant; ``retry_after`` in seconds."""

    code = "rate_limited"

    def __init__(self, message: str, retry_after: int, *, code: str | None = None):
        super().__init__(message, code=code, details={"retry_after": retry_after})
        self.retry_after = retry_after


class ServerBusy(C2R3DError):
    """The API's budget for work done before the 202 (full parses of uploads) is in use; the
    request stored nothing and can be sent again after ``retry_after`` seconds.
    """

    code = "server_busy"

    def __init__(self, message: str, retry_after: int):
        super().__init__(message, details={"retry_after": retry_after})
        self.retry_after = retry_after


class Unauthorized(C2R3DError):
    """No API key where one is required, or a key that is unknown or revoked."""

    code = "unauthorized"


class HostNotAllowed(C2R3DError):
    """A key-less loopback request named a host other than a loopback one (DNS rebinding)."""

    code = "host_not_allowed"

    def __init__(self, host: str, allowed: list[str]):
        super().__init__(
            f"Host {host!r} is not a loopback name; key-less access answers only "
            f"{', '.join(allowed)} (create an API key, or set C2R3D_LOOPBACK_HOSTS)",
            details={"host": host, "allowed": list(allowed)},
        )


class ExceedsDeclaredSize(C2R3DError):
    """The parts of a resumable upload would add up to more than its declared size."""

    code = "exceeds_declared_size"

    def __init__(self, upload_id: str, declared: int, would_hold: int):
        super().__init__(
            f"upload {upload_id} was declared {declared} bytes; with this part it would hold {would_hold}",
            details={"upload_id": upload_id, "declared_bytes": declared, "would_hold_bytes": would_hold},
        )


class UploadTooLarge(C2R3DError):
    """A request body, or a resumable upload's declared size, over its byte limit."""

    code = "upload_too_large"

    def __init__(self, limit: int):
        super().__init__(f"request body exceeds {limit} bytes", details={"limit_bytes": limit})


class NotReady(C2R3DError):
    """A dependency (database, broker, storage) is down."""

    code = "not_ready"


class LeaseLost(C2R3DError):
    """This worker no longer holds the job's lease (expired and re-claimed, cancelled away, deleted)."""

    code = "lease_lost"


class JobCancelled(C2R3DError):
    """Raised inside the runner at a stage boundary when the job's cancel flag is set."""

    code = "cancelled"
