"""``uvicorn --factory tests.reliability.small_disk_api:create_app``: the production app on a disk of
``SMALL_DISK_QUOTA_BYTES`` (the free space its upload guard sees is that quota minus what the
artifact store and the staging folder hold). Stands in for a small tmpfs, which this machine cannot
mount; the app, its guard and its cleanup are the production code, only the free-space probe differs.
"""

from __future__ import annotations

import os
from pathlib import Path

from service import app as service_app
from service.submission import incoming_dir
from service.uploads import FreeSpaceGuard
from worker.settings import get_settings


def used_bytes(*roots: Path) -> int:
    return sum(p.stat().st_size for root in roots if root.is_dir() for p in root.rglob("*") if p.is_file())


def create_app():
    settings = get_settings()
    quota = int(os.environ["SMALL_DISK_QUOTA_BYTES"])
    roots = (settings.resolved_artifact_root, incoming_dir(settings))
    app = service_app.create_app(settings)
    app.state.free_space_guard = FreeSpaceGuard(
        settings.min_free_disk_bytes, free_bytes=lambda path: quota - used_bytes(*roots)
    )
    return app
