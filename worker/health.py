"""``python -m worker.health``: exit 0 when this host's worker answers a Celery ping through the
broker, 1 otherwise; the worker image's ``HEALTHCHECK``, so an orchestrator restarts a worker whose
process lives but no longer consumes (a lost broker connection, a wedged pool).
"""

from __future__ import annotations

import socket
import sys

from worker.settings import Settings


def worker_node(hostname: str | None = None) -> str:
    """The Celery node name ``python -m worker`` runs as on this host (Celery's default)."""
    return f"celery@{hostname or socket.gethostname()}"


def worker_answers(app, node: str, timeout: float) -> bool:
    """Whether ``node`` replies to a broadcast ping within ``timeout`` seconds."""
    replies = app.control.ping(destination=[node], timeout=timeout)
    return any(node in reply for reply in replies or [])


def main(argv: list[str] | None = None, settings: Settings | None = None) -> int:
    """Ping this host's worker; prints the outcome and returns the exit status."""
    from worker.celery_app import create_celery_app
    from worker.settings import get_settings

    args = sys.argv[1:] if argv is None else argv
    node = args[0] if args else worker_node()
    app = create_celery_app(settings or get_settings())
    try:
        alive = worker_answers(app, node, timeout=5.0)
    except Exception as exc:  # a broker that cannot be reached is an unhealthy worker, not a crash
        print(f"{node}: broker unreachable ({type(exc).__name__}: {exc})")
        return 1
    print(f"{node}: {'answers' if alive else 'no answer'}")
    return 0 if alive else 1


if __name__ == "__main__":
    sys.exit(main())
