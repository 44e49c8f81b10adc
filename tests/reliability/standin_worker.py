"""``python -m tests.reliability.standin_worker``: a real Celery worker (``worker.main.run_worker``,
reaper included, configured from ``C2R3D_*``) whose reconstruct function is a fast stand-in.

Test-only: production code has no test branches; the chaos tests and ``bench/chaos.py`` start
this module instead of ``python -m worker``. Stand-in behaviour, chosen by the scan itself:

- a scan of exactly ``POISON_POINTS`` points kills its own worker process (SIGKILL), every time:
  the poison job of the reliability tests;
- any other scan sleeps ``CHAOS_TASK_SECONDS`` (default 0.5) in ten steps, reporting progress at
  each (so lease renewals and cancel checks run), then returns the cloud's bounding box.
"""

from __future__ import annotations

import logging
import os
import signal
import time

from tests.worker.helpers import standin_reconstruct

POISON_POINTS = 1111
"""point count that marks a scan as poison"""

STEPS = 10


def chaos_reconstruct(cloud, options, progress):
    """``models.pipeline.reconstruct``'s signature; see the module docstring."""
    if len(cloud) == POISON_POINTS:
        os.kill(os.getpid(), signal.SIGKILL)
    seconds = float(os.environ.get("CHAOS_TASK_SECONDS", "0.5"))
    for step in range(STEPS):
        progress("reconstruct", step / STEPS)
        time.sleep(seconds / STEPS)
    return standin_reconstruct(cloud, options, progress)


def main() -> None:
    from worker.main import run_worker
    from worker.settings import get_settings

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    run_worker(get_settings(), reconstruct=chaos_reconstruct, hostname=f"chaos-{os.getpid()}@%h")


if __name__ == "__main__":
    main()
