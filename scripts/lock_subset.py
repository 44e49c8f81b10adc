"""The locked requirements without some packages, for an image that never imports them.

    python scripts/lock_subset.py torch open3d < requirements/lock.txt > api-lock.txt

The API image (docker/Dockerfile.api) installs the lock without torch and open3d: the API only
validates, estimates and queues, and the method registry names the implementations lazily, so
it never imports either (tests/service/test_api_imports.py). Every other entry is kept exactly,
hashes and annotations included.
"""

from __future__ import annotations

import re
import sys

ENTRY = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)(\[[^\]]*\])?==")


def normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def without(lock: str, names: set[str]) -> str:
    """``lock``'s text with the entries (requirement line, hash and annotation lines) of ``names`` removed."""
    dropped = {normalise(n) for n in names}
    out, skipping = [], False
    for line in lock.splitlines(keepends=True):
        match = ENTRY.match(line)
        if match:
            skipping = normalise(match.group(1)) in dropped
        elif not line.startswith((" ", "\t")):
            skipping = False  # a header comment or a blank line ends an entry
        if not skipping:
            out.append(line)
    return "".join(out)


if __name__ == "__main__":
    sys.stdout.write(without(sys.stdin.read(), set(sys.argv[1:])))
