"""Bounded memory of the pre-202 parse (issue table rows 4 and 5: "bombs refused with bounded memory",
"no input takes > 2 GiB"): a fresh process runs ``worker.submit.inspect_input`` (what the API runs on
every upload before answering) over the whole hostile corpus and the seeded mutations of the samples,
and reports its peak resident memory after each input. The peak above the process's warm baseline
(imports and one real parse done) must stay under 2 GiB, and every input must end in a typed error
or a parsed cloud.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
LIMIT_MIB = 2048

SCRIPT = textwrap.dedent(
    """
    import json, random, resource, sys, tempfile, time
    from pathlib import Path

    from models.errors import C2R3DError
    from tests.security.corpus import corpus
    from tests.security.test_fuzz_uploads import CASES, mutate
    from tests.reliability.harness import scan_bytes
    from worker.settings import Settings
    from worker.submit import inspect_input

    def peak_mib():
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB

    settings = Settings(data_dir=Path(tempfile.mkdtemp()))
    inputs = [(name, name, data) for name, data in corpus().items()]
    inputs += [(f"{p.name}-{s}", p.name, mutate(p.read_bytes(), random.Random(f"{p.name}:{s}"))) for p, s in CASES]
    folder = Path(tempfile.mkdtemp())
    warm = folder / "warm.ply"
    warm.write_bytes(scan_bytes(2000))
    inspect_input(warm, "warm.ply", warm.stat().st_size, settings)
    print(json.dumps({"baseline_mib": peak_mib()}), flush=True)
    for label, filename, data in inputs:
        path = folder / "input"
        path.write_bytes(data)
        t0 = time.monotonic()
        try:
            inspect_input(path, filename, len(data), settings)
            outcome = "parsed"
        except C2R3DError as exc:
            outcome = exc.code
        except BaseException as exc:  # PanicException and friends derive from BaseException
            outcome = f"UNEXPECTED {type(exc).__name__}: {str(exc)[:200]}"
        print(json.dumps({"input": label, "outcome": outcome, "s": round(time.monotonic() - t0, 3),
                          "peak_mib": peak_mib()}), flush=True)
    """
)


@pytest.mark.timeout(600)
def test_the_pre_202_parse_of_every_hostile_input_stays_under_2_gib():
    run = subprocess.run(
        [sys.executable, "-c", SCRIPT], cwd=REPO, capture_output=True, text=True, timeout=540
    )
    assert run.returncode == 0, run.stderr[-3000:]
    lines = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    baseline = lines[0]["baseline_mib"]
    results = lines[1:]
    assert len(results) > 30, run.stdout[-2000:]
    unexpected = [r for r in results if r["outcome"].startswith("UNEXPECTED")]
    assert unexpected == [], unexpected
    peak = max(r["peak_mib"] for r in results)
    growth = [(r["input"], round(r["peak_mib"] - baseline)) for r in results if r["peak_mib"] > baseline + 64]
    assert peak - baseline < LIMIT_MIB, growth
    slowest = max(results, key=lambda r: r["s"])
    print(
        f"\nparse memory: {len(results)} inputs, baseline {baseline:.0f} MiB, peak {peak:.0f} MiB "
        f"(+{peak - baseline:.0f} MiB); inputs that raised the peak by > 64 MiB: {growth or 'none'}; "
        f"slowest {slowest['input']} {slowest['s']} s"
    )
