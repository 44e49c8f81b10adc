"""The format validators the export tests run on every file they write.

- glTF: the Khronos glTF-Validator (npm package ``gltf-validator``, installed by ``make setup``
  into ``tools/gltf-validator``), driven by ``tools/gltf-validator/validate.mjs``;
- USD / USDZ: usd-core's validation framework (``pxr.UsdValidation``, every registered
  validator: stage metadata, encapsulation, USDZ packaging, composition, ...).

A validator error or warning is a failed test; the glTF-Validator's infos (e.g. an unused
``_DISTANCE_TO_SCAN`` attribute, a known extension) are not.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from collections.abc import Iterable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
GLTF_VALIDATOR = ROOT / "tools" / "gltf-validator"


def gltf_reports(paths: Iterable[Path]) -> dict[str, dict]:
    """Path -> {numErrors, numWarnings, numInfos, messages} from the Khronos glTF-Validator."""
    paths = [str(p) for p in paths]
    if not paths:
        return {}
    node = shutil.which("node")
    if node is None:
        pytest.fail("Node.js is needed for the glTF-Validator (install it, then `make setup`)")
    if not (GLTF_VALIDATOR / "node_modules" / "gltf-validator").is_dir():
        pytest.fail("the glTF-Validator is not installed: run `make setup`")
    done = subprocess.run(
        [node, str(GLTF_VALIDATOR / "validate.mjs"), *paths], capture_output=True, text=True, timeout=120
    )
    if done.returncode != 0:
        pytest.fail(f"glTF-Validator failed to run: {done.stderr.strip()}")
    return json.loads(done.stdout)


def gltf_problems(paths: Iterable[Path]) -> dict[str, list]:
    """Path -> the validator's errors and warnings (empty lists for conforming files)."""
    return {
        path: [m for m in report["messages"] if m["severity"] <= 1]
        for path, report in gltf_reports(paths).items()
    }


def usd_problems(path: Path) -> list[str]:
    """Every usd-core validator's errors on the stage at ``path`` (USD or USDZ)."""
    from pxr import Usd, UsdValidation

    stage = Usd.Stage.Open(str(path))
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(stage)
    return [f"{e.GetName()}: {e.GetMessage()}" for e in errors]


def assert_conforming(paths: Iterable[Path]) -> None:
    """Fail with every validator message for the GLB, USD and USDZ files among ``paths``."""
    paths = sorted(Path(p) for p in paths)
    failures: dict[str, list] = {}
    glbs = [p for p in paths if p.suffix == ".glb"]
    for path, problems in gltf_problems(glbs).items():
        if problems:
            failures[path] = problems
    for path in (p for p in paths if p.suffix in (".usd", ".usdz", ".usda", ".usdc")):
        if problems := usd_problems(path):
            failures[str(path)] = problems
    if failures:
        pytest.fail("files that do not conform:\n" + json.dumps(failures, indent=1))


def written_files(folder: Path) -> list[Path]:
    """The GLB/USD/USDZ files under ``folder`` (hidden temporaries excluded)."""
    return [
        p
        for p in Path(folder).rglob("*")
        if p.suffix in (".glb", ".usd", ".usdz") and not p.name.startswith(".") and p.is_file()
    ]
