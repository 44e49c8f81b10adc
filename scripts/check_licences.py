"""Fail when a runtime dependency is under the GPL or AGPL (LGPL is accepted for libraries that are
only imported). The runtime closure is pyproject's ``dependencies`` with the ``api`` and ``worker``
extras and everything they require, read from the installed distributions' metadata, so the
check needs no extra tool.

    python scripts/check_licences.py            # exit 1 on a copyleft runtime dependency
    python scripts/check_licences.py --list     # the runtime licences as a Markdown table
"""

from __future__ import annotations

import argparse
import re
import sys
import tomllib
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
COPYLEFT = re.compile(r"\b(A?GPL|GNU (Affero )?General Public)", re.IGNORECASE)
LESSER = re.compile(r"\b(LGPL|Lesser|Library General Public)", re.IGNORECASE)


def licence_of(dist: metadata.Distribution) -> str:
    meta = dist.metadata
    expression = meta.get("License-Expression")
    if expression:
        return expression
    classifiers = [
        c.split(" :: ")[-1] for c in meta.get_all("Classifier") or [] if c.startswith("License ::")
    ]
    text = (meta.get("License") or "").strip()
    if classifiers:
        return "; ".join(classifiers)
    return text.splitlines()[0][:80] if text else "unknown"


def runtime_closure() -> dict[str, metadata.Distribution]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    # the runtime: the base set and the api and worker extras (dev is test tooling)
    extras = project.get("optional-dependencies", {})
    todo = [
        Requirement(r) for r in [*project["dependencies"], *extras.get("api", []), *extras.get("worker", [])]
    ]
    seen: dict[str, metadata.Distribution] = {}
    while todo:
        req = todo.pop()
        if req.marker is not None and not req.marker.evaluate({"extra": ""}):
            continue
        name = canonicalize_name(req.name)
        if name in seen:
            continue
        try:
            dist = metadata.distribution(req.name)
        except metadata.PackageNotFoundError:
            continue
        seen[name] = dist
        todo += [Requirement(r) for r in dist.requires or []]
    return seen


def is_copyleft(licence: str) -> bool:
    return bool(COPYLEFT.search(licence)) and not LESSER.search(licence)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--list", action="store_true", help="print the runtime licences as Markdown")
    args = parser.parse_args(argv)
    rows = sorted((name, dist.version, licence_of(dist)) for name, dist in runtime_closure().items())
    if args.list:
        print("| package | version | licence |\n|---|---|---|")
        for name, version, licence in rows:
            print(f"| {name} | {version} | {licence} |")
    bad = [(n, lic) for n, _, lic in rows if is_copyleft(lic)]
    for name, licence in bad:
        print(f"copyleft runtime dependency: {name} ({licence})", file=sys.stderr)
    if not args.list:
        print(f"checked {len(rows)} runtime dependencies: {len(bad)} under GPL/AGPL")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
