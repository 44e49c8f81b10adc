"""run_worker prepares the parent before any thread or fork: a lock held by the reaper thread at
fork time stays held in the pool child for good.
"""

from __future__ import annotations

import pytest

from worker.db import dispose_all
from worker.settings import Settings
from worker.tables import Base


def test_run_worker_configures_the_orm_before_the_reaper_thread_starts(monkeypatch, tmp_path):
    import worker.main as worker_main

    seen: dict = {}

    class FakeApp:
        def worker_main(self, argv):
            seen["argv"] = argv

    def fake_start(reaper):
        seen["unconfigured_at_reaper_start"] = Base.registry._new_mappers

    monkeypatch.setattr(worker_main, "build_worker_app", lambda settings, reconstruct=None: FakeApp())
    monkeypatch.setattr(worker_main, "_warm_registry", lambda: None)
    monkeypatch.setattr(worker_main.Reaper, "start", fake_start)
    # as in a fresh process: mappers declared, not yet configured
    monkeypatch.setattr(Base.registry, "_new_mappers", True)
    try:
        worker_main.run_worker(Settings(data_dir=tmp_path))
    finally:
        dispose_all()
    assert seen["unconfigured_at_reaper_start"] is False
    assert "--pool=prefork" in seen["argv"]


def test_each_role_consumes_only_its_own_queue():
    from worker.main import worker_argv

    settings = Settings(gpu_queue="g", cpu_queue="c", worker_concurrency=1, webhook_concurrency=5)
    reconstruct = worker_argv(settings, "reconstruct")
    webhooks = worker_argv(settings, "webhooks")
    assert "--queues=g" in reconstruct and "--concurrency=1" in reconstruct
    assert "--queues=c" in webhooks and "--concurrency=5" in webhooks
    assert worker_argv(settings, "all") == reconstruct
    # the webhook pool is a node of its own, so a health check can ask for it by name
    assert "--hostname=webhooks@%h" in webhooks and not any(a.startswith("--hostname") for a in reconstruct)


def test_run_worker_refuses_an_unknown_role(tmp_path):
    import worker.main as worker_main

    with pytest.raises(ValueError, match="unknown worker role"):
        worker_main.run_worker(Settings(data_dir=tmp_path), role="gpu")
