"""``python -m worker.health [ROLE|NODE]``: exit 0 when this host's worker (or its webhook pool,
role ``webhooks``) answers a Celery ping through the broker, 1 otherwise; the worker image's ``HEALTHCHECK``, so an orchestrator restarts a worker whose
process lives but no longer consumes (a lost broker connection, a wedged pool).
"""

from __future__ import annotations

import socket
import sys

from worker.settings import Settings


def worker_node(hostname: str | None = None, role: str = "all") -> str:
    """The Celery node name ``python -m worker ROLE`` runs as on this host: Celery's default, and
    ``webhooks@<host>`` for a webhook pool.
    """
    host = hostname or socket.gethostname()
    return f"webhooks@{host}" if role == "webhooks" else f"celery@{host}"


def worker_answers(app, node: str, timeout: float) -> bool:
    """Whether ``node`` replies to a broadcast ping within ``timeout`` seconds."""
    replies = app.control.ping(destination=[node], timeout=timeout)
    return any(node in reply for reply in replies or [])


def main(argv: list[str] | None = None, settings: Settings | None = None) -> int:
    """Ping this host's worker; prints the outcome and returns the exit status."""
    from worker.celery_app import create_celery_app
    from worker.settings import get_settings

    args = sys.argv[1:] if argv is None else argv
    # an argument is a role (``webhooks``: this host's webhook pool) or a node name
    node = worker_node(role=args[0]) if args and "@" not in args[0] else (args[0] if args else worker_node())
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
