"""Coverage-guided fuzzing of every reader (issue table row 5): one atheris harness per reader
in its own process, seeded with the real samples, for ``C2R3D_FUZZ_SECONDS`` each (5 by
default; ``C2R3D_FUZZ_JOBS`` harnesses at a time, 3 by default). Only ``InvalidInput`` may leave
a reader; libFuzzer fails an input that takes more than 10 s or 2 GiB. A crashing input is
saved under the pytest tmp dir and its path is in the failure message. The long run is
``python -m tests.security.fuzz_readers --seconds 600``.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from tests.security.fuzz_readers import (
    INPUT_TIMEOUT_S,
    READERS,
    EscapedError,
    HarnessResult,
    read_once,
    regression_inputs,
    run_harness,
)

pytest.importorskip("atheris")

FUZZ_SECONDS = int(os.environ.get("C2R3D_FUZZ_SECONDS", "5"))
FUZZ_JOBS = int(os.environ.get("C2R3D_FUZZ_JOBS", "3"))
MIN_EXECUTIONS = 10
"""fewer inputs than this means the harness did not really run (PCD, the slowest, manages
dozens in 5 s on the shared 2-core machine)"""


@pytest.fixture(scope="module")
def fuzz_results(tmp_path_factory) -> dict[str, HarnessResult]:
    workdir = tmp_path_factory.mktemp("fuzz")
    with ThreadPoolExecutor(FUZZ_JOBS) as pool:
        futures = {fmt: pool.submit(run_harness, fmt, FUZZ_SECONDS, workdir / fmt) for fmt in READERS}
    return {fmt: future.result() for fmt, future in futures.items()}


def describe(result: HarnessResult) -> str:
    saved = "\n".join(f"  crashing input saved: {path}" for path in result.artifacts) or "  (none saved)"
    return f"{result.fmt} harness rc={result.returncode} after {result.executions} inputs\n{saved}\n{result.log_tail}"


@pytest.mark.timeout(FUZZ_SECONDS * len(READERS) + 300)
@pytest.mark.parametrize("fmt", READERS)
def test_fuzzed_reader_lets_only_typed_input_errors_out(fmt, fuzz_results):
    result = fuzz_results[fmt]
    print(f"{fmt}: {result.executions} inputs in {result.seconds:.1f} s, outcomes {result.outcomes}")
    assert not result.artifacts, describe(result)
    assert result.returncode == 0, describe(result)
    assert result.executions >= MIN_EXECUTIONS, describe(result)


@pytest.mark.timeout(120)
def test_a_reader_that_panics_fails_its_harness_and_saves_the_input(tmp_path):
    """The harness can fail: a BaseException outside ``Exception`` (as pyo3's PanicException is)
    escaping ``read_cloud`` ends the child non-zero with the input on disk.
    """
    result = run_harness("xyz", 5, tmp_path, runs=50, inject_panic=True)
    assert result.returncode != 0, result.log_tail
    escaped = [p for p in result.artifacts if p.name.startswith("xyz-escaped-")]
    assert escaped, result.log_tail
    assert "InjectedPanic" in result.log_tail


def test_read_once_types_every_outcome_it_allows():
    assert read_once("xyz", b"0 0 0\n1 0 0\n0 1 0\n0 0 1\n") == "ok"
    assert read_once("npy", b"not an npy file") not in ("", "ok")
    with pytest.raises(EscapedError):
        import models.io

        original = models.io.CLOUD_READERS["xyz"]

        def raising(source, **kwargs):
            raise KeyboardInterrupt  # a BaseException that read_cloud must not swallow as input

        models.io.CLOUD_READERS["xyz"] = raising
        try:
            read_once("xyz", b"0 0 0\n")
        finally:
            models.io.CLOUD_READERS["xyz"] = original


@pytest.mark.parametrize("path", regression_inputs(), ids=lambda p: p.name)
def test_inputs_that_once_crashed_a_reader_now_raise_a_typed_error_in_time(path):
    """Each file in ``fuzz_regressions/`` once crashed, hung or blew up a reader (its name says
    which reader); it must now end in a typed error, well inside libFuzzer's 10 s limit.
    """
    fmt = path.name.split("-", 1)[0]
    started = time.monotonic()
    outcome = read_once(fmt, path.read_bytes())  # raises EscapedError if anything else escapes
    assert outcome != "ok", outcome
    assert time.monotonic() - started < INPUT_TIMEOUT_S / 2
