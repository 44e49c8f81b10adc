"""Syntax check of the Docker files, for CI machines without a Docker engine.

docker-compose.yml must be valid YAML with services that name an image or a build; every
Dockerfile line must start with a known instruction (continuations and comments aside), the
first instruction must be FROM (or ARG before FROM), and COPY/ADD sources must exist.
"""

from __future__ import annotations

import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
INSTRUCTIONS = {
    "FROM",
    "RUN",
    "CMD",
    "LABEL",
    "EXPOSE",
    "ENV",
    "ADD",
    "COPY",
    "ENTRYPOINT",
    "VOLUME",
    "USER",
    "WORKDIR",
    "ARG",
    "ONBUILD",
    "STOPSIGNAL",
    "HEALTHCHECK",
    "SHELL",
}


def check_dockerfile(path: Path) -> list[str]:
    problems, first, continued = [], None, False
    for number, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continued = continued and raw.rstrip().endswith("\\")
            continue
        if not continued:
            word = line.split()[0].upper()
            if word not in INSTRUCTIONS:
                problems.append(f"{path}:{number}: unknown instruction {word!r}")
            first = first or word
            if word in {"COPY", "ADD"} and "--from" not in line:
                for source in line.split()[1:-1]:
                    if source.startswith("--"):
                        continue
                    if not any(ROOT.glob(source.rstrip("/"))):
                        problems.append(f"{path}:{number}: COPY source {source!r} does not exist")
        continued = line.endswith("\\")
    if first not in {"FROM", "ARG"}:
        problems.append(f"{path}: first instruction must be FROM, got {first}")
    return problems


def check_compose(path: Path) -> list[str]:
    document = yaml.safe_load(path.read_text())
    services = (document or {}).get("services")
    if not isinstance(services, dict) or not services:
        return [f"{path}: no services"]
    problems = []
    for name, service in services.items():
        if "image" not in service and "build" not in service:
            problems.append(f"{path}: service {name} has neither image nor build")
        build = service.get("build")
        if isinstance(build, dict) and "dockerfile" in build:
            dockerfile = ROOT / build.get("context", ".") / build["dockerfile"]
            if not dockerfile.exists():
                problems.append(f"{path}: service {name}: {dockerfile} missing")
    return problems


def main() -> int:
    problems = check_compose(ROOT / "docker-compose.yml")
    dockerfiles = sorted((ROOT / "docker").glob("*Dockerfile*"))
    if not dockerfiles:
        problems.append("docker/: no Dockerfile")
    for dockerfile in dockerfiles:
        problems += check_dockerfile(dockerfile)
    for problem in problems:
        print(problem, file=sys.stderr)
    print(f"checked docker-compose.yml and {len(dockerfiles)} Dockerfile(s): {len(problems)} problem(s)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
