"""Child processes that live exactly as long as their parent: started in their own process group,
signalled when the parent dies (even by SIGKILL), restarted with backoff if they exit early.

``c2r3d serve`` keeps its worker this way, and a worker keeps its webhook pool this way.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import subprocess
import sys
import threading

log = logging.getLogger(__name__)


def die_with_parent() -> None:
    """preexec_fn: on Linux, SIGTERM this child when its parent dies, even by SIGKILL (no orphans)."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def stop_process_group(proc: subprocess.Popen | None, timeout: float = 20) -> None:
    """SIGTERM ``proc``'s process group, SIGKILL it after ``timeout`` seconds; a no-op once it exited."""
    if proc is None or proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)


class ChildSupervisor(threading.Thread):
    """Keeps one child (``argv`` with ``env``) alive: restarts it whenever it exits (1 s backoff,
    doubling up to 30 s) until ``stop``, which stops the child too.
    """

    def __init__(self, argv: list[str], env: dict[str, str], name: str):
        super().__init__(name=f"c2r3d-{name}-supervisor", daemon=True)
        self.argv, self.env, self.child_name = argv, env, name
        self.stopped = threading.Event()
        self.proc: subprocess.Popen | None = None
        self.restarts = 0

    def _spawn(self) -> subprocess.Popen:
        self.proc = subprocess.Popen(
            self.argv, env=self.env, start_new_session=True, preexec_fn=die_with_parent
        )
        return self.proc

    def run(self) -> None:
        """Start the child, then restart it whenever it exits, until ``stop``."""
        proc = self._spawn()
        backoff = 1.0
        while not self.stopped.wait(1.0):
            if proc.poll() is not None and not self.stopped.is_set():
                log.warning(
                    "%s exited with %s; restarting in %.0f s", self.child_name, proc.returncode, backoff
                )
                if self.stopped.wait(backoff):
                    break
                self.restarts += 1
                backoff = min(backoff * 2, 30)
                proc = self._spawn()

    def stop(self) -> None:
        """Stop supervising and stop the child (SIGTERM, SIGKILL after a grace period)."""
        self.stopped.set()
        stop_process_group(self.proc)
