"""Repository-wide pytest fixtures (keep minimal; suites add their own conftest files)."""

from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def samples_dir() -> Path:
    """The repository's shipped ``samples/`` folder (licensed real files; see samples/README.md)."""
    return REPO_ROOT / "samples"
