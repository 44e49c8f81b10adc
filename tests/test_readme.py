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


def shell_lines(text: str) -> list[str]:
    """The commands of the ```bash blocks of a markdown text, comments dropped."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            command = line.split("  #", 1)[0].strip()
            if command and not command.startswith("#"):
                out.append(command)
    return out


def test_every_flag_a_readme_command_uses_is_one_the_cli_has():
    c2r3d = Path(sys.executable).with_name("c2r3d")
    helps: dict[str, str] = {}
    checked = 0
    for command in shell_lines((ROOT / "README.md").read_text()):
        words = command.split()
        if words[0] != "c2r3d" or len(words) < 2:
            continue
        sub = words[1]
        if sub not in helps:
            run = subprocess.run([str(c2r3d), sub, "--help"], capture_output=True, text=True, timeout=120)
            assert run.returncode == 0, (command, run.stderr)
            helps[sub] = run.stdout
        for flag in (w.split("=", 1)[0] for w in words[2:] if w.startswith("--")):
            assert flag in helps[sub], f"README: {command!r} uses {flag}, which `c2r3d {sub}` lacks"
            checked += 1
    assert checked >= 20


def test_the_service_quickstart_curls_give_right_results_as_written(tmp_path):
    import json

    import httpx
    import trimesh

    from tests.worker.stack import embedded_stack

    curls = [
        c for c in shell_lines((ROOT / "README.md").read_text()) if c.startswith("curl -F file=@samples/")
    ]
    assert len(curls) == 2  # the T-LESS part and the estimate
    with embedded_stack(tmp_path) as stack:
        answers = []
        for command in curls:
            line = command.replace("http://127.0.0.1:8000", stack.base_url)
            run = subprocess.run(line, shell=True, cwd=ROOT, capture_output=True, text=True, timeout=120)
            assert run.returncode == 0, run.stderr
            answers.append(json.loads(run.stdout))
        job, estimate = answers
        assert "error" not in estimate and estimate["input"]["points"] > 0
        done = stack.wait(job["id"], timeout=300)
        assert done["status"] == "succeeded", done
        glb = httpx.get(f"{stack.base_url}/jobs/{job['id']}/artifacts/mesh.glb", timeout=60)
        path = tmp_path / "mesh.glb"
        path.write_bytes(glb.content)
        extent = max(trimesh.load(path, force="mesh").extents)
        # the T-LESS obj_06 part is about 5 cm across: in millimetres read as metres it would be 50 m
        assert 0.02 < extent < 0.2, extent
