import pytest


@pytest.fixture(autouse=True)
def _outputs_conform(conforming_outputs):
    """Every file these tests export is checked by the format validators."""
    yield
