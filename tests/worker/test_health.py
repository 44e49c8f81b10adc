"""``python -m worker.health``: the worker image's healthcheck (a live worker answers in test_main)."""

from __future__ import annotations

from worker.health import worker_answers, worker_node


class FakeControl:
    def __init__(self, replies):
        self.replies, self.asked = replies, []

    def ping(self, destination, timeout):
        self.asked.append((destination, timeout))
        return self.replies


class FakeApp:
    def __init__(self, replies):
        self.control = FakeControl(replies)


def test_worker_node_is_celerys_default_name_for_the_host():
    assert worker_node("gpu-3") == "celery@gpu-3"


def test_worker_answers_only_when_its_own_node_replies():
    node = "celery@gpu-3"
    assert worker_answers(FakeApp([{node: {"ok": "pong"}}]), node, timeout=1.0)
    assert not worker_answers(FakeApp([{"celery@gpu-4": {"ok": "pong"}}]), node, timeout=1.0)
    assert not worker_answers(FakeApp([]), node, timeout=1.0)
    assert not worker_answers(FakeApp(None), node, timeout=1.0)


def test_the_webhook_pool_has_a_node_name_of_its_own():
    assert worker_node("gpu-3", role="webhooks") == "webhooks@gpu-3"
    assert worker_node("gpu-3", role="reconstruct") == "celery@gpu-3"
