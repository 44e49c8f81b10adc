"""docker-compose.yml and the Dockerfiles parse and describe the deployment (no Docker engine here)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]


def test_compose_has_redis_postgres_api_and_a_gpu_worker_sharing_artifacts():
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = compose["services"]
    assert set(services) >= {"redis", "postgres", "api", "worker"}
    devices = services["worker"]["deploy"]["resources"]["reservations"]["devices"]
    assert devices[0]["capabilities"] == ["gpu"]
    assert (
        "artifacts:/data" in services["api"]["volumes"] and "artifacts:/data" in services["worker"]["volumes"]
    )
    assert services["worker"]["environment"]["C2R3D_BROKER_URL"].startswith("redis://redis:")
    for name in ("api", "worker"):
        assert (ROOT / services[name]["build"]["dockerfile"]).is_file()


def test_dockerfiles_pass_the_syntax_check():
    spec = importlib.util.spec_from_file_location(
        "check_docker_files", ROOT / "scripts" / "check_docker_files.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    problems = module.check_compose(ROOT / "docker-compose.yml")
    for dockerfile in (ROOT / "docker").glob("*Dockerfile*"):
        problems += module.check_dockerfile(dockerfile)
    assert problems == []


def test_worker_image_is_cuda_based_and_runs_the_worker():
    text = (ROOT / "docker" / "Dockerfile.worker").read_text()
    assert "nvidia/cuda" in text and 'CMD ["python", "-m", "worker"]' in text


def test_compose_has_no_default_webhook_secret():
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    secret = compose["services"]["worker"]["environment"]["C2R3D_WEBHOOK_SECRET"]
    # ${VAR:?message}: compose refuses to start when it is unset
    assert secret.startswith("${C2R3D_WEBHOOK_SECRET:?") and "change-me" not in secret


def test_worker_image_has_a_healthcheck_that_pings_its_worker():
    text = (ROOT / "docker" / "Dockerfile.worker").read_text()
    assert "HEALTHCHECK" in text and "python -m worker.health" in text


def test_dockerignore_keeps_state_and_local_environments_out_of_the_build_context():
    ignored = set((ROOT / ".dockerignore").read_text().split())
    assert {".git", ".venv", "c2r3d-data", "data", "runs"} <= ignored
