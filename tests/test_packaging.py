"""The wheel ships the weights, the web page and the migrations, and builds without warnings."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_the_wheel_holds_the_data_folders_and_builds_without_setuptools_warnings(tmp_path):
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-w",
            str(tmp_path),
            str(ROOT),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert build.returncode == 0, build.stderr[-2000:]
    warnings = [
        line for line in build.stderr.splitlines() if "BuildBackendWarning" in line or "Deprecat" in line
    ]
    assert not warnings, warnings
    (wheel,) = tmp_path.glob("c2r3d-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for expected in (
        "models/weights/MODEL_CARD.md",
        "models/data/test_manifest.json",
        "service/static/index.html",
        "worker/migrations/alembic.ini",
    ):
        assert expected in names, expected
    assert any(n.startswith("models/weights/ablations/no_dc/") for n in names)
    assert any(n.startswith("service/static/vendor/three/addons/loaders/") for n in names)
