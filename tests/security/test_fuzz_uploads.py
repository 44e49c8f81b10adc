"""Parser fuzzing through the API (issue table row 5, the route-level half; the coverage-guided
atheris harnesses of every reader are in ``test_fuzz_readers.py``): every real sample, mutated deterministically (byte flips,
truncations, spliced header bytes, zeroed and repeated blocks), is posted to ``/reconstruct``.
Only typed 4xx answers in the JSON error shape (or a 202 for a file that still parses) may come back.
"""

from __future__ import annotations

import random
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.anyio

SAMPLES = Path(__file__).resolve().parents[2] / "samples"
MAX_SAMPLE_BYTES = 700_000
"""larger samples are skipped (their parse time, not their mutations, would dominate)"""
MUTATIONS_PER_SAMPLE = 6
ANSWER_WITHIN_S = 10.0


def sample_files() -> list[Path]:
    if not SAMPLES.is_dir():
        return []
    return sorted(
        p
        for p in SAMPLES.iterdir()
        if p.is_file()
        and p.suffix.lower() not in (".md", ".stl")
        and "LICENSE" not in p.name
        and p.stat().st_size <= MAX_SAMPLE_BYTES
    )


def mutate(data: bytes, rng: random.Random) -> bytes:
    """One seeded mutation of ``data``."""
    out = bytearray(data)
    kind = rng.randrange(6)
    if kind == 0:  # flip bytes anywhere
        for _ in range(rng.randint(1, 32)):
            out[rng.randrange(len(out))] = rng.randrange(256)
    elif kind == 1:  # flip bytes in the header region, where counts and offsets live
        for _ in range(rng.randint(1, 8)):
            out[rng.randrange(min(len(out), 512))] = rng.randrange(256)
    elif kind == 2:  # truncate
        del out[rng.randrange(1, len(out)) :]
    elif kind == 3:  # zero a block
        start = rng.randrange(len(out))
        out[start : start + rng.randint(1, 4096)] = bytes(min(4096, len(out) - start))
    elif kind == 4:  # repeat a block (shifts everything after it)
        start = rng.randrange(len(out))
        out[start:start] = out[start : start + rng.randint(1, 2048)]
    else:  # digits in the first 1 kB replaced by 9s (inflated counts, sizes, widths)
        head = bytes(out[:1024]).replace(b"1", b"9").replace(b"2", b"9").replace(b"4", b"9")
        out[: len(head)] = head
    return bytes(out)


CASES = [(path, seed) for path in sample_files() for seed in range(MUTATIONS_PER_SAMPLE)]


@pytest.mark.skipif(not CASES, reason="samples/ is empty")
@pytest.mark.parametrize(("path", "seed"), CASES, ids=[f"{p.name}-{s}" for p, s in CASES])
async def test_mutated_sample_gets_a_typed_answer(client, path, seed):
    data = mutate(path.read_bytes(), random.Random(f"{path.name}:{seed}"))
    started = time.monotonic()
    r = await client.post("/reconstruct", files={"file": (path.name, data)}, data={"method": "poisson"})
    took = time.monotonic() - started
    assert r.status_code == 202 or 400 <= r.status_code < 500, r.text
    assert took < ANSWER_WITHIN_S, took
    if r.status_code != 202:
        body = r.json()
        assert set(body) == {"error"} and body["error"]["code"] != "internal_error", body
