"""The versions of the libraries whose output our data and figures depend on, and the machine.

The synthetic parts' meshes (manifold3d CSG, trimesh), the scans (embree through trimesh), the
classical baselines (open3d) and the networks (torch) can change with a release, so every data
manifest and every bench result records what made it.
"""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata

#: distributions whose releases can change a mesh, a scan or a figure
RESULT_LIBRARIES = ("manifold3d", "trimesh", "open3d", "numpy", "scipy", "scikit-image", "torch", "embreex")


def library_versions(names: tuple[str, ...] = RESULT_LIBRARIES) -> dict[str, str | None]:
    """``{distribution: installed version}``; None for one that is not installed."""
    versions: dict[str, str | None] = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def c2r3d_version() -> str:
    """The installed c2r3d distribution's version ("unknown" when run from an uninstalled tree)."""
    try:
        return metadata.version("c2r3d")
    except metadata.PackageNotFoundError:
        return "unknown"


def cpu_model() -> str:
    """``lscpu``'s model name (``platform.processor()`` when lscpu is missing), for the record of a
    training run or a bench result.
    """
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        out = ""
    for line in out.splitlines():
        if line.startswith("Model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown CPU"
