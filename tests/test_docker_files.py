"""The Docker files parse (CI has no Docker engine, so syntax is what can be checked here)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def _checker():
    spec = importlib.util.spec_from_file_location(
        "check_docker_files", ROOT / "scripts/check_docker_files.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_compose_file_and_dockerfiles_parse_with_no_problems():
    checker = _checker()
    assert checker.main() == 0


def test_compose_file_has_redis_postgres_api_a_gpu_worker_and_a_webhook_pool():
    services = yaml.safe_load((ROOT / "docker-compose.yml").read_text())["services"]
    assert {"redis", "postgres", "api", "worker", "webhooks"} <= set(services)
    devices = services["worker"]["deploy"]["resources"]["reservations"]["devices"]
    assert any("gpu" in d.get("capabilities", []) for d in devices)
    # each consumes its own queue: a slow webhook receiver never holds a GPU slot
    assert services["worker"]["command"][-1] == "reconstruct"
    assert services["webhooks"]["command"][-1] == "webhooks" and "deploy" not in services["webhooks"]


def test_dockerfile_checker_flags_an_unknown_instruction(tmp_path):
    bad = tmp_path / "Dockerfile"
    bad.write_text("FROM python:3.11-slim\nRUNN pip install c2r3d\n")
    assert any("unknown instruction" in p for p in _checker().check_dockerfile(bad))
