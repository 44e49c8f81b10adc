"""Repository-wide pytest fixtures (keep minimal; suites add their own conftest files)."""

import os
from pathlib import Path

import pytest

# the in-process test clients name their host "testserver" (Starlette) or "t"; key-less loopback
# access answers only loopback Host names (service.deps.check_loopback_host), so the suite adds
# those two names; tests of the guard itself pass their own list
os.environ.setdefault("C2R3D_LOOPBACK_HOSTS", '["localhost", "127.0.0.1", "::1", "testserver", "t"]')

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def samples_dir() -> Path:
    """The repository's shipped ``samples/`` folder (licensed real files; see samples/README.md)."""
    return REPO_ROOT / "samples"
