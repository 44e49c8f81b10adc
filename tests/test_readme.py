"""The README's library example runs as written and writes what it says."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def python_blocks(text: str) -> list[str]:
    """The ```python fenced blocks of a markdown text, in order."""
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_readme_has_one_library_example():
    assert len(python_blocks((ROOT / "README.md").read_text())) == 1


def test_readme_library_example_reconstructs_the_sample_and_writes_glb_and_ply(tmp_path):
    (block,) = python_blocks((ROOT / "README.md").read_text())
    shutil.copytree(ROOT / "samples", tmp_path / "samples")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run(
        [sys.executable, "-c", block], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "True ['mesh.glb', 'mesh.ply']"
    import trimesh

    scene = trimesh.load(tmp_path / "milk-out" / "mesh.glb")
    assert len(scene.geometry) == 1
