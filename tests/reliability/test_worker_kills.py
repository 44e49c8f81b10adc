"""Worker kills under load (issue table row 1, bounded in-suite version; bench/chaos.py runs the long one).

Two stand-in workers on the machine's Redis and a fresh PostgreSQL database, four clients
submitting, and one kill of each kind (SIGKILL of a pool child, SIGKILL of the whole process
group, SIGTERM, SIGQUIT) aimed at a worker that is running a job, each followed by a replacement.
"""

from __future__ import annotations

import pytest

from tests.reliability.harness import KILL_KINDS, chaos_stack, run_chaos

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(300)]

SETTLE_BOUND_S = 60.0
"""lease (3 s) + reaper pass (1 s) + resend of a lost queued message (15 s) + a worker's start-up
on a loaded 2-core machine (~10 s) + the queue left after the last kill, with slack"""


def test_worker_kills_lose_no_job_and_publish_one_artifact_set(tmp_path):
    with chaos_stack(tmp_path, workers=2, task_seconds=0.5) as stack:
        try:
            report = run_chaos(
                stack, jobs=24, clients=4, kills=list(KILL_KINDS), kill_every_s=4, settle_timeout_s=120
            )
        except BaseException:
            print(stack.log_tail())
            raise
    summary = {k: v for k, v in report.as_dict().items() if k not in ("timeline", "submit_latency_s")}
    assert report.accepted == 24 and report.submit_5xx == 0, summary
    assert [kind for _, kind in report.kills] == list(KILL_KINDS), summary
    assert report.lost == 0 and report.stuck_running == 0, summary
    assert report.statuses == {"succeeded": 24}, summary
    assert report.duplicate_sets == 0 and report.published_sets == {"1": 24}, summary
    assert report.settle_after_last_kill_s is not None, summary
    assert report.settle_after_last_kill_s < SETTLE_BOUND_S, summary
