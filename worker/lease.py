"""The lease of one claimed attempt: a forked heartbeat renews it while the pipeline computes,
and the progress callback records progress and stops the attempt at a stage boundary when the
job was cancelled or the lease lost.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time

from worker import jobs
from worker.db import session_scope
from worker.errors import JobCancelled, LeaseLost
from worker.settings import Settings

#: stage name -> (start, end) of the job's overall progress; unknown stages keep the last value
STAGE_SPAN: dict[str, tuple[float, float]] = {
    "load": (0.0, 0.05),
    "subsample": (0.05, 0.07),
    "validate": (0.07, 0.08),
    "clean": (0.08, 0.12),
    "normalise": (0.12, 0.13),
    "normals": (0.13, 0.25),
    "complete": (0.25, 0.35),
    "reconstruct": (0.35, 0.85),
    "denormalise": (0.85, 0.86),
    "metrics": (0.86, 0.96),
    "write": (0.96, 1.0),
}


def _heartbeat_main(fd: int, url: str, job_id: str, owner: str, lease_seconds: float, parent: int) -> None:
    """Body of the forked heartbeat process: renew until told to stop, the parent dies, or the lease is lost.

    Writes ``C`` to ``fd`` when the job's cancel flag is seen and ``L`` when the lease is lost.
    """
    from worker import db

    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    db.reset_after_fork()  # never touch the parent's pooled connections
    interval = max(0.2, lease_seconds / 3)
    while True:
        time.sleep(interval)
        if os.getppid() != parent:  # the worker died: let the lease expire so the reaper recovers the job
            return
        try:
            with session_scope(url) as session:
                if jobs.renew_lease(session, job_id, owner, lease_seconds):
                    os.write(fd, b"C")
        except LeaseLost:
            os.write(fd, b"L")
            return
        except Exception:  # a database hiccup: try again next beat (the lease has slack for two misses)
            continue


class Lease:
    """Heartbeat + progress writer for one claimed attempt.

    The heartbeat runs in a forked process, not a thread: the pipeline's native calls (Open3D's
    Poisson, normal estimation) hold the GIL for seconds to minutes, and a starved heartbeat
    thread would let a healthy job's lease expire and be run twice.
    """

    def __init__(self, job_id: str, owner: str, settings: Settings):
        self.job_id, self.owner, self.settings = job_id, owner, settings
        self.url = settings.resolved_database_url
        self.lost = False
        self.cancelled = False
        self.stage, self.progress = "starting", 0.0
        self._last_write = 0.0
        self._pid: int | None = None
        self._fd: int | None = None

    def start(self) -> None:
        """Fork the heartbeat child, which renews the lease every third of ``lease_seconds`` and
        reports a cancel flag or a lost lease back through a pipe (read by ``check``).
        """
        read_fd, write_fd = os.pipe()
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:  # the heartbeat child
            os.close(read_fd)
            try:
                _heartbeat_main(
                    write_fd, self.url, self.job_id, self.owner, self.settings.lease_seconds, parent
                )
            finally:
                os._exit(0)
        os.close(write_fd)
        os.set_blocking(read_fd, False)
        self._pid, self._fd = pid, read_fd

    def stop(self) -> None:
        """Stop and reap the heartbeat child and close its pipe; safe to call twice."""
        if self._pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self._pid, signal.SIGTERM)
            with contextlib.suppress(ChildProcessError):
                os.waitpid(self._pid, 0)
            self._pid = None
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def _poll(self) -> None:
        if self._fd is None:
            return
        try:
            flags = os.read(self._fd, 64)
        except BlockingIOError:
            return
        self.cancelled = self.cancelled or b"C" in flags
        self.lost = self.lost or b"L" in flags

    def _renew(self, stage: str | None = None, progress: float | None = None) -> None:
        try:
            with session_scope(self.url) as session:
                if jobs.renew_lease(
                    session,
                    self.job_id,
                    self.owner,
                    self.settings.lease_seconds,
                    stage=stage,
                    progress=progress,
                ):
                    self.cancelled = True
        except LeaseLost:
            self.lost = True

    def check(self) -> None:
        """Raises ``LeaseLost`` when the lease is no longer this attempt's and ``JobCancelled`` when the
        client cancelled the job: called at stage boundaries, where the attempt can stop cleanly.
        """
        self._poll()
        if self.lost:
            raise LeaseLost(f"lease on job {self.job_id} lost")
        if self.cancelled:
            raise JobCancelled("cancelled by the client")

    def __call__(self, stage: str, fraction: float) -> None:
        """The pipeline's ProgressFn: record progress, stop at a boundary if cancelled or lease lost."""
        start, end = STAGE_SPAN.get(stage, (self.progress, self.progress))
        overall = max(self.progress, start + (end - start) * min(max(fraction, 0.0), 1.0))
        changed = stage != self.stage
        self.stage, self.progress = stage, overall
        now = time.monotonic()
        if changed or fraction >= 1.0 or now - self._last_write > 0.5:
            self._last_write = now
            self._renew(stage=stage, progress=round(overall, 4))
        self.check()
