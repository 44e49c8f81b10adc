"""The lock file is complete, hash-pinned, and is what this environment runs."""

import re
import tomllib
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parent.parent
LOCK = ROOT / "requirements" / "lock.txt"


def _locked() -> dict[str, tuple[str, list[str]]]:
    """{canonical name: (version, hashes)} of requirements/lock.txt."""
    text = LOCK.read_text().replace("\\\n", " ")
    out = {}
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        spec, *rest = line.split()
        name, _, version = spec.partition("==")
        name = re.sub(r"\[.*\]", "", name)
        out[canonicalize_name(name)] = (version, [r for r in rest if r.startswith("--hash=sha256:")])
    return out


def _project_requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    for extra in project["optional-dependencies"].values():
        reqs += [Requirement(r) for r in extra]
    return [r for r in reqs if r.marker is None or r.marker.evaluate()]


def test_every_locked_requirement_is_pinned_exactly_with_hashes():
    locked = _locked()
    assert len(locked) > 50
    for name, (version, hashes) in locked.items():
        assert version, f"{name} is not pinned with =="
        assert hashes, f"{name} has no --hash"


def test_every_project_requirement_is_locked_within_its_range():
    locked = _locked()
    for req in _project_requirements():
        name = canonicalize_name(req.name)
        assert name in locked, f"{req.name} is in pyproject.toml but not in the lock"
        assert req.specifier.contains(locked[name][0], prereleases=True), (
            f"{req.name}: locked {locked[name][0]} is outside pyproject's {req.specifier}"
        )


def test_torch_is_locked_to_the_cpu_build():
    assert _locked()["torch"][0].endswith("+cpu")


def test_this_environment_runs_exactly_the_locked_versions():
    drift = {}
    for name, (version, _) in _locked().items():
        try:
            installed = metadata.version(name)
        except metadata.PackageNotFoundError:
            drift[name] = (version, None)
            continue
        if installed != version:
            drift[name] = (version, installed)
    assert not drift, f"locked vs installed: {drift} (run make setup)"


def test_the_api_lock_subset_drops_torch_and_open3d_and_keeps_every_other_entry_exactly():
    import subprocess
    import sys

    lock = (ROOT / "requirements" / "lock.txt").read_text()
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "lock_subset.py"), "torch", "open3d"],
        input=lock, capture_output=True, text=True, check=True,
    )  # fmt: skip
    subset = done.stdout
    assert "\ntorch==" not in subset and "\nopen3d==" not in subset
    kept = [
        line for line in lock.splitlines() if "==" in line and not line.startswith(("torch==", "open3d=="))
    ]
    assert [line for line in subset.splitlines() if "==" in line] == kept
    assert set(subset.splitlines()) <= set(lock.splitlines())  # hashes and annotations kept as they are
    assert subset.count("--hash=sha256:") > 0.95 * lock.count("--hash=sha256:")


def test_the_api_extra_installs_neither_torch_nor_open3d_and_the_worker_extra_both():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    base = {canonicalize_name(Requirement(r).name) for r in project["dependencies"]}
    extras = project["optional-dependencies"]
    api = base | {canonicalize_name(Requirement(r).name) for r in extras["api"]}
    worker = api | {canonicalize_name(Requirement(r).name) for r in extras["worker"]}
    assert not {"torch", "open3d"} & api
    assert {"torch", "open3d", "celery", "fastapi"} <= worker
