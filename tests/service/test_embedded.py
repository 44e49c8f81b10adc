"""``c2r3d serve`` end to end: one command, embedded broker + SQLite, a real sample scan to a GLB."""

from __future__ import annotations

import io
import os
import shutil
from pathlib import Path

import pytest
import trimesh

from tests.worker.helpers import write_scan
from tests.worker.stack import embedded_stack
from worker.settings import Settings, settings_env

SAMPLES = Path(__file__).resolve().parents[2] / "samples"


def test_settings_env_round_trips_through_the_environment(tmp_path, monkeypatch):
    original = Settings(
        data_dir=tmp_path, max_attempts=5, webhook_allow_private=True, broker_url="redis://x:1/2"
    )
    for key, value in settings_env(original).items():
        monkeypatch.setenv(key, value)
    assert Settings() == original


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_serve_runs_api_worker_and_broker_in_one_command(tmp_path):
    sample = SAMPLES / "bunnyInt32.e57"
    scan = (
        shutil.copy(sample, tmp_path / sample.name)
        if sample.exists()
        else write_scan(tmp_path / "s.ply", n=3000)
    )
    with embedded_stack(tmp_path) as stack, stack.client() as c:
        ready = c.get("/readyz")
        assert ready.status_code == 200, (ready.text, stack.log_tail())
        with open(scan, "rb") as fh:
            r = c.post(
                "/reconstruct", files={"file": (Path(scan).name, fh)}, data={"method": "ball-pivoting"}
            )
        assert r.status_code == 202, r.text
        job = stack.wait(r.json()["id"], timeout=240, client=c)
        assert job["status"] == "succeeded", (job["error"], stack.log_tail())
        mesh = trimesh.load(
            io.BytesIO(c.get(job["links"]["mesh.glb"]).content), file_type="glb", force="mesh"
        )
        assert len(mesh.faces) > 1000
        assert (stack.data_dir / "jobs.sqlite3").exists() and (stack.data_dir / "broker").is_dir()
        serve = stack.processes[0]
    # stopping `c2r3d serve` stops its worker and broker too
    assert serve.poll() is not None and processes_using(stack.data_dir) == []


def processes_using(data_dir: Path) -> list[int]:
    """Pids whose command line or environment names ``data_dir`` (the worker gets it via C2R3D_DATA_DIR)."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            text = (proc / "cmdline").read_bytes() + (proc / "environ").read_bytes()
            text += os.readlink(
                proc / "cwd"
            ).encode()  # redis-server rewrites its title but runs in its --dir
        except OSError:
            continue
        if str(data_dir).encode() in text:
            found.append(int(proc.name))
    return found
