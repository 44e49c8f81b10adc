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


@pytest.fixture
def conforming_outputs(tmp_path):
    """After the test, every GLB/USD/USDZ it wrote under ``tmp_path`` must pass the Khronos
    glTF-Validator and usd-core's validators (``tests/conformance.py``). Suites that write
    exports make it autouse in their conftest.
    """
    yield
    from tests.conformance import assert_conforming, written_files

    assert_conforming(written_files(tmp_path))
